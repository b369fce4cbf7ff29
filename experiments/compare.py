"""Planners side by side: ``rasteirinho compare SCENARIO... --planners A,B,... --seeds N --out DIR``.

Per scenario one sweep (``experiments.sweep``) in ``DIR/<scenario>/`` whose first axis is the
planner: the value of ``agent_defaults.planner`` is the whole table: the scenario's own table for
the planner the scenario names (its tuned parameters), ``{name = "<planner>"}`` for the others (at
their registered defaults; a planner with a ``radius`` parameter is told the robot's size, its
default plus the scenario's robot radius minus the 0.2 m the defaults assume). Every ``--set``
is another axis (``--set comms.pose.loss=0,0.5``: which planner degrades least under pose loss),
so the runs are seeded and an interrupted compare resumes (the rows in ``runs.csv``).

Engines: ``processes`` (default) runs every member as real processes through ``run_sweep``;
``local`` steps the same runs in this machine's processes with ``experiments.local.run_local``
(the same trajectory hash as the processes, the same ``runs.csv`` columns and summary files), J
runs at a time: no start-up cost, for big grids on a small machine.

Outputs per scenario, beside the sweep's own files: ``compare.md`` and ``compare.csv`` (per
planner: success, collision and deadlock rates with Wilson 95% intervals; time to goal, path
length and IAE over the successful runs, min clearance and collisions over all, Student-t 95%;
Fisher's exact test of each planner's success against the reference planner), ``pairs.csv``
(every pair of planners: Fisher on success, Mann-Whitney on time, path and IAE),
``trajectories.png`` (one member per planner, replayed in-process, its hash checked against the
run's) and ``bars.png`` (each metric with its interval).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comms.osutil import write_atomic
from experiments.stats import Estimate, Test, bootstrap_mean_ci, fisher, mann_whitney, mean_ci, rate_ci
from experiments.status import BAD_INPUT, FAILED, INTERRUPTED, bad_input
from experiments.summary import interval_text, number
from world.scenario import Scenario, ScenarioError

PLANNERS = ("vff-com", "vfh+", "vfh+d", "orca", "apf", "dwa", "mpc")
PLANNER_KEY = "agent_defaults.planner"
ENGINES = ("processes", "local")
BASE_RADIUS = 0.2  # [m] the robot the planners' defaults are for (AgentDefaults.radius)

# (column, heading, kind, over): kind "rate" (Wilson), "mean" (Student t) or "count" (bootstrap
# of the mean, experiments.stats.bootstrap_mean_ci); over "all" runs
# completed or only the "successful" ones (the VFH+D paper's Table 3 leaves failed trials out)
METRICS = (
    ("success", "success", "rate", "all"),
    ("clean", "success without collision", "rate", "all"),
    ("collision", "collision rate", "rate", "all"),
    ("deadlock", "deadlock rate", "rate", "all"),
    ("time_to_goal", "time to goal [s]", "mean", "successful"),
    ("path_length", "path length [m]", "mean", "successful"),
    ("iae", "IAE [m·s]", "mean", "successful"),
    ("min_clearance", "min clearance [m]", "mean", "all"),
    ("collisions", "collisions per run", "count", "all"),
    ("plan_ms", "plan time per tick [ms]", "mean", "all"),
)
PAIR_TESTS = (
    ("success", "fisher"),
    ("clean", "fisher"),
    ("collision", "fisher"),
    ("time_to_goal", "mann-whitney"),
    ("path_length", "mann-whitney"),
    ("iae", "mann-whitney"),
)


@dataclass(frozen=True)
class CompareSpec:
    scenarios: tuple[str, ...]  # built-in names or .toml paths
    planners: tuple[str, ...] = PLANNERS
    seeds: int = 30
    out: Path = Path("out/compare")
    sets: tuple[str, ...] = ()  # further swept keys, KEY=V1,V2,...
    seed_base: int = 0
    jobs: int = 1
    engine: str = "processes"
    duration: float | None = None  # [s] overrides every scenario's time limit
    reference: str | None = None  # the planner the others are tested against; None: the first
    plots: bool = True
    quiet: bool = False


@dataclass(frozen=True)
class Row:
    """One planner (and value of every further axis) of one scenario: its estimates and samples."""

    planner: str
    others: tuple[str, ...]  # the further axes' values
    runs: int  # completed runs (status 0)
    failed: int  # runs with status 1, left out
    estimates: Mapping[str, Estimate]
    samples: Mapping[str, tuple[float, ...]]


def _toml(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise ValueError(f"cannot write {v!r} as a TOML value")


def planner_value(name: str, scenario: Scenario) -> str:
    """The TOML inline table the planner axis takes for ``name`` in ``scenario``: the scenario's
    own planner table when it names this planner (its tuned parameters), otherwise the planner's
    defaults, with the robot's size for a planner that has a ``radius``."""
    from agents.planning import planner_class

    own = dict(scenario.agent_defaults.planner)
    if own.get("name") == name:
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in own.items()) + "}"
    radii = {a.radius for a in scenario.agents}
    fields: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(planner_class(name))}
    if "radius" in fields and len(radii) == 1 and (r := radii.pop()) != BASE_RADIUS:
        return f'{{name = "{name}", radius = {round(float(fields["radius"]) + r - BASE_RADIUS, 6)!r}}}'
    return f'{{name = "{name}"}}'


