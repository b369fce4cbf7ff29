"""Peer intake micro-benchmark: what one agent's main thread spends per peer message it hears.

The messages are the real ones: ``bench/swarm.py``'s N robots run in-process
(``experiments.local.run_local``) for ``--ticks`` ticks, and every Pose and Obstacle each robot
publishes is encoded once, in this tree. Then, in a fresh child process per tree, agent r000's
``Inbox`` (with its ``Guard``, built from the world's encoded configuration reply) hears every
other robot's messages tick by tick, each tick's in one ``Relay`` (as the world relays them in
lockstep, ``world.relay``), and drains them at each tick's watermarks, as ``agents.runtime``
does. Reported per message [us], the best of ``--rounds`` replays in each child (a replay is
tens of milliseconds: the best one is the one no other job interrupted), and the ratio of the
best children:

- ``intake``: ``Inbox.on_relay`` (the relay's decode, then per message key parsing, strict
  decode, plausibility, sequence bookkeeping) plus its share of ``Inbox.drain``;
- ``decode``: ``messages.decode`` of the same payloads alone;
- ``guard``: ``Guard.peer`` of the decoded messages alone;
- ``sense``: ``messages.decode`` of r000's own ``Sense``, per tick (its watermarks and ranges
  name every peer).

    .venv/bin/python bench/peer_intake.py --n 30                       # this tree
    .venv/bin/python bench/peer_intake.py --n 10 30 --against /tmp/base  # and another, interleaved

``--against DIR`` runs an older checkout's ``agents`` and ``comms`` on the same payloads (same
wire bytes), alternately with this tree's, so the ratio compares figures taken moments apart.
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))  # bench/'s own helpers

from trees import in_tree  # noqa: E402


def record(n: int, ticks: int, out: Path) -> dict[str, Any]:
    """Run the swarm in-process and keep every peer message as the wire carries it."""
    import swarm

    from comms import messages
    from comms.schema import AgentSetup, KnownMap
    from experiments import local
    from world.scenario import agent_config, load_scenario
    from world.sim import Sim

    toml = swarm.write(n, out / f"swarm-{n}.toml", duration=ticks * 0.1)
    scenario = load_scenario(str(toml))
    me = scenario.agents[0].id
    known = KnownMap.from_wire(Sim(scenario).geometry.known())
    setup = AgentSetup.from_wire(agent_config(scenario, me))
    config = messages.encode(messages.Config(agent=setup.to_wire(), map=known.to_wire()))
    per_tick: list[list[tuple[str, str, bytes]]] = []
    senses: list[bytes] = []

    class Recording(Sim):  # keeps what the world publishes to r000 each tick
        def sense_all(self, watermarks: Mapping[str, int]) -> list[bytes]:
            payloads = super().sense_all(watermarks)
            senses.append(payloads[0])
            return payloads

    def on_tick(_sim: object, outs: dict[str, Any]) -> None:
        per_tick.append(
            [(m.KIND, a, messages.encode(m)) for a in sorted(outs) if a != me for m in outs[a].net]
        )

    local.Sim = Recording  # type: ignore[misc]
    try:
        local.run_local(scenario, on_tick)
    finally:
        local.Sim = Sim  # type: ignore[misc]
    return {"me": me, "config": config, "ticks": per_tick, "senses": senses}


def child(path: str, rounds: int) -> None:
    """Time the intake with whatever ``agents`` and ``comms`` the path gives."""
    from agents.config import from_config
    from agents.guard import Guard
    from agents.inbox import Inbox
    from comms import messages
    from comms.schema import AgentSetup, KnownMap

    with open(path, "rb") as f:
        rec = pickle.load(f)
    cfg = messages.decode(rec["config"], messages.Config)
    config = from_config(AgentSetup.from_wire(cfg.agent), KnownMap.from_wire(cfg.map))
    guard = Guard(config)
    me, ticks = rec["me"], rec["ticks"]
    run = "bench"
    try:  # lockstep: each tick's messages reach the agent in one Relay, as this tree's world packs it
        from world.relay import carried, pack

        def make_relay(i: int, keys: list[str], payloads: list[bytes]) -> bytes:
            return pack(i, keys, [carried(b) for b in payloads])
    except ImportError:  # a tree from before world.relay.pack: the Relay's plain encoding

        def make_relay(i: int, keys: list[str], payloads: list[bytes]) -> bytes:
            return messages.encode(messages.Relay(i, tuple(keys), tuple(payloads)))

    relays = [
        make_relay(i, [f"rst/{run}/net/{k}/{a}" for k, a, _ in tick], [b for _, _, b in tick])
        for i, tick in enumerate(ticks)
    ]
    kinds: dict[str, Any] = {"pose": messages.Pose, "obstacle": messages.Obstacle}  # as agents.inbox
    payloads = [(b, kinds[k]) for tick in ticks for k, _, b in tick]
    decoded: list[messages.Pose | messages.Obstacle] = [messages.decode(b, cls) for b, cls in payloads]
    marks = []
    i = 0
    for tick in ticks:  # each tick's watermarks: every peer's newest message of that tick
        wm: dict[str, int] = {p: -1 for p in config.peers}
        for m in decoded[i : i + len(tick)]:
            wm[m.sender] = max(wm[m.sender], m.seq)
        i += len(tick)
        marks.append(wm)
    count = len(payloads)
    clock = time.perf_counter
    senses = rec["senses"]
    best = dict.fromkeys(("intake", "decode", "guard", "sense"), float("inf"))
    for _ in range(rounds):
        inbox = Inbox(me, config.peers, guard)
        inbox.start({p: -1 for p in config.peers})
        t0 = clock()
        for relay, wm in zip(relays, marks, strict=True):
            inbox.on_relay(relay)
            inbox.drain(wm)
        t1 = clock()
        for b, cls in payloads:
            messages.decode(b, cls)
        t2 = clock()
        for m in decoded:
            guard.peer(m)
        t3 = clock()
        for b in senses:
            messages.decode(b, messages.Sense)
        t4 = clock()
        assert not inbox.rejected, inbox.rejected  # every message is a good one
        for key, dt in (("intake", t1 - t0), ("decode", t2 - t1), ("guard", t3 - t2)):
            best[key] = min(best[key], dt / count * 1e6)
        best["sense"] = min(best["sense"], (t4 - t3) / len(senses) * 1e6)
    print(json.dumps({"messages": count, **best}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[30], help="numbers of robots")
    ap.add_argument("--ticks", type=int, default=60, help="ticks recorded (and replayed) per N")
    ap.add_argument("--rounds", type=int, default=20, help="replays per child process (the best is kept)")
    ap.add_argument("--repeat", type=int, default=3, help="child processes per tree and N, alternating")
    ap.add_argument("--against", type=Path, help="another source tree to run alternately (the before)")
    ap.add_argument("--child", nargs=2, metavar=("RECORDING", "ROUNDS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]))
        return
    sys.path.insert(0, str(ROOT))
    trees = [ROOT] + ([args.against.resolve()] if args.against else [])
    heads = " ".join(f"{h:>10}" for h in ("intake_us", "decode_us", "guard_us", "sense_us"))
    print(f"{'tree':>8} {'N':>4} {'msgs':>6} {heads}")
    with tempfile.TemporaryDirectory() as d:
        for n in args.n:
            path = Path(d) / f"peers-{n}.pkl"
            with open(path, "wb") as f:
                pickle.dump(record(n, args.ticks, Path(d)), f)
            got: dict[Path, list[dict[str, float]]] = {t: [] for t in trees}
            for _ in range(args.repeat):
                for tree in reversed(trees):  # the before first
                    r = in_tree(tree, [str(HERE / "peer_intake.py"), "--child", str(path), str(args.rounds)])
                    got[tree].append(r)
                    name = "this" if tree == ROOT else "against"
                    cols = " ".join(f"{r[k]:10.2f}" for k in ("intake", "decode", "guard", "sense"))
                    print(f"{name:>8} {n:4d} {r['messages']:6d} {cols}", flush=True)
            if len(trees) > 1:
                ratios = ", ".join(
                    f"{k} x{min(r[k] for r in got[ROOT]) / min(r[k] for r in got[trees[1]]):.2f}"
                    for k in ("intake", "decode", "guard", "sense")
                )
                print(f"  N={n}: this / against, best of {args.repeat} children: {ratios}")


if __name__ == "__main__":
    main()
