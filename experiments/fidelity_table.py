"""Per-member rows and rate tables of a finished sweep, for docs/fidelity.md.

``python -m experiments.fidelity_table DIR [DIR ...]`` reads each sweep directory's
``runs/*/result.json`` (written by ``rasteirinho sweep``), writes ``DIR/members.csv`` (one row per
run and agent: the swept values, seed, arrived, time to goal, oscillation, path length, minimum
clearance, minimum agent distance, collisions) and prints, per grid point, each agent's arrival
rate and the collision-free rate with Wilson 95% intervals, and medians of the rest.
``members.csv`` is small and is what the committed tables are computed from: ``--from-csv``
prints the tables again from it alone. ``--chatter`` reads only ``DIR/runs.csv`` and prints, per
grid point, the chattering (``chatter_v``, ``chatter_w``: medians and maxima over every agent),
the rate of runs whose every agent stays under the bound ``CHATTER_BOUND`` (docs/fidelity.md),
arrivals and collision-free runs, and Fisher's test of the first point's rate against the last's.
``--people`` reads a ``people-headon`` sweep's ``runs.csv`` and splits its members by how
squarely the head-on person ``p1`` walks at the robot: the angle [deg] between the person's
path and the robot's start-goal line (from each member's perturbed scenario), within
``SQUARE_DEG`` or not, with the rate of runs in which ``p1`` touched the robot in each and
Fisher's test between them.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
from collections import defaultdict
from pathlib import Path

from experiments.fidelity import fisher, rate

SQUARE_DEG = 2.5  # [deg] a person within this of the robot's line walks squarely at it
CHATTER_BOUND = 0.4 / 0.15  # γ / v_max: one reversal per 0.375 m, full speed for 1/γ [1/m]

FIELDS = (
    "arrived",
    "time_to_goal",
    "oscillation",
    "path_length",
    "min_clearance",
    "min_agent_distance",
    "collisions",
)


def members(sweep: Path) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    runs = {r["point"] + "-s" + r["seed"]: r for r in csv.DictReader((sweep / "runs.csv").open())}
    header = list(next(iter(runs.values())))
    swept = header[1 : header.index("seed")]  # runs.csv: point, the swept keys, seed, ...
    for run_id, row in sorted(runs.items()):
        res = json.loads((sweep / "runs" / run_id / "result.json").read_text())
        for agent, m in sorted(res["agents"].items()):
            out: dict[str, object] = {
                "point": row["point"],
                **{k: row[k] for k in swept},
                "seed": int(row["seed"]),
            }
            out["agent"] = agent
            out.update({f: m.get(f) for f in FIELDS})
            out["run_collisions"] = res["collisions"]
            rows.append(out)
    return rows


def write(sweep: Path, rows: list[dict[str, object]]) -> None:
    with (sweep / "members.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _f(v: object) -> float | None:
    return None if v in (None, "", "None") else float(v)  # type: ignore[arg-type]


def table(name: str, rows: list[dict[str, object]]) -> str:
    by: dict[tuple[str, str], list[dict[str, object]]] = defaultdict(list)
    for r in rows:
        by[(str(r["point"]), str(r["agent"]))].append(r)
    keys = [k for k in rows[0] if k not in ("point", "seed", "agent", "run_collisions", *FIELDS)]
    lines = [
        f"{name} | point | agent | arrived | collision-free | median time to goal [s] | "
        "median oscillation [1/m] | median min agent distance [m] | median min clearance [m]",
        "|".join(["---"] * 9),
    ]
    for (point, agent), rs in sorted(by.items()):
        label = ", ".join(f"{k}={rs[0][k]}" for k in keys) or "as written"
        arrived = rate(str(r["arrived"]) in ("True", "true", "1") for r in rs)
        free = rate(int(float(str(r["run_collisions"]))) == 0 for r in rs)

        def med(field: str, rs: list[dict[str, object]] = rs) -> str:
            vals = [v for v in (_f(r[field]) for r in rs) if v is not None]
            return f"{statistics.median(vals):.2f}" if vals else "-"

        lines.append(
            f"{label} | {point} | {agent} | {arrived} | {free} | {med('time_to_goal')} | "
            f"{med('oscillation')} | {med('min_agent_distance')} | {med('min_clearance')}"
        )
    return "\n".join(lines)


def chatter(sweep: Path, bound: float = CHATTER_BOUND) -> str:
    """The chattering table of a sweep's runs.csv (see the module doc)."""
    rows = list(csv.DictReader((sweep / "runs.csv").open()))
    header = list(rows[0])
    swept = header[1 : header.index("seed")]
    agents = sorted({k.split(".")[0] for k in header if k.endswith(".chatter_v")})
    lines = [
        f"{sweep.name} | point | n | chatter_v median / max [1/m] | chatter_w median / max [1/m] | "
        f"every agent <= {bound:.2f}/m | every agent arrived | collision-free",
        "|".join(["---"] * 8),
    ]
    rates = []
    for point in sorted({r["point"] for r in rows}):
        rs = [r for r in rows if r["point"] == point]
        cv = [float(r[f"{a}.chatter_v"]) for r in rs for a in agents]
        cw = [float(r[f"{a}.chatter_w"]) for r in rs for a in agents]
        under = rate(
            all(max(float(r[f"{a}.chatter_v"]), float(r[f"{a}.chatter_w"])) <= bound for a in agents)
            for r in rs
        )
        arrived = rate(all(r[f"{a}.arrived"] in ("1", "True") for a in agents) for r in rs)
        free = rate(int(r["collisions"]) == 0 for r in rs)
        label = ", ".join(f"{k}={rs[0][k]}" for k in swept) or "as written"
        rates.append(under)
        lines.append(
            f"{label} | {point} | {len(rs)} | {statistics.median(cv):.2f} / {max(cv):.2f} | "
            f"{statistics.median(cw):.2f} / {max(cw):.2f} | {under} | {arrived} | {free}"
        )
    if len(rates) >= 2:
        lines.append(f"under the bound, first vs last point: Fisher p = {fisher(rates[0], rates[-1]):.2g}")
    return "\n".join(lines)


