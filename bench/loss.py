"""Benchmark of comms/loss.py: microseconds per Link.fate() call, and per ledger/queue operation.

Run: .venv/bin/python bench/loss.py [--n 200000]
"""

from __future__ import annotations

import argparse
import time

from comms.loss import DelayQueue, Ledger, Link, LinkSpec

SPECS = {
    "perfect": LinkSpec(model="perfect"),
    "bernoulli 10%": LinkSpec(model="bernoulli", loss=0.1),
    "gilbert-elliott": LinkSpec(model="gilbert-elliott", p=0.05, r=0.3, h=0.2, k=0.99),
    "g-e + uniform jitter + dup": LinkSpec(
        model="gilbert-elliott", p=0.05, r=0.3, h=0.2, k=0.99, delay=0.05, jitter=0.05, duplicate=0.01
    ),
    "bernoulli + normal jitter": LinkSpec(loss=0.1, delay=0.1, jitter=0.05, jitter_dist="normal"),
}


def us_per_call(seconds: float, n: int) -> float:
    return seconds / n * 1e6  # [µs]


def main(n: int) -> None:
    dt = 0.1  # [s]
    print(f"{n} calls each")
    for name, spec in SPECS.items():
        link = Link(spec, 1, "r1", "r2", "pose", dt)
        start = time.perf_counter()
        for seq in range(n):
            link.fate(seq, 1.0)
        print(f"fate() {name:<28s} {us_per_call(time.perf_counter() - start, n):6.2f} µs")

    start = time.perf_counter()
    for _ in range(1_000):
        Link(SPECS["gilbert-elliott"], 1, "r1", "r2", "pose", dt)
    print(f"Link() construction              {us_per_call(time.perf_counter() - start, 1_000):6.2f} µs")

    link = Link(SPECS["g-e + uniform jitter + dup"], 1, "r1", "r2", "pose", dt)
    fates = [link.fate(seq, 1.0) for seq in range(n)]
    ledger = Ledger()
    start = time.perf_counter()
    for seq, fate in enumerate(fates):
        ledger.record("r1", "pose", seq, fate)
    print(f"Ledger.record()                  {us_per_call(time.perf_counter() - start, n):6.2f} µs")

    queue = DelayQueue()
    start = time.perf_counter()
    for seq, fate in enumerate(fates):
        queue.push(seq + fate.delay_ticks, seq)
        queue.pop_due(seq)
    print(f"DelayQueue push + pop_due        {us_per_call(time.perf_counter() - start, n):6.2f} µs")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200_000, help="calls per measurement")
    main(parser.parse_args().n)
