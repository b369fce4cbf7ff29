"""The wire codec: ``msgpack`` (what the project uses, with its strict checks in ``comms.messages``)
against ``msgspec.msgpack`` (typed decoding into a ``msgspec.Struct``), encode + decode of a
``Sense`` and a ``Command`` as the world and the agents exchange them every tick.

    .venv/bin/python bench/codec.py [--n 20000] [--repeats 5]

``msgspec`` is not a dependency of the project; install it to run this (``pip install msgspec``).
Reported as ratios against ``comms.messages`` measured in the same run (best of ``--repeats``,
interleaved, in CPU time so other processes' load counts less), and the round trip as a share of
one agent's ``pipeline.tick`` (the best of three runs' means); the absolute figures vary by machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from comms import messages

try:
    import msgspec
except ImportError:  # pragma: no cover - the bench's own optional dependency
    sys.exit("bench/codec.py needs msgspec: .venv/bin/pip install msgspec")


class Sense(msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag="sense", tag_field="kind"):
    version: int
    tick: int
    t: float
    gyro: float
    compass: float | None
    odo_left: float
    odo_right: float
    fix: tuple[float, ...] | None
    depth: bytes
    watermarks: dict[str, int]
    ranges: dict[str, float]
    true_pose: tuple[float, ...] | None = None


class Command(msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag="cmd", tag_field="kind"):
    version: int
    tick: int
    v: float
    w: float
    seq: int
    est: tuple[float, ...]
    done: bool


def samples(peers: int) -> tuple[messages.Sense, messages.Command]:
    """A Sense of a 160-column camera and a Command, as in a run of ``peers + 1`` agents."""
    ids = [f"a{i}" for i in range(1, peers + 1)]
    rng = np.random.default_rng(1)
    sense = messages.Sense(
        tick=1234,
        t=61.7,
        gyro=0.013,
        compass=1.2,
        odo_left=0.0101,
        odo_right=0.0099,
        fix=(2.5, 3.25),
        depth=messages.pack_f32(rng.uniform(0.5, 4.0, 160)),
        watermarks={p: 300 for p in ids},
        ranges={p: 1.5 for p in ids},
    )
    cmd = messages.Command(
        tick=1234,
        v=0.12,
        w=-0.3,
        seq=310,
        est=(2.49, 3.26, 1.19),
        done=False,
    )
    return sense, cmd


def best(fn: Callable[[], object], n: int) -> float:
    t0 = time.process_time()
    for _ in range(n):
        fn()
    return (time.process_time() - t0) / n


def agent_tick_time(scenario: str, ticks: int) -> float:
    """Mean wall time [s] of one agent's ``pipeline.tick`` over the first ``ticks`` of a run
    (the first agent of ``scenario``, stepped in-process as ``experiments.local`` does)."""
    from agents import pipeline
    from experiments.local import run_local
    from world.scenario import load_scenario

    total, n = 0.0, 0
    dt = load_scenario(scenario).world.dt
    s = load_scenario(scenario, [f"duration={ticks * dt}"])
    real = pipeline.tick

    def timed(*a: Any) -> Any:
        nonlocal total, n
        t0 = time.process_time()
        out = real(*a)
        total += time.process_time() - t0
        n += 1
        return out

    pipeline.tick = timed  # type: ignore[assignment]
    try:
        run_local(s)
    finally:
        pipeline.tick = real  # type: ignore[assignment]
    return total / max(1, n)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="round trips per timing")
    ap.add_argument("--repeats", type=int, default=5, help="timings per codec (the best is kept)")
    ap.add_argument("--peers", type=int, default=3, help="peers named in the watermarks and links")
    ap.add_argument("--scenario", default="t3", help="whose agent tick the codec is compared with")
    args = ap.parse_args(argv)
    sense, cmd = samples(args.peers)
    enc = msgspec.msgpack.Encoder()
    decoders = {Sense: msgspec.msgpack.Decoder(Sense), Command: msgspec.msgpack.Decoder(Command)}
    rows = []
    for msg, struct in ((sense, Sense), (cmd, Command)):
        wire = messages.encode(msg)
        typed = msgspec.msgpack.decode(wire, type=struct)  # the same bytes decode to the struct
        assert msgspec.to_builtins(typed)["tick"] == msg.tick
        dec = decoders[struct]

        def ours(m: Any = msg) -> object:
            return messages.decode(messages.encode(m))

        def raw(m: Any = msg) -> object:  # the msgpack package alone, without our strict checks
            return msgpack.unpackb(messages.encode(m), raw=False)

        def spec(t: Any = typed, d: Any = dec) -> object:
            return d.decode(enc.encode(t))

        times: dict[str, list[float]] = {"ours": [], "raw": [], "msgspec": []}
        for _ in range(args.repeats):  # interleaved: a load spike hits all three
            times["ours"].append(best(ours, args.n))
            times["raw"].append(best(raw, args.n))
            times["msgspec"].append(best(spec, args.n))
        base = min(times["ours"])
        rows.append((msg.KIND, len(wire), base / min(times["raw"]), base / min(times["msgspec"]), base))
    tick = min(agent_tick_time(args.scenario, 400) for _ in range(3))
    print(f"encode+decode, best of {args.repeats} x {args.n}; speed-up against comms.messages,")
    print(f"and comms.messages' round trip as a share of one {args.scenario} agent's pipeline.tick:")
    print(f"{'message':8} {'bytes':>6} {'msgpack, unchecked':>19} {'msgspec.msgpack':>16} {'of a tick':>10}")
    for kind, size, r_raw, r_spec, base in rows:
        print(f"{kind:8} {size:6d} {r_raw:18.2f}x {r_spec:15.2f}x {100 * base / tick:9.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
