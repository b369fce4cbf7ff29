"""The ``rasteirinho`` command: run, scenarios, world, agent, agents, router.

Exit status: 0 the run completed (collisions are a result, not an error); 2 bad input (scenario,
key, flag); 1 an internal failure; 130 interrupted.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.status import INTERRUPTED, bad_input, caused_by_interrupt


def _speed(text: str) -> float:
    if text == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed takes 'max' or a positive factor, not {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"--speed factor must be positive and finite, not {text!r}")
    return value


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in scenario name (see `rasteirinho scenarios`) or a .toml path")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--duration", type=float, help="override the simulated time limit [s]")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override any key by dotted path"
    )
    p.add_argument(
        "--speed",
        type=_speed,
        default=None,
        help="'max' (default) or sim seconds per wall second (realtime: default 1)",
    )
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="lockstep (default, reproducible) or realtime: free-running on the wall clock, "
        "peer messages best effort over UDP",
    )
    p.add_argument(
        "--join-timeout",
        type=float,
        default=None,
        metavar="S",
        help="[s] wall time to wait for every agent to join (default 60 + 2 per agent)",
    )
    p.add_argument(
        "--rejoin-wait",
        type=float,
        default=0.0,
        metavar="S",
        help="[s] wall time the run goes on when every agent not done has crashed, for one to "
        "rejoin (a link down between hosts); default 0: the run ends then",
    )


def _pace(args: argparse.Namespace) -> float | None:
    """The speed factor to pass on (None: as fast as the lockstep allows); ValueError for max in
    realtime mode, which runs on the wall clock."""
    if args.mode == "realtime":
        if args.speed == math.inf:
            raise ValueError("--mode realtime runs on the wall clock: give --speed a factor (default 1)")
        return 1.0 if args.speed is None else args.speed
    return None if args.speed in (None, math.inf) else args.speed


def _network_args(p: argparse.ArgumentParser) -> None:
    """Where and how the run's processes talk (docs/security.md)."""
    p.add_argument("--zenoh-config", type=Path, help="a Zenoh JSON5 file every process starts from (TLS)")
    p.add_argument(
        "--listen-host", default=None, help="address the world listens on (default 127.0.0.1: loopback only)"
    )
    p.add_argument(
        "--secure",
        nargs="?",
        const="users",
        default=None,
        choices=("users", "certs"),
        help="per-process Zenoh credentials and access control: each agent may publish only its own keys; "
        "'users' (the default) by user and password, 'certs' by certificate over mutual TLS",
    )


PROCESS_COMMANDS = ("world", "agent", "agents", "router")  # the run's own processes: started many at a time


