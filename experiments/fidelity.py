"""Fidelity measures: what one run of a built-in scenario did, and rates over a family of runs.

A claim about a scenario is a rate over a family of perturbed starts (``[perturb]``, one member
per seed) next to the rate of a control condition on the same family. Members run in process
(``experiments.local.run_local``, the same trajectory as the real processes).

Measures, per agent (from the true trajectory and the planner's components, per tick):
- ``arrived``, ``time_to_goal``: as in result.json (within 0.2 m of the goal);
- ``stuck``: a STALL at the end of the run. The robot stalls at time t when it has gained less
  than ``STALL_GAIN`` (0.3 m) of new ground towards its goal over the preceding ``STALL_WINDOW``
  (60 s): min over [0, t] of the distance to the goal is within 0.3 m of the min over
  [0, t - 60 s]. At v_max = 0.15 m/s that is under 4% of the way it could have covered. A
  detour that carries the robot away from the goal for a whole minute also counts (none of the
  scenarios has one). ``first_stall`` is the first such t (None: never), so "slow but escapes"
  is ``first_stall`` set and ``arrived`` true;
- ``reacted``, ``react_distance``: the planner felt another agent (its "agents" or "points"
  component was non-zero) and the centre distance to the other agent at the first such tick
  (two-agent scenarios);
- ``deviation``: the largest distance [m] of the robot from the straight line from its start to
  its goal; ``deviated`` means above ``DEVIATED`` (0.25 m);
- ``swerve_time``: seconds from the first reaction until the robot is more than ``DEVIATED`` off
  its start-goal line (None: it never reacted, or never got that far off afterwards); the
  shorter, the more abrupt the deviation;
- ``oscillation``: heading-rate sign changes per metre (result.json's); ``chatter_v`` and
  ``chatter_w``: the commanded speed-change and turn-rate sign changes per metre (result.json's).
Per run: ``min_separation`` (centre to centre, two agents), ``crossed`` (the two paths intersect
as curves), ``collisions``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from agents import pipeline
from experiments.local import run_local
from world import maps
from world.scenario import Scenario, load_scenario
from world.sim import Sim

STALL_WINDOW = 60.0  # [s]
STALL_GAIN = 0.3  # [m] new ground towards the goal the robot must gain per window
DEVIATED = 0.25  # [m] off the start-goal line
FELT = ("agents", "points")  # the plan components through which a robot feels another
BLIND = ("sensor.min_range=0.0", "sensor.max_range=0.001")  # a camera that sees nothing


@dataclass(frozen=True)
class AgentOutcome:
    arrived: bool
    time_to_goal: float | None  # [s]
    stuck: bool  # stalled at the end of the run
    first_stall: float | None  # [s]
    reacted: bool
    react_distance: float | None  # centre distance to the other agent at the first reaction [m]
    deviation: float  # [m]
    oscillation: float  # [1/m]
    path_length: float  # [m]
    swerve_time: float | None  # first reaction to DEVIATED off the line [s]
    chatter_v: float  # [1/m]
    chatter_w: float  # [1/m]
    min_clearance: float | None  # robot rim to the nearest static shape [m]
    collisions: int
    clearance_to: Mapping[str, float]  # robot rim to each static shape, by name prefix [m]

    @property
    def deviated(self) -> bool:
        return self.deviation > DEVIATED


@dataclass(frozen=True)
class RunOutcome:
    scenario: str
    seed: int
    sha: str
    agents: Mapping[str, AgentOutcome]
    collisions: int
    min_separation: float | None  # [m], two or more agents
    crossed: bool  # the first two agents' paths intersect
    sim_time: float  # [s]


@dataclass(frozen=True)
class Rate:
    k: int
    n: int
    lo: float  # Wilson 95% interval
    hi: float

    @property
    def p(self) -> float:
        return self.k / self.n if self.n else math.nan

    def __str__(self) -> str:
        return f"{self.k}/{self.n} = {self.p:.2f} [{self.lo:.2f}, {self.hi:.2f}]"


def rate(flags: Iterable[bool]) -> Rate:
    """The rate of true flags with its Wilson 95% interval."""
    f = list(flags)
    k, n = sum(bool(x) for x in f), len(f)
    if n == 0:
        return Rate(0, 0, math.nan, math.nan)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return Rate(k, n, float(ci.low), float(ci.high))


def fisher(a: Rate, b: Rate) -> float:
    """Two-sided Fisher exact p-value that two rates differ."""
    return float(stats.fisher_exact([[a.k, a.n - a.k], [b.k, b.n - b.k]]).pvalue)


def load_member(
    name: str, seed: int, overrides: Sequence[str] = (), duration: float | None = None
) -> Scenario:
    extra = [f"seed={seed}"] + ([f"duration={duration}"] if duration is not None else [])
    return load_scenario(name, [*overrides, *extra])


def measure(s: Scenario) -> RunOutcome:
    """Run one scenario in process and measure it."""
    ids = [a.id for a in s.agents]
    felt: dict[str, list[bool]] = {a: [] for a in ids}

    def on_tick(_sim: Sim, outs: dict[str, pipeline.Outputs]) -> None:
        for a in ids:
            plan = outs[a].plan
            felt[a].append(plan is not None and any(plan.components[k] != (0.0, 0.0) for k in FELT))

    run = run_local(s, on_tick)
    res = run.result
    dt = s.world.dt
    tracks = {a: np.array([p[:2] for p in run.trajectories[a]]) for a in ids}
    sep = None
    if len(ids) >= 2:
        t0, t1 = tracks[ids[0]], tracks[ids[1]]
        n = min(len(t0), len(t1))
        sep_t = np.hypot(*(t0[:n] - t1[:n]).T)
        sep = float(sep_t.min())
    agents: dict[str, AgentOutcome] = {}
    metrics = res["agents"]
    assert isinstance(metrics, dict)
    for i, spec in enumerate(s.agents):
        a, xy, m = spec.id, tracks[spec.id], metrics[spec.id]
        react_d = swerve = None
        if True in felt[a]:
            k = felt[a].index(True)
            off = np.nonzero(line_distances(xy[k:], spec.start[:2], spec.goal) > DEVIATED)[0]
            swerve = float(off[0] * dt) if len(off) else None
        if True in felt[a] and len(ids) >= 2:
            k = felt[a].index(True)
            other = tracks[ids[1 - i]] if len(ids) == 2 else None
            if other is not None and k < len(other):
                react_d = float(math.dist(xy[k], other[k]))
        first = first_stall(xy, spec.goal, dt, m["time_to_goal"])
        agents[a] = AgentOutcome(
            arrived=bool(m["arrived"]),
            time_to_goal=m["time_to_goal"],
            stuck=not m["arrived"] and stalled_at_end(xy, spec.goal, dt),
            first_stall=first,
            reacted=True in felt[a],
            react_distance=react_d,
            deviation=line_deviation(xy, spec.start[:2], spec.goal),
            oscillation=float(m["oscillation"]),
            path_length=float(m["path_length"]),
            swerve_time=swerve,
            chatter_v=float(m["chatter_v"]),
            chatter_w=float(m["chatter_w"]),
            min_clearance=m["min_clearance"],
            collisions=int(m["collisions"]),
            clearance_to=shape_clearances(s, xy, spec.radius),
        )
    crossed = len(ids) >= 2 and paths_cross(tracks[ids[0]], tracks[ids[1]])
    return RunOutcome(
        scenario=s.name,
        seed=s.seed,
        sha=str(res["trajectory_sha256"]),
        agents=agents,
        collisions=int(res["collisions"]),  # type: ignore[call-overload]
        min_separation=sep,
        crossed=crossed,
        sim_time=float(res["sim_time"]),  # type: ignore[arg-type]
    )


def shape_clearances(s: Scenario, xy: np.ndarray, radius: float, step: int = 5) -> dict[str, float]:
    """Smallest distance [m] from the robot's rim to each static shape, grouped by the name's
    prefix ("cell-protuberance" counts as "cell", "gutter-0" as "gutter"); every ``step``-th tick."""
    geometry = maps.build(s)
    out: dict[str, float] = {}
    pts = xy[::step]
    for shape in geometry.shapes:
        key = shape.name.split("-")[0] if shape.name else "shape"
        d = min(maps._distance(shape, float(x), float(y)) for x, y in pts) - radius
        out[key] = min(out.get(key, math.inf), d)
    return out


def _gain(xy: np.ndarray, goal: tuple[float, float], dt: float) -> tuple[np.ndarray, int]:
    d = np.hypot(xy[:, 0] - goal[0], xy[:, 1] - goal[1])
    best = np.minimum.accumulate(d)
    w = round(STALL_WINDOW / dt)
    return (best[:-w] - best[w:]) if len(best) > w else np.zeros(0), w


def first_stall(
    xy: np.ndarray, goal: tuple[float, float], dt: float, arrived_at: float | None
) -> float | None:
    """First time [s] the robot gained < STALL_GAIN towards the goal over STALL_WINDOW (None: never)."""
    gain, w = _gain(xy, goal, dt)
    idx = np.nonzero(gain < STALL_GAIN)[0]
    if len(idx) == 0:
        return None
    t = float((idx[0] + w) * dt)
    return None if arrived_at is not None and t >= arrived_at else t


def stalled_at_end(xy: np.ndarray, goal: tuple[float, float], dt: float) -> bool:
    gain, _ = _gain(xy, goal, dt)
    return len(gain) > 0 and float(gain[-1]) < STALL_GAIN


def line_distances(xy: np.ndarray, start: Sequence[float], goal: Sequence[float]) -> np.ndarray:
    """(N,) distance [m] from each point to the segment start-goal."""
    a, b = np.asarray(start[:2], float), np.asarray(goal[:2], float)
    e = b - a
    t = np.clip(((xy - a) @ e) / float(e @ e), 0.0, 1.0)
    return np.hypot(*(xy - (a + t[:, None] * e)).T)


def line_deviation(xy: np.ndarray, start: Sequence[float], goal: Sequence[float]) -> float:
    """Largest distance [m] from the points to the segment start-goal."""
    return float(line_distances(xy, start, goal).max())


def paths_cross(p: np.ndarray, q: np.ndarray, step: int = 5) -> bool:
    """Whether the polylines (every ``step``-th point) intersect."""
    p, q = p[::step], q[::step]
    a0, a1 = p[:-1][:, None], p[1:][:, None]
    b0, b1 = q[:-1][None], q[1:][None]

    def orient(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        cross = (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            w[..., 0] - u[..., 0]
        )
        return np.sign(cross)

    o1, o2 = orient(a0, a1, b0), orient(a0, a1, b1)
    o3, o4 = orient(b0, b1, a0), orient(b0, b1, a1)
    return bool(((o1 * o2 < 0) & (o3 * o4 < 0)).any())


def _member(args: tuple[str, int, tuple[str, ...], float | None]) -> RunOutcome:
    name, seed, overrides, duration = args
    return measure(load_member(name, seed, overrides, duration))


def family(
    name: str,
    seeds: Iterable[int],
    overrides: Sequence[str] = (),
    duration: float | None = None,
    jobs: int = 1,
) -> list[RunOutcome]:
    """Measure one member per seed (in ``jobs`` processes)."""
    work = [(name, s, tuple(overrides), duration) for s in seeds]
    if jobs <= 1:
        return [_member(w) for w in work]
    with ProcessPoolExecutor(jobs) as pool:
        return list(pool.map(_member, work))


def agent_rate(runs: Sequence[RunOutcome], agent: str, pred: Callable[[AgentOutcome], bool]) -> Rate:
    return rate(pred(r.agents[agent]) for r in runs)


def run_rate(runs: Sequence[RunOutcome], pred: Callable[[RunOutcome], bool]) -> Rate:
    return rate(pred(r) for r in runs)


def without(s: Scenario, keep: str) -> Scenario:
    """The scenario with only agent ``keep`` (the same start): the solo control."""
    return dataclasses.replace(s, agents=tuple(a for a in s.agents if a.id == keep))


MEMBER_FIELDS = (
    "arrived", "time_to_goal", "stuck", "first_stall", "reacted", "react_distance", "deviation",
    "swerve_time", "oscillation", "chatter_v", "chatter_w", "path_length", "min_clearance", "collisions",
)  # fmt: skip


def write_members(out: Path, label: str, runs: Sequence[RunOutcome], overrides: Sequence[str] = ()) -> None:
    """Append one row per run and agent to ``out/members.csv`` (the header when it is new)."""
    out.mkdir(parents=True, exist_ok=True)
    dest = out / "members.csv"
    new = not dest.exists()
    with dest.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(("label", "overrides", "scenario", "seed", "agent", *MEMBER_FIELDS,
                        "min_separation", "run_collisions", "trajectory_sha256"))  # fmt: skip
        for r in runs:
            for agent, o in sorted(r.agents.items()):
                w.writerow((label, " ".join(overrides), r.scenario, r.seed, agent,
                            *(getattr(o, k) for k in MEMBER_FIELDS), r.min_separation, r.collisions,
                            r.sha))  # fmt: skip


def main() -> None:
    """``python -m experiments.fidelity NAME --seeds N [--seed-base S] [--set KEY=VALUE ...]
    [--duration S] --label L --out DIR [--jobs J]``: measure members S..S+N-1 of the family in
    process and append them to ``DIR/members.csv`` under ``L`` (for the measures a sweep's
    result.json does not carry, such as ``swerve_time``)."""
    ap = argparse.ArgumentParser(description="Measure a family of perturbed starts in process.")
    ap.add_argument("name")
    ap.add_argument("--seeds", type=int, required=True)
    ap.add_argument("--seed-base", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--duration", type=float, default=None, help="[s]")
    ap.add_argument("--label", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args()
    seeds = range(a.seed_base, a.seed_base + a.seeds)
    runs = family(a.name, seeds, tuple(a.set), a.duration, jobs=a.jobs)
    write_members(a.out, a.label, runs, a.set)


if __name__ == "__main__":
    main()