def people(sweep: Path, square: float = SQUARE_DEG) -> str:
    """The head-on person's contacts, split by the angle of its path to the robot's line."""
    from world.scenario import load_scenario  # only this table needs the scenarios

    groups: dict[bool, list[bool]] = {True: [], False: []}
    for r in csv.DictReader((sweep / "runs.csv").open()):
        s = load_scenario("people-headon", [f"seed={r['seed']}"])
        (a,) = s.agents
        (p1,) = [m for m in s.movers if m.id == "p1"]
        (x0, y0), (x1, y1) = p1.path[0], p1.path[1]
        walk = math.atan2(y0 - y1, x0 - x1)  # reversed: the direction the person comes from
        line = math.atan2(a.goal[1] - a.start[1], a.goal[0] - a.start[0])
        off = abs(math.degrees(math.remainder(walk - line, math.tau)))
        groups[off <= square].append("p1" in r["a.collided_with"])
    on, off_ = rate(groups[True]), rate(groups[False])
    return (
        f"{sweep.name}: p1 within {square} deg of the robot's line: touched in {on}; "
        f"farther off: touched in {off_}; Fisher p = {fisher(on, off_):.2g}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--from-csv", action="store_true", help="read DIR/members.csv instead of the runs")
    ap.add_argument("--chatter", action="store_true", help="the chattering table from DIR/runs.csv")
    ap.add_argument("--people", action="store_true", help="people-headon: contacts by the person's angle")
    args = ap.parse_args()
    for d in args.dirs:
        if args.people:
            print(people(d))
            continue
        if args.chatter:
            print(chatter(d))
            print()
            continue
        if args.from_csv:
            rows: list[dict[str, object]] = list(csv.DictReader((d / "members.csv").open()))
        else:
            rows = members(d)
            write(d, rows)
        print(table(d.name, rows))
        print()


if __name__ == "__main__":
    main()