def parser(process: bool = False) -> argparse.ArgumentParser:
    """The command line; ``process``: without ``compare``, whose statistics (scipy.stats) cost
    every world and agent process over a second of start-up on a loaded machine."""
    ap = argparse.ArgumentParser(
        prog="rasteirinho", description="Multi-robot VFF navigation over lossy networks"
    )
    sub = ap.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario: one world and one process per agent")
    _scenario_args(run)
    run.add_argument("--out", type=Path, help="output directory (default out/<scenario>-<run id>)")
    run.add_argument("--quiet", action="store_true", help="no progress bar or table")
    run.add_argument("--viewer", action="store_true", help="spawn the native Rerun viewer")
    run.add_argument("--web", action="store_true", help="serve the Rerun web viewer on localhost")
    run.add_argument("--save", type=Path, metavar="FILE.rrd", help="write a Rerun recording")
    run.add_argument("--plot", type=Path, metavar="DIR", help="write DIR/<scenario>.png of the trajectories")
    _network_args(run)
    run.add_argument(
        "--remote-agents",
        default="",
        metavar="A,B",
        help="do not start these agents: wait for them to join from another host, and print the "
        "`rasteirinho agents` command to run there (needs --listen-host)",
    )
    run.add_argument("--listen-port", type=int, default=None, help="the world's port (default: a free one)")

    sc = sub.add_parser(
        "scenarios", help="list built-in scenarios, `scenarios show NAME`, `scenarios generate KIND --seed N`"
    )
    sc.add_argument("action", nargs="?", choices=["show", "generate"])
    sc.add_argument("name", nargs="?", help="a built-in name (show) or a kind (generate: world/generate.py)")
    sc.add_argument("--seed", type=int, default=1, help="generate: the member of the family")
    sc.add_argument("--planner", default="vff", help="generate: the planner the scenario names")
    sc.add_argument("--out", type=Path, help="generate: write the TOML here instead of printing it")

    w = sub.add_parser("world", help="run only the world process")
    _scenario_args(w)
    w.add_argument("--run", required=True, help="run id (the Zenoh key prefix rst/<run>/)")
    w.add_argument("--listen", default=None, help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447)")
    w.add_argument("--result", type=Path, help="write result.json here (atomically)")
    w.add_argument("--progress", action="store_true", help="print 't <sim time>' lines on stdout")
    w.add_argument("--zenoh-config", help="a Zenoh JSON5 config file to start from (TLS, access control)")
    w.add_argument("--observers", type=int, default=0, help="wait for this many viewer bridges to join")
    w.add_argument(
        "--no-validate", action="store_true", help="skip the planner and map checks (the launcher did them)"
    )
    w.add_argument("--access", help="Zenoh users and access control written by `run --secure` (JSON)")
    w.add_argument("--lockstep-timeout", type=float, default=2.0, help="[s] wall time to wait for a command")
    w.add_argument(
        "--hold-limit", type=float, default=1.0, help="[s] sim time a stalled robot keeps its command"
    )

    sw = sub.add_parser("sweep", help="a grid of --set values x seeds: rates, means, 95%% intervals, tests")
    sw.add_argument("scenario", help="built-in scenario name or a .toml path")
    sw.add_argument(
        "--set", action="append", default=[], metavar="KEY=V1,V2,...", help="a swept key and its values"
    )
    sw.add_argument("--seeds", type=int, required=True, help="runs per grid point (seeds S .. S+N-1)")
    sw.add_argument("--seed-base", type=int, default=0, help="first seed S (default 0)")
    sw.add_argument("--jobs", type=int, default=1, help="runs in parallel (default 1)")
    sw.add_argument("--out", type=Path, required=True, help="sweep directory (rerun with it to resume)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar or table")
    sw.add_argument("--save-recordings", action="store_true", help="save a Rerun recording of every run")
    sw.add_argument(
        "--until-width",
        type=float,
        metavar="W",
        help="add batches of --seeds seeds while a rate's 95%% interval is wider than W (sequential)",
    )
    sw.add_argument("--max-seeds", type=int, default=0, help="with --until-width: the most seeds per point")
    sw.add_argument(
        "--local",
        action="store_true",
        help="run each member in-process, --jobs at a time (same trajectory hash as the processes, no Zenoh)",
    )
    sw.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT|local:N",
        help="run each member on a Dask cluster's workers (local:N starts N here); see docs/cluster.md",
    )

    if not process:
        from experiments.compare import add_parser as add_compare

        add_compare(sub)

    v = sub.add_parser("view", help="open a saved Rerun recording (native viewer, or --web)")
    v.add_argument("recording", type=Path, metavar="FILE.rrd")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 and print its URL")
    v.add_argument("--port", type=int, default=0, help="web viewer port (default: a free one)")

    a = sub.add_parser("agent", help="run only one agent process")
    a.add_argument("--run", required=True)
    a.add_argument("--id", required=True)
    a.add_argument("--connect", required=True, help="the world's Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    a.add_argument("--zenoh-config", help="a Zenoh JSON5 config file to start from")
    a.add_argument("--access", help="this agent's Zenoh user and password, written by `run --secure` (JSON)")
    from experiments.remote import add_parsers as add_remote

    add_remote(sub)
    return ap


def _overrides(args: argparse.Namespace) -> tuple[str, ...]:
    extra = []
    if args.seed is not None:
        extra.append(f"seed={args.seed}")
    if args.duration is not None:
        extra.append(f"duration={args.duration}")
    return (*args.set, *extra)


def load(args: argparse.Namespace) -> Any:
    """The scenario, fully validated (planner and controller included); raises ScenarioError."""
    from experiments.validate import validated

    return validated(args.scenario, _overrides(args))


def cmd_run(args: argparse.Namespace) -> int:
    from comms import session
    from experiments import launcher, report
    from world.scenario import ScenarioError

    try:
        scenario = load(args)
        speed = _pace(args)
    except (ScenarioError, ValueError) as e:
        return bad_input(str(e))
    if args.plot is not None and args.mode == "realtime":
        return bad_input(
            "--plot draws a lockstep replay, which a realtime run cannot match; drop one of them"
        )
    if args.save is not None:  # its directory first: nothing is created when it cannot be
        where = args.save.resolve().parent
        try:
            where.mkdir(parents=True, exist_ok=True)
            if not os.access(where, os.W_OK):
                raise PermissionError(13, "permission denied")
        except OSError as e:
            return bad_input(
                f"{args.save}: cannot write a recording there ({e.strerror}); pass --save FILE.rrd elsewhere"
            )
    req = launcher.RunRequest(source=args.scenario, overrides=_overrides(args), speed=speed)
    out = args.out or Path("out") / f"{scenario.name}-{req.run_id}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        return bad_input(
            f"{out}: cannot write there ({e.strerror}); pass --out DIR with a writable directory"
        )
    viz: list[str] = []
    if args.viewer:
        viz.append("--viewer")
    if args.web:
        viz.append("--web")
    if args.save:
        viz += ["--save", str(args.save.resolve())]
    if args.secure and args.zenoh_config and viz:
        return bad_input(
            "--secure with --zenoh-config cannot start a viewer (it takes one config file); drop one"
        )
    host = args.listen_host or session.LOOPBACK
    remote = tuple(i for i in args.remote_agents.split(",") if i)
    ids = [a.id for a in scenario.agents]
    unknown = [a for a in remote if a not in ids]
    if unknown:
        return bad_input(
            f"--remote-agents {','.join(unknown)}: not agents of {scenario.name} ({', '.join(ids)})"
        )
    if remote and host in (session.LOOPBACK, "localhost"):
        return bad_input("--remote-agents needs --listen-host ADDR: an address the agents' host can reach")
    if host not in (session.LOOPBACK, "localhost"):
        print(
            f"rasteirinho: warning: the world listens on {host}: reachable from other hosts", file=sys.stderr
        )
    req = launcher.RunRequest(
        source=args.scenario,
        overrides=req.overrides,
        speed=speed,
        mode=args.mode,
        run_id=req.run_id,
        out=out,
        viz_args=tuple(viz),
        host=host,
        zenoh_config=args.zenoh_config,
        secure=args.secure is not None,
        secure_mode=args.secure or "users",
        join_timeout=args.join_timeout,
        rejoin_wait=args.rejoin_wait,
        remote_agents=remote,
        port=args.listen_port,
    )
    t0 = time.monotonic()
    outcome = report.run_with_progress(req, scenario, quiet=args.quiet)
    if outcome.result is not None and not args.quiet:
        report.print_result(outcome.result, time.monotonic() - t0, out)
    if outcome.status != 0:
        print(f"rasteirinho: run {req.run_id}: {outcome.message}", file=sys.stderr)
    elif args.plot is not None and outcome.result is not None:
        from experiments.plot import plot_scenario

        png, same = plot_scenario(
            scenario, args.plot / f"{scenario.name}.png", outcome.result["trajectory_sha256"]
        )
        if not same:
            print("rasteirinho: warning: the replay for the plot differs from the run", file=sys.stderr)
            return 1
        if not args.quiet:
            print(f"plot: {png}")
    return outcome.status


