"""In-process throughput: the swarm scene (bench/swarm.py) stepped by the local runner
(``experiments/local.py``: the world's ``Sim`` and every agent's pipeline and receiver in one
process, no messaging), in simulated ticks per CPU second, for this tree and optionally another.

    .venv/bin/python bench/local.py --n 10 30                       # this tree
    .venv/bin/python bench/local.py --n 30 --against /tmp/base      # and an older checkout, interleaved

``--against DIR`` (e.g. ``git archive COMMIT | tar -x -C DIR``) runs the other tree's modules with
this venv's packages, alternating with this tree, ``--repeat`` times: only such side-by-side
ratios mean something on a shared machine. CPU time, not wall time, so other load counts less.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))  # bench/'s own helpers

from trees import in_tree  # noqa: E402

_CHILD = """
import json, sys, time
sys.path.insert(0, {bench!r})
import swarm
from experiments.local import run_local
s = swarm.scenario({n}, duration={duration})
t0 = time.process_time()
r = run_local(s)
print(json.dumps([r.result["ticks"] / (time.process_time() - t0), r.result["trajectory_sha256"]]))
"""


def measure(tree: Path, n: int, duration: float) -> tuple[float, str]:
    """(ticks per CPU second, trajectory hash) of one run of ``tree``'s code, in a fresh process."""
    rate, sha = in_tree(tree, ["-c", _CHILD.format(bench=str(tree / "bench"), n=n, duration=duration)])
    return float(rate), str(sha)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 30], help="robots")
    ap.add_argument("--duration", type=float, default=20.0, help="[s] simulated per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--against", type=Path, help="another tree, run alternately with this one")
    args = ap.parse_args()
    trees = [ROOT] + ([args.against.resolve()] if args.against else [])
    for n in args.n:
        rates: dict[Path, list[float]] = {t: [] for t in trees}
        hashes: dict[Path, set[str]] = {t: set() for t in trees}
        for _ in range(args.repeat):
            for t in reversed(trees):  # the other tree first in each round
                rate, sha = measure(t, n, args.duration)
                rates[t].append(rate)
                hashes[t].add(sha)
        line = f"N = {n}: this tree {statistics.median(rates[ROOT]):.1f} ticks per CPU s"
        if args.against:
            other = trees[1]
            ratios = [a / b for a, b in zip(rates[ROOT], rates[other], strict=True)]
            same = "same hash" if hashes[ROOT] == hashes[other] else "DIFFERENT hashes"
            line += (
                f", {other}: {statistics.median(rates[other]):.1f}; ratio x{statistics.median(ratios):.2f}"
                f" [{min(ratios):.2f}-{max(ratios):.2f}] over {args.repeat} rounds ({same})"
            )
        print(line, flush=True)


if __name__ == "__main__":
    main()