def sweep_sets(spec: CompareSpec, scenario: Scenario) -> tuple[str, ...]:
    values = ",".join(planner_value(p, scenario) for p in spec.planners)
    extra = (f"duration={spec.duration!r}",) if spec.duration is not None else ()
    return (f"{PLANNER_KEY}={values}", *spec.sets, *extra)


def check(spec: CompareSpec) -> dict[str, Scenario]:
    """Every scenario validated with every planner, before anything runs; raises ScenarioError."""
    from agents.planning import planner_names
    from experiments.sweep import parse_axes
    from experiments.validate import validated

    known = planner_names()
    for p in spec.planners:
        if p not in known:
            raise ScenarioError("--planners", p, "unknown planner", f"choose from {', '.join(known)}")
    if len(set(spec.planners)) != len(spec.planners) or not spec.planners:
        raise ScenarioError(
            "--planners", ",".join(spec.planners), "empty or repeated", "name each planner once"
        )
    if spec.reference is not None and spec.reference not in spec.planners:
        raise ScenarioError("--reference", spec.reference, "not among --planners", "name one of them")
    if spec.engine not in ENGINES:
        raise ScenarioError("--engine", spec.engine, "unknown engine", f"choose from {', '.join(ENGINES)}")
    for text in spec.sets:
        key = text.partition("=")[0].strip()
        if key == PLANNER_KEY or key.startswith(PLANNER_KEY + ".") or key in ("seed", "duration"):
            raise ScenarioError(
                "--set", text, "compare sweeps this itself", "use --planners, --seeds, --duration"
            )
    found: dict[str, Scenario] = {}
    for source in spec.scenarios:
        base = validated(source, ("duration=1.0",) if spec.duration is not None else ())
        if base.name in found:
            raise ScenarioError(source, "name", f"scenario {base.name!r} given twice", "name each once")
        file = Path(source).name if source.endswith(".toml") else f"{source}.toml"
        from experiments.sweep import expand

        axes = parse_axes(sweep_sets(spec, base), file)
        for point in expand(axes):
            validated(source, (*point.overrides(axes), f"seed={spec.seed_base}"))
        found[base.name] = base
    return found


def run_compare(spec: CompareSpec) -> int:
    """Every scenario's sweep, then its tables and plots; 0 done, 1 a run failed, 2 bad input, 130."""
    if spec.seeds < 1 or spec.jobs < 1:
        return bad_input(f"--seeds and --jobs must be at least 1, not {spec.seeds} and {spec.jobs}")
    try:
        scenarios = check(spec)
    except ScenarioError as e:
        return bad_input(str(e))
    worst = 0
    for source, (name, scenario) in zip(spec.scenarios, scenarios.items(), strict=True):
        out = spec.out / name
        sets = sweep_sets(spec, scenario)
        try:
            if spec.engine == "processes":
                from experiments.sweep import SweepSpec, run_sweep

                status = run_sweep(
                    SweepSpec(
                        source=source,
                        sets=sets,
                        seeds=spec.seeds,
                        out=out,
                        seed_base=spec.seed_base,
                        jobs=spec.jobs,
                        quiet=True,
                    )
                )
            else:
                from experiments.compare_local import run_local_sweep

                status = run_local_sweep(source, sets, spec.seeds, spec.seed_base, spec.jobs, out, spec.quiet)
        except KeyboardInterrupt:
            status = INTERRUPTED
        if status in (BAD_INPUT, INTERRUPTED):
            if status == INTERRUPTED:
                print(
                    f"rasteirinho: compare interrupted in {name}; rerun the same command to resume",
                    file=sys.stderr,
                )
            return status
        worst = max(worst, status)
        rows = tables(spec, source, sets, out)
        if spec.plots:
            from experiments.compare_plot import bars, trajectories

            bars(rows, name, out / "bars.png")
            if not trajectories(spec, source, sets, out, out / "trajectories.png"):
                worst = FAILED
        if not spec.quiet:
            print((out / "compare.md").read_text(encoding="utf-8"))
    return worst