def cmd_scenarios(args: argparse.Namespace) -> int:
    from world.scenario import ScenarioError, builtin_description, builtin_names, builtin_text

    if args.action == "generate":
        from world.generate import KINDS, scenario_dict, to_toml

        if args.name not in KINDS:
            return bad_input(f"scenarios generate needs a KIND: one of {', '.join(KINDS)}")
        text = to_toml(scenario_dict(args.name, args.seed, args.planner))
        if args.out is None:
            print(text, end="")
        else:
            args.out.write_text(text, encoding="utf-8")
        return 0
    if args.action == "show":
        if not args.name:
            return bad_input("scenarios show needs a NAME; see `rasteirinho scenarios`")
        try:
            print(builtin_text(args.name), end="")
        except ScenarioError as e:
            return bad_input(str(e))
        return 0
    names = builtin_names()
    width = max((len(n) for n in names), default=0)
    for n in names:
        print(f"{n:<{width}}  {builtin_description(n)}")
    return 0


def cmd_world(args: argparse.Namespace) -> int:
    from agents import fieldcache
    from comms import session
    from world import maps
    from world.runtime import WorldOptions, serve
    from world.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario, _overrides(args)) if args.no_validate else load(args)
        speed = _pace(args)
    except (ScenarioError, ValueError) as e:
        return bad_input(str(e))
    listen = args.listen or session.endpoint(session.LOOPBACK, 7447)
    fieldcache.prepare(maps.build(scenario).known())  # the agents' map fields, built once per machine
    opts = WorldOptions(
        run=args.run,
        listen=listen,
        speed=speed,
        mode=args.mode,
        result=args.result,
        zenoh_config=args.zenoh_config,
        observers=args.observers,
        access=args.access,
        lockstep_timeout=args.lockstep_timeout,
        hold_limit=args.hold_limit,
        join_timeout=args.join_timeout,
        rejoin_wait=args.rejoin_wait,
    )
    last = [0.0]

    def progress(tick: int, t: float) -> None:
        now = time.monotonic()
        if now - last[0] > 0.1:
            last[0] = now
            print(f"t {t:.3f}", flush=True)

    return serve(scenario, opts, progress if args.progress else None)


