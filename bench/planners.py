"""Cost of one ``plan()`` call per registered planner on the ``lab`` map (agents/planning).

The view holds two peers (agents) and one held obstacle point, as in the issue's target; the robot
sits in the lower corridor inside the danger zone of the central cell and its protuberance, so
every force term is active. Two figures per planner:

- steady: the memory returned by the previous call is fed back (what a closed loop does: an
  auxiliary point or a 90° side, once chosen, is only checked);
- fresh: memory None on every call (the worst case for ``vff-com-aux``, which then places its
  auxiliary point on every call).

The baselines (apf, dwa, vfh+, vfh+d, orca, mpc) see the peers' velocities and a frame of camera
points too; for mpc a call is one warm-started IPOPT solve, so its figure is the solve time.

Run: ``.venv/bin/python bench/planners.py`` (``--calls N``, ``--repeat R``).

``--mpc-loop SCENARIO --horizons 10,15`` instead times mpc's solve inside a closed loop (the
in-process runner, ``experiments.local``, seed 0 of the scenario with mpc as every agent's planner
at horizon N and its other defaults): every ``Mpc.solve`` call's CPU time of the calling thread
(``time.thread_time``, which other processes' load does not inflate, unlike wall time), reported
as median, 90th percentile and maximum, and the median as a share of the control period (the
world's dt). The loop warm-starts like the agents do, so this is the figure that must fit the tick.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from agents.planning import KnownMap, PlannerView, make_planner, planner_names
from world.maps import lab

POSITION = (9.0, 4.5)  # [m] below the cell, 2 m from its protuberance: every map term is active
GOAL = (1.5, 9.9)  # [m] the paper's T2 goal, behind the cell (|β| > 60°: an auxiliary point)
AGENTS = np.array([[10.2, 3.8, 0.2], [7.9, 3.7, 0.2]])  # two peers (x, y, radius), in range [m]
POINTS = np.array([[9.6, 5.2]])  # one held camera point, in range [m]
VELOCITIES = np.array([[-0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])  # the peers' vx, vy [m/s], pose stamp [s]
SCAN = np.column_stack([np.linspace(9.3, 9.9, 160), np.full(160, 5.2)])  # camera points of a frame [m]
VARIANTS = {
    "vff": [{}, {"repulsion": "window-sum"}],
    "vff-com": [{}, {"weights": "variable"}],
    "vff-com-aux": [{}, {"weights": "variable"}, {"placement": "boundary"}],
}


def time_calls(planner: object, view: PlannerView, calls: int, feed_memory: bool) -> float:
    """Mean wall time per plan() call [µs]."""
    plan = planner.plan  # type: ignore[attr-defined]
    memory = None
    start = time.perf_counter()
    for _ in range(calls):
        v = PlannerView(
            view.map, view.position, view.heading, view.goal, view.points, view.agents, memory,
            view.t, view.velocities, view.scan,
        )  # fmt: skip
        out = plan(v)
        if feed_memory:
            memory = out.memory
    return (time.perf_counter() - start) / calls * 1e6


def main(calls: int, repeat: int) -> None:
    t0 = time.perf_counter()
    known = KnownMap.from_dict(lab().known())
    build_ms = (time.perf_counter() - t0) * 1e3
    view = PlannerView(known, POSITION, 0.0, GOAL, POINTS, AGENTS, None, 0.0, VELOCITIES, SCAN)
    print(
        f"KnownMap.from_dict(lab) {build_ms:.1f} ms, grid {known.shape}, {len(known.components)} components"
    )
    print(f"{'planner':<44} {'steady [µs]':>12} {'fresh [µs]':>12}   active components")
    for name in planner_names():
        for extra in VARIANTS.get(name, [{}]):
            planner = make_planner({"name": name, **extra})
            planner.plan(view)  # warm caches
            steady = statistics.median(time_calls(planner, view, calls, True) for _ in range(repeat))
            fresh = statistics.median(time_calls(planner, view, calls, False) for _ in range(repeat))
            label = name + "".join(f" {k}={v}" for k, v in extra.items())
            active = [k for k, v in planner.plan(view).components.items() if v != (0.0, 0.0)]
            print(f"{label:<44} {steady:>12.1f} {fresh:>12.1f}   {', '.join(active)}")


def mpc_loop(scenario: str, horizons: list[int]) -> None:
    """Median / p90 / max CPU time of one mpc solve per tick in a closed loop, per horizon."""
    from agents.planning import mpc
    from experiments.local import run_local
    from world.scenario import load_scenario

    original = mpc.Mpc.solve
    head = ("horizon", "solves", "median [ms]", "p90 [ms]", "max [ms]", "median/dt")
    print(" ".join(f"{h:>12}" for h in head))
    for n in horizons:
        times: list[float] = []

        def timed(
            self: mpc.Mpc, view: PlannerView, times: list[float] = times
        ) -> tuple[np.ndarray, np.ndarray, bool]:
            t0 = time.thread_time()
            out = original(self, view)
            times.append(time.thread_time() - t0)
            return out

        mpc.Mpc.solve = timed  # type: ignore[method-assign]
        try:
            sc = load_scenario(scenario, [f'agent_defaults.planner={{name="mpc", horizon={n}}}', "seed=0"])
            dt = sc.world.dt
            run_local(sc)
        finally:
            mpc.Mpc.solve = original  # type: ignore[method-assign]
        ms = sorted(t * 1e3 for t in times[1:])  # the first call builds the NLP
        med = statistics.median(ms)
        p90 = ms[int(0.9 * (len(ms) - 1))]
        row = (n, len(ms), f"{med:.1f}", f"{p90:.1f}", f"{ms[-1]:.1f}", f"{med / (dt * 1e3):.2f}")
        print(" ".join(f"{c:>12}" for c in row))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--mpc-loop", metavar="SCENARIO", help="time mpc's solves in a closed loop instead")
    parser.add_argument("--horizons", default="10,15", help="mpc horizons for --mpc-loop, comma-separated")
    args = parser.parse_args()
    if args.mpc_loop:
        mpc_loop(args.mpc_loop, [int(h) for h in args.horizons.split(",")])
    else:
        main(args.calls, args.repeat)
