"""Success rates per planner over a family of generated local minima (world/generate.py).

``python -m experiments.minima KIND --members 50 [--set KEY=VALUE ...] --out DIR`` runs members
1..N of family KIND in-process (``experiments.local.run_local``, the same trajectory hash as
real processes) for each planner, appends one row per run to ``OUT/runs.csv`` and writes
``OUT/table-KIND.md``: per planner the rate of arrivals and of traps, Wilson 95% intervals, and
Fisher's exact test of each planner's arrivals against classic VFF's. A trap is the metrics'
``stalled``: not arrived and no 0.1 m of new progress towards the goal over the last 30 s.
``--set`` overrides any scenario key on every member (e.g. ``agent_defaults.controller.force_tau
=2.5``); the overrides are the row's ``config`` column, and each (config, kind) gets its own table.
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

from experiments.local import run_local
from experiments.stats import fisher as fisher_test
from experiments.stats import wilson
from world.generate import KINDS, scenario_dict
from world.overrides import apply_overrides
from world.scenario import scenario_from_dict

PLANNERS = ("vff", "vff-90", "vff-com", "vff-com-aux")
COLUMNS = (
    *("config", "kind", "seed", "planner"),
    *("arrived", "stalled", "collisions", "time_to_goal", "path_length"),
)


def run_family(
    kind: str,
    members: int,
    out: Path,
    duration: float,
    sets: Sequence[str] = (),
    planners: Sequence[str] = PLANNERS,
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs.csv"
    config = " ".join(sets) or "default"
    done: set[tuple[str, str, str, str]] = set()
    if runs.exists():
        with runs.open() as f:
            done = {(r["config"], r["kind"], r["seed"], r["planner"]) for r in csv.DictReader(f)}
    new = not runs.exists()
    with runs.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(COLUMNS)
        for seed in range(1, members + 1):
            for planner in planners:
                if (config, kind, str(seed), planner) in done:
                    continue
                tree = apply_overrides(scenario_dict(kind, seed, planner, duration), sets, f"{kind}-{seed}")
                a = cast(Mapping[str, Any], run_local(scenario_from_dict(tree)).result["agents"])["a"]
                outcome = [int(a["arrived"]), int(a["stalled"]), a["collisions"], a["time_to_goal"] or ""]
                w.writerow([config, kind, seed, planner, *outcome, round(a["path_length"], 3)])
                f.flush()
    pairs = (x.partition("=") for x in sets)
    suffix = "".join(f"-{key.rsplit('.', 1)[-1]}-{value.strip(chr(34))}" for key, _, value in pairs)
    # e.g. table-u-trap-force_tau-2.5.md, table-u-trap-weights-variable.md
    table(kind, config, runs, out / f"table-{kind}{suffix}.md")


def table(kind: str, config: str, runs: Path, dest: Path) -> None:
    with runs.open() as f:
        every = [r for r in csv.DictReader(f) if r["kind"] == kind]
    rows = [r for r in every if r["config"] == config]
    lines = [
        f"Family `{kind}` (world/generate.py), configuration `{config}`, members by seed;",
        "trapped = stalled (no 0.1 m of progress over 30 s, not arrived). Wilson 95% intervals;",
        "p: Fisher exact on arrivals, against classic vff in this configuration and against the",
        "same planner in the default configuration.",
        "",
        "| planner | n | arrived | 95% CI | trapped | 95% CI | p vs vff | p vs default |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def arrivals(planner: str, among: list[dict[str, str]]) -> tuple[int, int]:
        mine = [r for r in among if r["planner"] == planner]
        return sum(int(r["arrived"]) for r in mine), len(mine)

    def fisher(a: tuple[int, int], b: tuple[int, int]) -> str:
        if not (a[1] and b[1]):
            return "-"
        return f"{fisher_test(a[0], a[1], b[0], b[1]).p:.3g}"

    default = [r for r in every if r["config"] == "default"]
    for planner in dict.fromkeys(r["planner"] for r in rows):
        k, n = arrivals(planner, rows)
        t = sum(int(r["stalled"]) for r in rows if r["planner"] == planner)
        arr, trap = wilson(k, n), wilson(t, n)
        (al, ah), (tl, th) = (arr.low, arr.high), (trap.low, trap.high)
        vs_vff = fisher((k, n), arrivals("vff", rows))
        vs_default = fisher((k, n), arrivals(planner, default)) if config != "default" else "-"
        lines.append(
            f"| {planner} | {n} | {k / n:.2f} | {al:.2f}-{ah:.2f} "
            f"| {t / n:.2f} | {tl:.2f}-{th:.2f} | {vs_vff} | {vs_default} |"
        )
    dest.write_text("\n".join(lines) + "\n", encoding="utf-8")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--members", type=int, default=50)
    p.add_argument("--duration", type=float, default=300.0, help="[s] simulated time per run")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key")
    p.add_argument("--planners", default=",".join(PLANNERS), help="comma-separated (default: %(default)s)")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    run_family(a.kind, a.members, a.out, a.duration, a.set, a.planners.split(","))


if __name__ == "__main__":
    main()