def cmd_agent(args: argparse.Namespace) -> int:
    from agents.runtime import AgentOptions, serve
    from comms.keys import check_name

    try:
        check_name("run", args.run)
        check_name("agent", args.id)
    except ValueError as e:
        return bad_input(str(e))
    opts = AgentOptions(
        run=args.run, id=args.id, connect=args.connect, zenoh_config=args.zenoh_config, access=args.access
    )
    return serve(opts)


def cmd_sweep(args: argparse.Namespace) -> int:
    from experiments.sweep import SweepSpec, run_sweep

    spec = SweepSpec(
        source=args.scenario,
        sets=tuple(args.set),
        seeds=args.seeds,
        seed_base=args.seed_base,
        jobs=args.jobs,
        out=args.out,
        quiet=args.quiet,
        save_recordings=args.save_recordings,
        until_width=args.until_width,
        max_seeds=args.max_seeds,
        local=args.local,
        scheduler=args.scheduler,
    )
    return run_sweep(spec)


def _compare(args: argparse.Namespace) -> int:
    from experiments.compare import cmd_compare

    return cmd_compare(args)


def _remote(args: argparse.Namespace) -> int:
    """``agents`` and ``router``: processes of a run across hosts (experiments/remote.py)."""
    from experiments.remote import main

    return main(args)


def cmd_view(args: argparse.Namespace) -> int:
    """The viewer is viz's business (the only package that imports rerun): run it as a process."""
    import subprocess

    if not args.recording.is_file():
        return bad_input(f"{args.recording}: no such recording; pass a .rrd written by `run --save`")
    cmd = [sys.executable, "-m", "viz.view", str(args.recording), "--port", str(args.port)]
    if args.web:
        cmd.append("--web")
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    # SIGINT/SIGTERM before a command installs its own handling (during start-up) interrupt too
    signalled: list[int] = []  # the signals that reached the start-up handler

    def interrupt(signum: int, frame: object) -> None:
        signalled.append(signum)
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    handlers = {
        "run": cmd_run,
        "scenarios": cmd_scenarios,
        "world": cmd_world,
        "agent": cmd_agent,
        "sweep": cmd_sweep,
        "view": cmd_view,
        "compare": _compare,
        "agents": _remote,
        "router": _remote,
    }
    try:
        words = list(sys.argv[1:] if argv is None else argv)
        args = parser(process=bool(words) and words[0] in PROCESS_COMMANDS).parse_args(words)
        return handlers[args.command](args)
    except BaseException as e:
        if not (isinstance(e, Exception | KeyboardInterrupt) and (signalled or caused_by_interrupt(e))):
            raise  # SystemExit (argparse's status), or a real failure
        print("rasteirinho: interrupted", file=sys.stderr)
        return INTERRUPTED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
