"""Scale benchmark: N robots swapping sides (bench/swarm.py), every agent its own process, at
--speed max. Per run: ticks/s, real-time factor (dt 0.1 s), launch-to-first-tick time, peak
RSS of the world and of the agents, their peak PSS, the world's per-tick split (sense, wait,
physics, relay), the CPU the world and the agents spend per tick while it ticks (user and
system, from ``/proc/PID/stat``: on a saturated machine less noisy than ticks/s, which moves
with whatever else runs), an agent's main-thread CPU per tick split into hearing its peers
(``a_intake``), its pipeline (``a_pipe``), publishing (``a_publish``) and the rest of its loop
(``a_other``: its Stats, telemetry, taking the next Sense) [us], mean over the agents
(``result.json``'s ``agent_cpu``), and the peer messages the agents published and heard per wall
second.

RSS counts every resident page a process maps, whole, also the libraries' pages (numpy, Zenoh,
Python) and Zenoh's shared-memory pool that every process of the run maps too. PSS (``Pss`` of
``/proc/PID/smaps_rollup``) counts a page shared by k processes as 1/k: the processes' PSS add up
to the memory the run takes, so an agent's PSS is about what one more agent costs. (Private pages
alone would not do: a shared-memory page only one process has touched yet counts as private.)

    .venv/bin/python bench/scale.py --n 10 30                        # this tree
    .venv/bin/python bench/scale.py --n 10 30 --against /tmp/base    # and another tree, interleaved
    .venv/bin/python bench/scale.py --sensing --n 10 30 100 --against /tmp/base   # in-process sensing
    .venv/bin/python bench/scale.py --intake --n 10 30 100 --against /tmp/base    # command decoding
    .venv/bin/python bench/scale.py --n 10 --zenoh-config Z.json5   # every process starts from Z

With ``--against DIR`` (an older checkout, e.g. ``git archive COMMIT | tar -x -C DIR``) each N
runs the two trees alternately, ``--repeat`` times each, in one invocation: on a shared, loaded
machine only such side-by-side ratios mean something, never figures from different moments.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))  # bench/'s own helpers

from trees import in_tree  # noqa: E402


@dataclass(frozen=True)
class Figures:
    tree: str
    n: int
    ticks: int
    ticks_per_s: float
    realtime_x: float  # sim seconds per wall second [-]
    launch_s: float  # launcher start to the world's first tick [s]
    world_rss_mb: float  # peak resident set of the world process [MB]
    agent_rss_mb: float  # mean over agents of each one's peak resident set [MB]
    world_pss_mb: float  # peak proportional set size of the world process [MB]
    agent_pss_mb: float  # mean over agents of each one's peak proportional set size [MB]
    sense_us: float  # world time per tick [us]: sensors, cameras, packing, publishing
    relay_us: float  # the peer messages' relay (world.relay; 0 before it existed)
    wait_us: float  # waiting for every command (agents' pipelines and messaging)
    physics_us: float  # physics and metrics
    cpu_ms: float  # CPU of the world and every agent per tick while it ticks [ms]: user + system
    # an agent's main thread's CPU per tick [us], mean over agents (result.json's agent_cpu; NaN
    # for a tree from before it): hearing its peers, its pipeline, encoding and putting
    intake_us: float
    pipeline_us: float
    publish_us: float
    other_us: float  # its Stats, telemetry, and taking the next Sense
    msgs_per_s: float  # peer messages the agents published per wall second
    heard_per_s: float  # peer messages the agents heard (one per receiver) per wall second
    sha: str


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _pss_mb(pid: int) -> float:
    """``Pss`` of ``/proc/PID/smaps_rollup`` [MB] (0 when unreadable)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _cpu_s(pid: int) -> float | None:
    """User + system CPU of a process so far [s] (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def child(toml: str, out: str, zenoh_config: str = "") -> None:
    """Run once with whatever ``experiments`` the path gives (this tree or ``--against``'s)."""
    from experiments import launcher
    from world.scenario import load_scenario

    scenario = load_scenario(toml)
    req = launcher.RunRequest(
        source=toml, out=Path(out), zenoh_config=Path(zenoh_config) if zenoh_config else None
    )
    launch = launcher.Launch(req, scenario)
    peaks: dict[str, float] = {}
    pss: dict[str, float] = {}
    first: list[float] = []
    sim_t = [0.0]  # the world's last progress line [s]
    cpu: list[tuple[float, float]] = []  # (sim time, CPU of the world and agents so far [s])
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.25):
            t = sim_t[0]  # before the CPU: the CPU was spent on at least this much
            used = [_cpu_s(p.pid) for name, p in list(launch.procs.items()) if name != "viz"]
            if first and used and None not in used:  # ticking, and none has ended yet
                cpu.append((t, sum(u for u in used if u is not None)))
            for name, p in list(launch.procs.items()):
                peaks[name] = max(peaks.get(name, 0.0), _rss_mb(p.pid))
                pss[name] = max(pss.get(name, 0.0), _pss_mb(p.pid))

    def progress(t: float) -> None:
        sim_t[0] = t
        if not first:
            first.append(time.monotonic() - t0)

    t0 = time.monotonic()
    threading.Thread(target=sample, daemon=True).start()
    try:
        launch.start()
        outcome = launch.watch(progress)
    finally:
        done.set()
        launch.kill_all()
        launch.cleanup()
    if outcome.status != 0 or outcome.result is None:
        raise SystemExit(f"run failed: {outcome.message}")
    agents = [v for k, v in peaks.items() if k.startswith("agent-")]
    ticks = (cpu[-1][0] - cpu[0][0]) / scenario.world.dt if len(cpu) > 1 else 0.0
    cpu_ms = (cpu[-1][1] - cpu[0][1]) / ticks * 1e3 if ticks > 0 else float("nan")
    shares = [v for k, v in pss.items() if k.startswith("agent-")]
    print(
        json.dumps(
            {
                "result": outcome.result,
                "launch_s": first[0] if first else float("nan"),
                "world_rss_mb": peaks.get("world", 0.0),
                "agent_rss_mb": statistics.fmean(agents) if agents else 0.0,
                "world_pss_mb": pss.get("world", 0.0),
                "agent_pss_mb": statistics.fmean(shares) if shares else 0.0,
                "cpu_ms": cpu_ms,
            }
        )
    )


