"""Success rates per planner over a family of generated local minima (world/generate.py).

``python -m experiments.minima KIND --members 50 --out docs/fidelity/minima`` runs members
1..N of family KIND in-process (``experiments.local.run_local``, the same trajectory hash as
real processes) for each planner, appends one row per run to ``OUT/runs.csv`` and writes
``OUT/table-KIND.md``: per planner the rate of arrivals and of traps, Wilson 95% intervals, and
Fisher's exact test of each planner's arrivals against classic VFF's. A trap is the metrics'
``stalled``: not arrived and no 0.1 m of new progress towards the goal over the last 30 s.
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

from scipy import stats

from experiments.local import run_local
from world.generate import KINDS, scenario_dict
from world.scenario import scenario_from_dict

PLANNERS = ("vff", "vff-90", "vff-com", "vff-com-aux")
COLUMNS = ("kind", "seed", "planner", "arrived", "stalled", "collisions", "time_to_goal", "path_length")


def wilson(k: int, n: int) -> tuple[float, float]:
    ci = stats.binomtest(k, n).proportion_ci(method="wilson")
    return float(ci.low), float(ci.high)


def run_family(kind: str, members: int, out: Path, duration: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs.csv"
    done: set[tuple[str, str, str]] = set()
    if runs.exists():
        with runs.open() as f:
            done = {(r["kind"], r["seed"], r["planner"]) for r in csv.DictReader(f)}
    new = not runs.exists()
    with runs.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(COLUMNS)
        for seed in range(1, members + 1):
            for planner in PLANNERS:
                if (kind, str(seed), planner) in done:
                    continue
                s = scenario_from_dict(scenario_dict(kind, seed, planner, duration))
                a = cast(Mapping[str, Any], run_local(s).result["agents"])["a"]
                w.writerow([kind, seed, planner, int(a["arrived"]), int(a["stalled"]), a["collisions"],
                            a["time_to_goal"] or "", round(a["path_length"], 3)])  # fmt: skip
                f.flush()
    table(kind, runs, out / f"table-{kind}.md")


def table(kind: str, runs: Path, dest: Path) -> None:
    with runs.open() as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == kind]
    lines = [
        f"Family `{kind}` (world/generate.py), members by seed; trapped = stalled (no 0.1 m of progress",
        "over 30 s, not arrived). Wilson 95% intervals; p: Fisher exact, arrivals vs classic vff.",
        "",
        "| planner | n | arrived | 95% CI | trapped | 95% CI | p vs vff |",
        "|---|---|---|---|---|---|---|",
    ]
    base = [r for r in rows if r["planner"] == "vff"]
    for planner in PLANNERS:
        mine = [r for r in rows if r["planner"] == planner]
        n = len(mine)
        if not n:
            continue
        k = sum(int(r["arrived"]) for r in mine)
        t = sum(int(r["stalled"]) for r in mine)
        kb = sum(int(r["arrived"]) for r in base)
        p = stats.fisher_exact([[k, n - k], [kb, len(base) - kb]]).pvalue if base else float("nan")
        (al, ah), (tl, th) = wilson(k, n), wilson(t, n)
        lines.append(
            f"| {planner} | {n} | {k / n:.2f} | {al:.2f}-{ah:.2f} "
            f"| {t / n:.2f} | {tl:.2f}-{th:.2f} | {p:.3g} |"
        )
    dest.write_text("\n".join(lines) + "\n", encoding="utf-8")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--members", type=int, default=50)
    p.add_argument("--duration", type=float, default=150.0, help="[s] simulated time per run")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    run_family(a.kind, a.members, a.out, a.duration)


if __name__ == "__main__":
    main()