# ---------------------------------------------------------------------------------------- tables


def read_runs(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def run_metrics(r: Mapping[str, str]) -> dict[str, float | None]:
    """One run's values of METRICS from its runs.csv row (IAE and plan time: the mean over its
    agents)."""
    ids = sorted({c.rsplit(".", 1)[0] for c in r if c.endswith(".iae")})
    iaes = [x for x in (number(r.get(f"{a}.iae")) for a in ids) if x is not None]
    plans = [x for x in (number(r.get(f"{a}.plan_ms")) for a in ids) if x is not None]
    return {
        "success": number(r.get("success")),
        "clean": None
        if number(r.get("success")) is None
        else float(number(r.get("success")) == 1 and number(r.get("collision")) == 0),
        "collision": number(r.get("collision")),
        "deadlock": number(r.get("deadlock")),
        "time_to_goal": number(r.get("mean_time_to_goal")),
        "path_length": number(r.get("mean_path_length")),
        "iae": sum(iaes) / len(iaes) if iaes else None,
        "min_clearance": number(r.get("min_clearance")),
        "collisions": number(r.get("collisions")),
        "plan_ms": sum(plans) / len(plans) if plans else None,
    }


def build_rows(runs: Sequence[Mapping[str, str]], axes: Sequence[Any], names: Mapping[str, str]) -> list[Row]:
    """Per planner (axis 0) and combination of the further axes, in grid order (``others``: the
    values of the further axes with more than one value)."""
    from experiments.sweep import expand

    out = []
    for point in expand(axes):
        mine = [r for r in runs if tuple(r.get(a.key, "") for a in axes) == point.values]
        ok = [run_metrics(r) for r in mine if r.get("status") == "0"]
        samples: dict[str, tuple[float, ...]] = {}
        estimates: dict[str, Estimate] = {}
        for col, _, kind, over in METRICS:
            use = ok if over == "all" else [m for m in ok if m["success"] == 1]
            xs = tuple(x for x in (m[col] for m in use) if x is not None and math.isfinite(x))
            samples[col] = xs
            interval = {"rate": rate_ci, "mean": mean_ci, "count": bootstrap_mean_ci}[kind]
            estimates[col] = interval(xs)
        failed = sum(1 for r in mine if r.get("status") == "1")
        shown = tuple(v for v, a in zip(point.values[1:], axes[1:], strict=True) if len(a.values) > 1)
        out.append(Row(names[point.values[0]], shown, len(ok), failed, estimates, samples))
    return out


def pair_test(a: Row, b: Row, col: str) -> Test:
    """b against a: Fisher on a rate, Mann-Whitney on a mean."""
    if any(c == col and kind == "rate" for c, _, kind, _ in METRICS):
        ka, kb = (sum(1 for x in r.samples[col] if x) for r in (a, b))
        return fisher(ka, len(a.samples[col]), kb, len(b.samples[col]))
    return mann_whitney(a.samples[col], b.samples[col])


def _p(t: Test) -> str:
    return "n/a" if math.isnan(t.p) else f"{t.p:.2g}"


def tables(spec: CompareSpec, source: str, sets: Sequence[str], out: Path) -> list[Row]:
    """compare.md, compare.csv and pairs.csv of one scenario's sweep; returns the rows."""
    from experiments.sweep import parse_axes

    axes = parse_axes(sets, source)
    names = dict(zip(axes[0].values, spec.planners, strict=True))
    rows = build_rows(read_runs(out / "runs.csv"), axes, names)
    ref_name = spec.reference or spec.planners[0]
    others = [a.key for a in axes[1:] if len(a.values) > 1]  # the further axes that vary
    refs = {r.others: r for r in rows if r.planner == ref_name}

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["planner", *others, "runs", "failed"]
    for col, *_ in METRICS:
        head += [f"{col}.mean", f"{col}.ci_low", f"{col}.ci_high", f"{col}.n"]
    w.writerow([*head, f"success_vs_{ref_name}.fisher_p"])
    for r in rows:
        cells: list[object] = [r.planner, *r.others, r.runs, r.failed]
        for col, *_ in METRICS:
            e = r.estimates[col]
            cells += [*("" if math.isnan(x) else repr(x) for x in (e.mean, e.low, e.high)), e.n]
        p = pair_test(refs[r.others], r, "success").p if r.planner != ref_name else math.nan
        w.writerow([*cells, "" if math.isnan(p) else repr(p)])
    write_atomic(out / "compare.csv", buf.getvalue().encode())

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [*others, "metric", "test", "first", "second", "first_mean", "second_mean", "p", "significant"]
    )
    for i, a in enumerate(rows):
        for b in rows[i + 1 :]:
            if a.others != b.others:
                continue
            for col, name in PAIR_TESTS:
                t = pair_test(a, b, col)
                means = (a.estimates[col].mean, b.estimates[col].mean)
                w.writerow(
                    [
                        *a.others,
                        col,
                        name,
                        a.planner,
                        b.planner,
                        *("" if math.isnan(m) else f"{m:.6g}" for m in means),
                        _p(t),
                        int(t.significant),
                    ]
                )
    write_atomic(out / "pairs.csv", buf.getvalue().encode())

    title = Path(source).stem if source.endswith(".toml") else source
    seeds = sorted({int(x) for x in (r.get("seed", "") for r in read_runs(out / "runs.csv")) if x.isdigit()})
    lines = [
        f"### {title}",
        "",
        f"{len(seeds)} seeds per planner ({seeds[0]}..{seeds[-1]})" if seeds else "no runs",
        "",
        "| planner | "
        + "".join(f"{k} | " for k in others)
        + "runs | "
        + " | ".join(h for _, h, _, _ in METRICS)
        + f" | success vs {ref_name} (Fisher p) |",
        "|---|" + "---|" * len(others) + "---:|" + "---:|" * len(METRICS) + "---:|",
    ]
    for r in rows:
        runs = f"{r.runs}" + (f" ({r.failed} failed)" if r.failed else "")
        texts = [interval_text(r.estimates[c]) for c, *_ in METRICS]
        vs = "-" if r.planner == ref_name else _p(pair_test(refs[r.others], r, "success"))
        lines.append(
            f"| {r.planner} | "
            + "".join(f"{v} | " for v in r.others)
            + f"{runs} | "
            + " | ".join(texts)
            + f" | {vs} |"
        )
    lines += [
        "",
        "Rates: Wilson 95% intervals; means: Student-t 95% intervals; collisions per run: percentile "
        "bootstrap 95% intervals of the mean. Time to goal, path length and "
        "IAE (the integral of the distance to the goal, averaged over the agents) are over the "
        "successful runs only, as in the VFH+D paper's Table 3; min clearance (robot rim to the "
        "nearest static obstacle) and collisions over every run. Plan time per tick: the wall time of "
        "one planner call, measured by each agent (mean over the run and its agents; it depends on "
        "the machine and its load: compare planners within one table, and see bench/planners.py "
        "for each planner's cost per call on its own).",
        "",
    ]
    write_atomic(out / "compare.md", "\n".join(lines).encode())
    return rows