def child_sense(toml: str, ticks: int) -> None:
    """The world's sensing phase in-process, with whatever ``world`` the path gives: ms per
    tick of every agent's encoded Sense (batched where the tree has ``Sim.sense_all``, else one
    ``encode(sense(...))`` per agent), and for the batched path its split."""
    from comms import messages
    from world.scenario import load_scenario
    from world.sim import CommandIn, Sim

    sim = Sim(load_scenario(toml))
    ids = list(sim.agents)
    seqs = {a: i for i, a in enumerate(ids)}
    batched = hasattr(sim, "sense_all")
    split = {"total": 0.0, "readings": 0.0, "cameras": 0.0, "ranges": 0.0, "step": 0.0}
    clock = time.perf_counter
    for k in range(ticks):
        t0 = clock()
        if batched:
            sim.sense_all(seqs)
        else:
            for a in ids:
                messages.encode(sim.sense(a, {p: seqs[p] for p in ids if p != a}))
        split["total"] += clock() - t0
        if batched:  # the parts again, on a copy of nothing: timing only (streams advance)
            poses = [sim.poses[a] for a in ids]
            batch = sim._batch
            assert batch is not None  # sense_all made it
            t1 = clock()
            for a in ids:
                sim.readings(a)
            t2 = clock()
            batch.depths(sim, poses)
            t3 = clock()
            batch._range_rows(poses)
            t4 = clock()
            split["readings"] += t2 - t1
            split["cameras"] += t3 - t2
            split["ranges"] += t4 - t3
        commands = {a: CommandIn(0.15, 0.2 * ((i + k // 20) % 3 - 1), (), False) for i, a in enumerate(ids)}
        t5 = clock()
        sim.step(commands)  # the world's physics phase: pymunk, then the metrics
        split["step"] += clock() - t5
    print(json.dumps({key: v / ticks * 1e3 for key, v in split.items()}))  # [ms/tick]


def sensing(trees: list[Path], ns: list[int], ticks: int, repeat: int, d: Path) -> None:
    """``--sensing``: the in-process sensing phase per tree and N, interleaved."""
    import swarm

    print(
        f"{'tree':>8} {'N':>4} {'ms/tick':>8} {'us/agent':>8} {'readings':>8} {'cameras':>8} {'ranges':>8}"
        f" {'step':>8}"
    )
    for n in ns:
        toml = swarm.write(n, d / f"swarm-{n}.toml")
        got: dict[Path, list[float]] = {t: [] for t in trees}
        steps: dict[Path, list[float]] = {t: [] for t in trees}
        for _ in range(repeat):
            for tree in reversed(trees):
                r = in_tree(tree, [str(HERE / "scale.py"), "--child-sense", str(toml), str(ticks)])
                got[tree].append(r["total"])
                steps[tree].append(r.get("step", float("nan")))  # an older tree's child may not time it
                name = "this" if tree == ROOT else "against"
                parts = " ".join(
                    f"{r.get(k, float('nan')):8.2f}" for k in ("readings", "cameras", "ranges", "step")
                )
                print(f"{name:>8} {n:4d} {r['total']:8.2f} {r['total'] / n * 1e3:8.0f} {parts}", flush=True)
        if len(trees) > 1:
            ratio = statistics.median(got[ROOT]) / statistics.median(got[trees[1]])
            step = statistics.median(steps[ROOT]) / statistics.median(steps[trees[1]])
            print(
                f"  N={n}: sensing per tick this / against x{ratio:.2f}, "
                f"step x{step:.2f} (medians of {repeat})"
            )


def child_intake(n: int) -> None:
    """One agent's Command in an N-agent run as the world decodes it (in trees where its per-link
    counts for 2 (N - 1) links ride on every one, with them): us per decode, best of several rounds."""
    import dataclasses
    import timeit

    from comms import messages

    links = {f"r{i:03d}/{t}": (50, 49, 1, 0, 0, 0) for i in range(n - 1) for t in ("pose", "obstacle")}
    full = dict(
        tick=5, v=0.1, w=0.2, seq=9, est=(1.0, 2.0, 0.3), done=False, sent=10, received=300, dropped=1,
        links=links, fixes={"accepted": 3, "rejected": 0, "recovered": 0},
    )  # fmt: skip
    names = {f.name for f in dataclasses.fields(messages.Command)}  # a tree whose Command has fewer fields
    cmd = messages.Command(**{k: v for k, v in full.items() if k in names})  # type: ignore[arg-type]
    payload = messages.encode(cmd)
    best = min(timeit.repeat(lambda: messages.decode(payload, messages.Command), number=50, repeat=9)) / 50
    print(json.dumps({"decode_us": best * 1e6}))


def intake(trees: list[Path], ns: list[int], repeat: int) -> None:
    """``--intake``: the world's command decoding per tick (N commands), per tree, interleaved."""
    for n in ns:
        got: dict[Path, list[float]] = {t: [] for t in trees}
        for _ in range(repeat):
            for tree in reversed(trees):
                r = in_tree(tree, [str(HERE / "scale.py"), "--child-intake", str(n)])
                got[tree].append(r["decode_us"])
        for tree in trees:
            name = "this" if tree == ROOT else "against"
            us = min(got[tree])
            print(
                f"{name:>8} N={n:4d}: {us:6.0f} us per Command, "
                f"{us * n / 1e3:6.2f} ms per tick (best of {repeat})"
            )


def measure(tree: Path, toml: Path, n: int, zenoh_config: Path | None = None) -> Figures:
    with tempfile.TemporaryDirectory() as d:
        zc = [str(zenoh_config.resolve())] if zenoh_config else []
        got = in_tree(tree, [str(HERE / "scale.py"), "--child", str(toml), d, *zc])
    r, tm = got["result"], got["result"]["timing"]
    tps = r["ticks"] / r["wall_time"]
    return Figures(
        tree=str(tree),
        n=n,
        ticks=r["ticks"],
        ticks_per_s=tps,
        realtime_x=tps * r["sim_time"] / r["ticks"],
        launch_s=got["launch_s"],
        world_rss_mb=got["world_rss_mb"],
        agent_rss_mb=got["agent_rss_mb"],
        world_pss_mb=got["world_pss_mb"],
        agent_pss_mb=got["agent_pss_mb"],
        sense_us=tm["sense"],
        relay_us=tm.get("relay", 0.0),
        wait_us=tm["wait"],
        physics_us=tm["physics"],
        cpu_ms=got.get("cpu_ms", float("nan")),
        intake_us=(r.get("agent_cpu") or {}).get("intake", float("nan")),
        pipeline_us=(r.get("agent_cpu") or {}).get("pipeline", float("nan")),
        publish_us=(r.get("agent_cpu") or {}).get("publish", float("nan")),
        other_us=(r.get("agent_cpu") or {}).get("other", float("nan")),
        msgs_per_s=sum(a["net"]["sent"] for a in r["agents"].values()) / r["wall_time"],
        heard_per_s=sum(a["net"]["received"] for a in r["agents"].values()) / r["wall_time"],
        sha=r["trajectory_sha256"][:12],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description="scale benchmark (bench/swarm.py scenario, real processes)")
    ap.add_argument("--n", type=int, nargs="+", default=[10, 30], help="numbers of agents")
    ap.add_argument("--duration", type=float, default=20.0, help="[s] simulated per run")
    ap.add_argument("--repeat", type=int, default=1, help="runs per tree and N")
    ap.add_argument("--against", type=Path, help="another source tree to run alternately (the before)")
    ap.add_argument("--json", type=Path, help="write every run's figures here")
    ap.add_argument("--sensing", action="store_true", help="only the world's sensing phase, in-process")
    ap.add_argument("--ticks", type=int, default=60, help="--sensing: ticks per run")
    ap.add_argument("--zenoh-config", type=Path, help="a Zenoh JSON5 file every process of a run starts from")
    ap.add_argument("--child", nargs="+", metavar="TOML OUT [ZENOH]", help=argparse.SUPPRESS)
    ap.add_argument("--intake", action="store_true", help="only the world's command decoding, in-process")
    ap.add_argument("--child-sense", nargs=2, metavar=("TOML", "TICKS"), help=argparse.SUPPRESS)
    ap.add_argument("--child-intake", type=int, metavar="N", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    if args.child_intake:
        child_intake(args.child_intake)
        return
    if args.child_sense:
        child_sense(args.child_sense[0], int(args.child_sense[1]))
        return
    sys.path.insert(0, str(ROOT))
    import swarm

    trees = [ROOT] + ([args.against.resolve()] if args.against else [])
    if args.intake:
        intake(trees, args.n, args.repeat)
        return
    if args.sensing:
        with tempfile.TemporaryDirectory() as d:
            sensing(trees, args.n, args.ticks, args.repeat, Path(d))
        return
    runs: list[Figures] = []
    cols = [
        "tree",
        "N",
        "ticks",
        "ticks/s",
        "rt_x",
        "launch_s",
        "worldMB",
        "agentMB",
        "worldPssMB",
        "agentPssMB",
        "sense_us",
        "relay_us",
        "wait_us",
        "phys_us",
        "cpu_ms",
        "a_intake",
        "a_pipe",
        "a_publish",
        "a_other",
        "msgs/s",
        "heard/s",
        "sha",
    ]
    print(" ".join(f"{c:>10}" for c in cols), flush=True)
    with tempfile.TemporaryDirectory() as d:
        for n in args.n:
            toml = swarm.write(n, Path(d) / f"swarm-{n}.toml", duration=args.duration)
            for _ in range(args.repeat):
                for tree in reversed(trees):  # the before first, then this tree
                    f = measure(tree, toml, n, args.zenoh_config)
                    runs.append(f)
                    name = "this" if tree == ROOT else "against"
                    vals: tuple[object, ...] = (
                        name,
                        f.n,
                        f.ticks,
                        f"{f.ticks_per_s:.1f}",
                        f"{f.realtime_x:.2f}",
                        f"{f.launch_s:.1f}",
                    )
                    vals += (f"{f.world_rss_mb:.0f}", f"{f.agent_rss_mb:.0f}")
                    vals += (f"{f.world_pss_mb:.0f}", f"{f.agent_pss_mb:.0f}")
                    vals += (f"{f.sense_us:.0f}", f"{f.relay_us:.0f}")
                    vals += (f"{f.wait_us:.0f}", f"{f.physics_us:.0f}", f"{f.cpu_ms:.1f}")
                    vals += (f"{f.intake_us:.0f}", f"{f.pipeline_us:.0f}", f"{f.publish_us:.0f}")
                    vals += (f"{f.other_us:.0f}",)
                    vals += (f"{f.msgs_per_s:.0f}", f"{f.heard_per_s:.0f}", f.sha)
                    print(" ".join(f"{v:>10}" for v in vals), flush=True)
    if args.against:
        print("\nratios this / against (medians over --repeat):")
        for n in args.n:
            mine = [f for f in runs if f.n == n and f.tree == str(ROOT)]
            base = [f for f in runs if f.n == n and f.tree != str(ROOT)]

            def ratio(key: str, mine: list[Figures] = mine, base: list[Figures] = base) -> float:
                return statistics.median(getattr(f, key) for f in mine) / statistics.median(
                    getattr(f, key) for f in base
                )

            print(
                f"  N={n}: ticks/s x{ratio('ticks_per_s'):.2f}, sense/tick x{ratio('sense_us'):.2f}, "
                f"wait/tick x{ratio('wait_us'):.2f}, CPU/tick x{ratio('cpu_ms'):.2f}, "
                f"launch x{ratio('launch_s'):.2f}, "
                f"agent RSS x{ratio('agent_rss_mb'):.2f} (PSS x{ratio('agent_pss_mb'):.2f}), "
                f"world RSS x{ratio('world_rss_mb'):.2f} (PSS x{ratio('world_pss_mb'):.2f})"
            )
    if args.json:
        args.json.write_text(json.dumps([asdict(f) for f in runs], indent=1))


if __name__ == "__main__":
    main()
