"""Against a peer simulator: IR-SIM and rasteirinho on the same scene, interleaved, in one run.

The scene is ``bench/swarm.py``'s: a 20 m x 20 m walled room, six 1 m boxes, N robots (radius
0.2 m) swapping sides on a circle, dt 0.1 s. IR-SIM (``pip install -e '.[bench]'``, never needed
by ``make run`` or ``make test``) gets the same starts, goals, boxes and walls, its ``diff``
kinematics limited to our controller's 0.15 m/s and 1 rad/s, the ``dash`` behaviour and one
57-beam 57 deg 2.7 m ``lidar2d`` per robot, built headless (``irsim.make(..., display=False,
headless=True)``). Ours runs with 57 camera columns twice: as real processes (one world, N agent
processes over Zenoh in lockstep, ``bench/scale.py``'s measurement) and in-process
(``experiments.local.run_local``: the same Sim and pipelines, one process, no messaging).

    .venv/bin/python bench/peers.py                          # N = 2, 10, 30, 20 s simulated each
    .venv/bin/python bench/peers.py --n 2 10 --repeat 3      # medians of 3 interleaved rounds

Each measurement is a fresh child process; per N the three run in turn (the order rotating
between rounds), so the ratios (ours ticks/s / IR-SIM steps/s) compare figures taken moments
apart on the same machine. Only the stepping is timed: IR-SIM's ``env.step()`` loop; the world's
lockstep loop (its sensing, its wait for every agent's command, its physics, per tick, from
``result.json``'s ``timing``: no start-up, join or shutdown); the in-process runner from its
first tick to its last.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))  # bench/'s own helpers

from trees import in_tree  # noqa: E402

BEAMS = 57  # lidar beams (IR-SIM) and camera columns (ours)
FOV_DEG = 57.0  # [deg]
RANGE = 2.7  # [m]
V_MAX, W_MAX = 0.15, 1.0  # [m/s], [rad/s]: agents.control's Aicardi limits
RADIUS = 0.2  # [m] our robots' default radius
KINDS = ("irsim", "processes", "local")


@dataclass(frozen=True)
class Measured:
    kind: str  # one of KINDS
    n: int
    steps: int  # steps or ticks timed
    rate: float  # [1/s] steps (IR-SIM) or ticks (ours) per wall second
    arrived: int  # robots at their goal at the end


def irsim_world(n: int, duration: float) -> dict[str, Any]:
    """IR-SIM's world tree (its YAML keys) for ``swarm.scenario_dict(n)``'s scene."""
    import swarm

    s = swarm.scenario_dict(n, duration)
    side = swarm.ROOM
    robots = {
        "number": n,
        "distribution": {"name": "manual"},
        "kinematics": {"name": "diff"},
        "shape": {"name": "circle", "radius": RADIUS},
        "state": [list(a["start"]) for a in s["agents"]],
        "goal": [[*a["goal"], 0.0] for a in s["agents"]],
        "vel_min": [-V_MAX, -W_MAX],
        "vel_max": [V_MAX, W_MAX],
        "behavior": {"name": "dash"},
        "sensors": [
            {
                "name": "lidar2d",
                "range_min": 0.0,
                "range_max": RANGE,
                "angle_range": math.radians(FOV_DEG),
                "number": BEAMS,
            }
        ],
    }
    boxes = {
        "number": len(s["obstacles"]),
        "distribution": {"name": "manual"},
        "shape": [
            {"name": "rectangle", "length": o["size"][0], "width": o["size"][1]} for o in s["obstacles"]
        ],
        "state": [[*o["center"], 0.0] for o in s["obstacles"]],
    }
    walls = {
        "number": 1,
        "distribution": {"name": "manual"},
        "shape": {"name": "linestring", "vertices": [[0, 0], [side, 0], [side, side], [0, side], [0, 0]]},
        "state": [[0.0, 0.0, 0.0]],
    }
    return {
        "world": {
            "height": side,
            "width": side,
            "step_time": s["world"]["dt"],
            "sample_time": s["world"]["dt"],
        },
        "robot": [robots],
        "obstacle": [boxes, walls],
    }


def child_irsim(n: int, duration: float) -> None:
    """One IR-SIM run: ``duration / dt`` calls of ``env.step()``, timed."""
    import irsim

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"swarm-{n}.yaml"
        path.write_text(json.dumps(irsim_world(n, duration)))  # JSON is YAML
        env = irsim.make(str(path), display=False, headless=True, log_level="WARNING")
    steps = round(duration / 0.1)
    assert len(env.robot_list) == n and all(
        len(r.get_lidar_scan()["ranges"]) == BEAMS for r in env.robot_list
    )
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step()
    wall = time.perf_counter() - t0
    arrived = sum(bool(r.arrive) for r in env.robot_list)
    env.end(0)
    print(json.dumps({"steps": steps, "rate": steps / wall, "arrived": arrived}))


def child_local(toml: str) -> None:
    """One in-process run (``experiments.local``), timed from its first tick to its last."""
    from experiments.local import run_local
    from world.scenario import load_scenario

    stamps: list[float] = []
    run = run_local(load_scenario(toml), lambda sim, outs: stamps.append(time.perf_counter()))
    arrived = sum(bool(m.get("arrived")) for m in run.result["agents"].values())  # type: ignore[union-attr]
    ticks = len(stamps) - 1
    print(json.dumps({"steps": ticks, "rate": ticks / (stamps[-1] - stamps[0]), "arrived": arrived}))


def _child(args: list[str]) -> dict[str, Any]:
    got: dict[str, Any] = in_tree(ROOT, [str(HERE / "peers.py"), *args])
    return got


def measure(kind: str, n: int, toml: Path, duration: float) -> Measured:
    if kind == "irsim":
        got = _child(["--child-irsim", str(n), str(duration)])
    elif kind == "local":
        got = _child(["--child-local", str(toml)])
    else:
        import scale

        f = scale.measure(ROOT, toml, n)
        per_tick = f.sense_us + f.wait_us + f.physics_us  # [us] the world's loop, per tick
        return Measured(kind, n, f.ticks, 1e6 / per_tick, -1)
    return Measured(kind, n, got["steps"], got["rate"], got["arrived"])


def main() -> None:
    ap = argparse.ArgumentParser(description="IR-SIM against rasteirinho on the swarm scene")
    ap.add_argument("--n", type=int, nargs="+", default=[2, 10, 30], help="numbers of robots")
    ap.add_argument("--duration", type=float, default=20.0, help="[s] simulated per run")
    ap.add_argument("--repeat", type=int, default=1, help="interleaved rounds per N (medians shown)")
    ap.add_argument("--json", type=Path, help="write every measurement here")
    ap.add_argument("--child-irsim", nargs=2, metavar=("N", "DURATION"), help=argparse.SUPPRESS)
    ap.add_argument("--child-local", metavar="TOML", help=argparse.SUPPRESS)
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    if args.child_irsim:
        child_irsim(int(args.child_irsim[0]), float(args.child_irsim[1]))
        return
    if args.child_local:
        child_local(args.child_local)
        return
    import swarm

    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start; {BEAMS} beams / columns, "
          f"{args.duration:g} s simulated per run, dt 0.1 s", flush=True)  # fmt: skip
    got: list[Measured] = []
    with tempfile.TemporaryDirectory() as d:
        for n in args.n:
            toml = swarm.write(n, Path(d) / f"swarm-{n}.toml", duration=args.duration)
            for r in range(args.repeat):
                order = KINDS[r % 3 :] + KINDS[: r % 3]
                for kind in order:
                    m = measure(kind, n, toml, args.duration)
                    got.append(m)
                    print(f"  N={n:3d} {kind:>9}: {m.rate:7.1f} /s over {m.steps} steps"
                          + (f", {m.arrived}/{n} arrived" if m.arrived >= 0 else ""), flush=True)  # fmt: skip
    print(f"load average {os.getloadavg()[0]:.2f} at the end\n")
    print(f"medians of {args.repeat} round(s); a ratio is the median over rounds of ours / IR-SIM within one "
          "round (its range in brackets)\n")  # fmt: skip
    print("| N | IR-SIM steps/s, 57 beams | ours ticks/s, processes, 57 columns | ours ticks/s, in-process, "
          "57 columns | ratio, processes | ratio, in-process |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for n in args.n:
        rates = {k: [m.rate for m in got if m.n == n and m.kind == k] for k in KINDS}
        med = {k: statistics.median(v) for k, v in rates.items()}
        cells = []
        for k in ("processes", "local"):
            paired = [a / b for a, b in zip(rates[k], rates["irsim"], strict=True)]
            spread = f" [{min(paired):.2f}-{max(paired):.2f}]" if len(paired) > 1 else ""
            cells.append(f"{statistics.median(paired):.2f}{spread}")
        figures = f"{med['irsim']:.1f} | {med['processes']:.1f} | {med['local']:.1f}"
        print(f"| {n} | {figures} | {cells[0]} | {cells[1]} |")
    if args.json:
        args.json.write_text(json.dumps([m.__dict__ for m in got], indent=1))


if __name__ == "__main__":
    main()