def keep_json(path: Path, data: Mapping[str, Any]) -> None:
    write_atomic(path, json.dumps(data, separators=(",", ":")).encode())


# ------------------------------------------------------------------------------------------- CLI


def add_parser(sub: Any) -> None:
    cp = sub.add_parser("compare", help="planners side by side over seeded families: tables, plots, tests")
    cp.add_argument("scenario", nargs="+", help="built-in scenario names or .toml paths")
    cp.add_argument(
        "--planners", default=",".join(PLANNERS), help=f"comma list (default {','.join(PLANNERS)})"
    )
    cp.add_argument("--seeds", type=int, required=True, help="members per planner (seeds S .. S+N-1)")
    cp.add_argument("--seed-base", type=int, default=0, help="first seed S (default 0)")
    cp.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...", help="a further swept key")
    cp.add_argument("--duration", type=float, help="override every scenario's simulated time limit [s]")
    cp.add_argument("--jobs", type=int, default=1, help="runs in parallel (default 1)")
    cp.add_argument("--out", type=Path, required=True, help="one sweep per scenario in DIR/<scenario>/")
    cp.add_argument(
        "--engine",
        choices=ENGINES,
        default="processes",
        help="processes (default: real processes per run) or local (in-process, same hash)",
    )
    cp.add_argument(
        "--reference", help="the planner the others' success is tested against (default: the first)"
    )
    cp.add_argument("--no-plots", action="store_true", help="tables only")
    cp.add_argument("--quiet", action="store_true", help="no progress or tables on the terminal")


def cmd_compare(args: Any) -> int:
    spec = CompareSpec(
        scenarios=tuple(args.scenario),
        planners=tuple(p.strip() for p in args.planners.split(",") if p.strip()),
        seeds=args.seeds,
        out=args.out,
        sets=tuple(args.set),
        seed_base=args.seed_base,
        jobs=args.jobs,
        engine=args.engine,
        duration=args.duration,
        reference=args.reference,
        plots=not args.no_plots,
        quiet=args.quiet,
    )
    t0 = time.monotonic()
    status = run_compare(spec)
    if not spec.quiet and status in (0, FAILED):
        print(f"compare: {len(spec.scenarios)} scenario(s) in {spec.out} ({time.monotonic() - t0:.0f} s)")
    return status
