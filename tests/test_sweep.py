"""Sweeps: grid expansion, the CI arithmetic, the durable runs file, and real sweeps of t3 (with a
Ctrl-C in the middle and a resume that must give the rows of an uninterrupted sweep)."""

from __future__ import annotations

import csv
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments import summary, sweep
from experiments.stats import bootstrap_mean_ci, fisher, mann_whitney, mean_ci, rate_ci, trend, wilson
from world.scenario import ScenarioError

# ---------------------------------------------------------------------------------------- grid


def test_values_split_on_commas_outside_brackets_and_quotes() -> None:
    assert sweep.split_values("0, 0.2,0.5") == ["0", "0.2", "0.5"]
    assert sweep.split_values("[5,3],[4, 2.5]") == ["[5,3]", "[4, 2.5]"]
    assert sweep.split_values('"a,b",\'c,d\',"e\\",f"') == ['"a,b"', "'c,d'", '"e\\",f"']
    assert sweep.split_values("{ loss = 0.1, rate = 5.0 },[[1,2],[3,4]]") == [
        "{ loss = 0.1, rate = 5.0 }",
        "[[1,2],[3,4]]",
    ]
    for bad in ("[1,2", "1,2]", '"open', "0,,1", ""):
        with pytest.raises(ValueError):
            sweep.split_values(bad)


def test_grid_is_the_cartesian_product_in_order() -> None:
    axes = sweep.parse_axes(["comms.pose.loss=0,0.5,1", "agents.0.goal=[5,3],[6,3]"], "t3.toml")
    assert [a.values for a in axes] == [("0", "0.5", "1"), ("[5,3]", "[6,3]")]
    points = sweep.expand(axes)
    assert [p.id for p in points] == ["p00", "p01", "p02", "p03", "p04", "p05"]
    assert points[1].overrides(axes) == ("comms.pose.loss=0", "agents.0.goal=[6,3]")
    assert points[5].values == ("1", "[6,3]")
    jobs = sweep.jobs(points, seeds=2, seed_base=7)
    assert len(jobs) == 12 and jobs[0].seed == 7 and jobs[-1].seed == 8
    assert jobs[6].name == "p00-s8"
    assert axes[0].numeric() == [0.0, 0.5, 1.0] and axes[1].numeric() is None
    assert [p.id for p in sweep.expand([])] == ["p00"]  # no --set: one point, seeds only


@pytest.mark.parametrize(
    "sets",
    [["comms.pose.loss"], ["=1,2"], ["seed=1,2"], ["duration=1", "duration=2"], ["x=[1,2"], ["x=1,1"]],
)
def test_malformed_set_is_one_scenario_error(sets: list[str]) -> None:
    with pytest.raises(ScenarioError) as e:
        sweep.parse_axes(sets, "t3.toml")
    assert "\n" not in str(e.value) and str(e.value).startswith("t3.toml: --set ")


# ---------------------------------------------------------------------------------------- stats


def test_confidence_interval_matches_a_hand_computation() -> None:
    # x = 1, 2, 3, 4: mean 2.5, s^2 = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3, t(0.975, 3) = 3.182446
    e = mean_ci([1.0, 2.0, None, 3.0, 4.0, math.nan])
    assert e.n == 4 and e.mean == 2.5
    assert e.width / 2 == pytest.approx(3.182446305 * math.sqrt(5 / 3) / 2, rel=1e-9)
    assert (e.low, e.high) == pytest.approx((2.5 - 2.0542603, 2.5 + 2.0542603), abs=1e-6)
    assert mean_ci([0, 0, 0]).width == 0.0
    assert math.isnan(mean_ci([5.0]).low) and mean_ci([5.0]).mean == 5.0
    assert mean_ci([]).n == 0 and math.isnan(mean_ci([None]).mean)


def test_bootstrap_interval_of_counts_stays_inside_the_data_where_student_t_does_not() -> None:
    counts = [0] * 27 + [1, 2, 4]  # collisions per run: mostly none, a tail
    t, b = mean_ci(counts), bootstrap_mean_ci(counts)
    assert t.low < 0.0  # a count cannot have a negative mean
    assert 0.0 <= b.low < b.mean == t.mean < b.high <= 4.0
    assert bootstrap_mean_ci(counts) == b  # seeded: the same table twice
    assert bootstrap_mean_ci([0, 0, 0]).width == 0.0  # every run the same
    assert math.isnan(bootstrap_mean_ci([3]).low) and bootstrap_mean_ci([]).n == 0


def test_wilson_interval_matches_the_formula_and_never_leaves_0_1() -> None:
    # 3 of 10: centre (k + z^2/2) / (n + z^2), half-width z / (n + z^2) sqrt(k (n - k) / n + z^2 / 4)
    z = 1.959963984540054
    n, k = 10, 3
    centre = (k + z * z / 2) / (n + z * z)
    half = z / (n + z * z) * math.sqrt(k * (n - k) / n + z * z / 4)
    e = rate_ci([1, 1, 1, 0, 0, 0, 0, 0, 0, 0, None])
    assert (e.n, e.mean) == (10, 0.3)
    assert (e.low, e.high) == pytest.approx((centre - half, centre + half), rel=1e-9)
    for n in (1, 2, 5, 10, 30, 100):
        for k in range(n + 1):
            w = wilson(k, n)
            assert 0.0 <= w.low <= w.mean <= w.high <= 1.0
            assert w.width > 0.0  # even when every run agrees (a t interval would have width 0)
    assert math.isnan(wilson(0, 0).mean)
    with pytest.raises(ValueError):
        wilson(3, 2)


def test_tests_of_an_effect() -> None:
    # Fisher's exact test, two-sided, of 1/30 against 21/30 (R: fisher.test -> p = 1.3e-08)
    f = fisher(1, 30, 21, 30)
    assert f.p < 1e-6 and f.effect == pytest.approx(20 / 30) and f.significant
    assert not fisher(3, 10, 5, 10).significant
    # Cochran-Armitage: a monotone rise over five levels is a trend; a flat rate is none
    rising = trend([0, 0.25, 0.5, 0.75, 0.9], [2, 6, 12, 18, 24], [30] * 5)
    assert rising.significant and rising.effect > 0
    flat = trend([0, 0.5, 0.9], [5, 5, 5], [30] * 3)
    assert flat.p == pytest.approx(1.0) and not flat.significant
    assert math.isnan(trend([0, 1], [0, 0], [10, 10]).p)  # no variation: undefined, not "significant"
    mw = mann_whitney([1.0, 2.0, 3.0, 4.0, 5.0] * 4, [6.0, 7.0, 8.0, 9.0, 10.0] * 4)
    assert mw.significant and mw.effect == pytest.approx(5.0)


def _result(a_arrived: bool = True, collisions: int = 0) -> dict:
    def agent(arrived: bool, ttg: float, path: float, dist: float, recv: int, drop: int) -> dict:
        return {
            "arrived": arrived, "time_to_goal": ttg if arrived else None, "path_length": path,
            "min_clearance": 0.5, "min_agent_distance": dist, "collisions": collisions, "iae": 1.0,
            "avg_speed": 0.1, "loc_rmse": 0.01, "crashed_at": None,
            "net": {
                "sent": 100, "received": recv, "dropped": drop,
                "links": {"x": {"pose": {"received": recv, "delivered": recv - drop}}},
            },
        }  # fmt: skip

    return {
        "scenario": "t3", "seed": 0, "completed": True, "sim_time": 10.0, "ticks": 100, "wall_time": 1.5,
        "ticks_per_s": 66.7, "collisions": collisions, "late_commands": 0, "rejected": {"bad": 2},
        "trajectory_sha256": "ab" * 32,
        "agents": {"a": agent(a_arrived, 40.0, 6.0, 0.9, 100, 25), "b": agent(True, 50.0, 7.0, 0.8, 300, 75)},
    }  # fmt: skip


def test_run_aggregates() -> None:
    agg = sweep.aggregates(_result())
    assert agg == {
        "collision": 0, "success": 1, "deadlock": 0, "mean_time_to_goal": 45.0, "mean_path_length": 6.5,
        "min_agent_distance": 0.8, "min_clearance": 0.5, "observed_loss": 0.25, "observed_loss_pose": 0.25,
        "observed_loss_obstacle": None,
    }  # fmt: skip
    agg = sweep.aggregates(_result(a_arrived=False, collisions=1))
    assert (agg["collision"], agg["success"], agg["mean_time_to_goal"]) == (1, 0, 50.0)


# ------------------------------------------------------------------------------------ runs file


def test_runs_file_appends_repairs_a_torn_line_and_refuses_a_foreign_header(tmp_path: Path) -> None:
    axes = sweep.parse_axes(["comms.pose.loss=0,0.5"], "t3.toml")
    header = sweep.columns(axes, ["a", "b"])
    assert header[:4] == ["point", "comms.pose.loss", "seed", "status"]
    assert {"a.time_to_goal", "b.net.dropped", "observed_loss", "trajectory_sha256"} <= set(header)
    path = tmp_path / "runs.csv"
    f = sweep.RunsFile(path, header)
    assert f.load() == []
    f.open()
    jobs = sweep.jobs(sweep.expand(axes), 1, 0)
    timing = {"run_wall_time": 2.0, "startup_time": 0.4}
    for j in jobs:
        f.append(sweep.row(j, axes, 0, _result(), timing))
    f.close()
    with open(path, "ab") as raw:
        raw.write(b"p00,0,1,0,1,0,4")  # a crash in the middle of a row
    rows = sweep.RunsFile(path, header).load()
    assert [(r["point"], r["comms.pose.loss"], r["seed"]) for r in rows] == [
        ("p00", "0", "0"),
        ("p01", "0.5", "0"),
    ]
    assert (rows[0]["a.arrived"], rows[0]["a.crashed_at"], rows[0]["observed_loss"]) == ("1", "", "0.25")
    assert path.read_bytes().endswith(b"\n") and len(path.read_text().splitlines()) == 3
    with pytest.raises(ValueError, match="another sweep"):
        sweep.RunsFile(path, sweep.columns(sweep.parse_axes(["duration=5"], "t3.toml"), ["a", "b"])).load()


def test_runs_file_of_an_older_version_is_widened_to_the_new_metric_columns(tmp_path: Path) -> None:
    """A sweep begun before a version added per-agent metrics (plan_ms) resumes: its rows are kept,
    the new columns empty in them; a different grid is still refused."""
    axes = sweep.parse_axes(["comms.pose.loss=0,0.5"], "t3.toml")
    header = sweep.columns(axes, ["a", "b"])
    old = [c for c in header if not c.endswith((".plan_ms", ".plan_ms_max"))]
    path = tmp_path / "runs.csv"
    f = sweep.RunsFile(path, old)
    f.open()
    (job, _) = sweep.jobs(sweep.expand(axes), 1, 0)
    f.append(sweep.row(job, axes, 0, _result(), {"run_wall_time": 2.0, "startup_time": 0.4}))
    f.close()
    (row,) = sweep.RunsFile(path, header).load()
    assert row["point"] == "p00" and row["a.arrived"] == "1" and row["a.plan_ms"] == ""
    assert path.read_text().splitlines()[0].split(",") == header  # rewritten under the new header
    (again,) = sweep.RunsFile(path, header).load()
    assert again == row
    with pytest.raises(ValueError, match="another sweep"):
        sweep.RunsFile(path, [*header, "b.made_up"]).load()


def test_summary_and_plots_from_rows(tmp_path: Path) -> None:
    axes = sweep.parse_axes(["comms.pose.loss=0,1", "world.dt=0.1,0.05", "duration=10"], "t3.toml")
    points = sweep.expand(axes)
    rows = []
    for j in sweep.jobs(points, 3, 0):
        loss = float(j.point.values[0])
        status = 1 if (j.point.id, j.seed) == ("p00", 2) else 0
        r = sweep.row(j, axes, status, _result(a_arrived=j.seed > 0, collisions=int(loss)), {})
        rows.append({k: sweep._cell(v) for k, v in r.items()})
    summaries = summary.summarize(rows, axes, points)
    first = summaries[0]
    assert (first.runs, first.failed) == (2, 1)
    assert first.metrics["success"].mean == 0.5 and first.metrics["collision"].mean == 0.0
    every = summaries[2].metrics["collision"]  # 3 of 3 collided: a Wilson interval below 1, not a point
    assert every.mean == 1.0 and every.high == 1.0 and 0.3 < every.low < 0.5
    lines = summary.summary_csv(summaries, axes).decode().splitlines()
    assert len(lines) == 1 + len(points) and "success.ci_high" in lines[0]
    pngs, found = summary.write_all(summaries, axes, tmp_path)  # duration has one value: no plot of it
    assert sorted(p.name for p in pngs) == ["plot-comms.pose.loss.png", "plot-world.dt.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    # 0 of 2 against 3 of 3 collisions is not significant (Fisher p = 0.1): no direction is claimed
    collision = [line for line in found if line.startswith("collision rate (world.dt=0.1)")]
    assert collision and "no detectable effect of comms.pose.loss at n = 2/3 per level" in collision[0]
    assert (tmp_path / "effects.csv").read_text().count("fisher") == 2 * 3 + 2 * 3  # dt lines, loss lines


# ----------------------------------------------------------------------------- real processes

SWEEP = ("t3", "--set", "comms.pose.loss=0,1", "--set", "duration=10", "--seeds", "2", "--jobs", "2")


def _sweep(out: Path, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "experiments.cli", "sweep", *args, "--out", str(out), "--quiet"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def _rows(path: Path) -> set[tuple[tuple[str, str], ...]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {tuple(sorted((k, v) for k, v in r.items() if not sweep.wall_column(k))) for r in rows}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "ref"
    p = _sweep(out, *SWEEP)
    assert p.returncode == 0, p.stderr
    return out


def test_sweep_writes_rows_summary_and_plots(reference: Path) -> None:
    with open(reference / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    grid = sorted((r["comms.pose.loss"], r["seed"]) for r in rows)
    assert grid == [("0", "0"), ("0", "1"), ("1", "0"), ("1", "1")]
    assert all(r["status"] == "0" and r["ticks"] == "100" and r["duration"] == "10" for r in rows)
    loss = {r["comms.pose.loss"]: float(r["observed_loss"]) for r in rows}
    assert loss["0"] == 0.0 and loss["1"] > 0.5  # all poses lost; obstacle messages (loss 0) still pass
    assert all(float(r["run_wall_time"]) > float(r["startup_time"]) > 0 for r in rows)
    with open(reference / "summary.csv", newline="") as f:
        summary = list(csv.DictReader(f))
    assert [s["runs"] for s in summary] == ["2", "2"]
    assert (reference / "plot-comms.pose.loss.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(d.name for d in (reference / "runs").iterdir()) == ["p00-s0", "p00-s1", "p01-s0", "p01-s1"]


def test_interrupted_sweep_resumes_to_the_uninterrupted_rows(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    cmd = [sys.executable, "-m", "experiments.cli", "sweep", *SWEEP, "--out", str(out), "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    runs = out / "runs.csv"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and p.poll() is None:
        if runs.exists() and len(runs.read_bytes().splitlines()) >= 2:  # header and a first row
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130, err.decode()
    partial = _rows(runs)
    assert 1 <= len(partial) < 4
    with open(runs, "ab") as f:
        f.write(b"p01,1,10,1,0,0")  # as if a crash had torn the last line
    q = _sweep(out, *SWEEP)
    assert q.returncode == 0, q.stderr
    assert _rows(runs) == _rows(reference / "runs.csv")
    assert partial <= _rows(runs)


def test_local_sweep_gives_the_processes_trajectories_and_stops(reference: Path, tmp_path: Path) -> None:
    """--local runs the same members in-process: the same trajectory hash and outcomes per (point,
    seed) as the real processes; SIGTERM in the middle ends it with 130, no pool process left."""
    out = tmp_path / "local"
    p = _sweep(out, *SWEEP, "--local")
    assert p.returncode == 0, p.stderr
    keep = ("point", "seed", "comms.pose.loss", "trajectory_sha256", "collision", "success", "a.path_length")

    def pick(path: Path) -> set[tuple[str, ...]]:
        with open(path, newline="") as f:
            return {tuple(r[k] for k in keep) for r in csv.DictReader(f)}

    assert pick(out / "runs.csv") == pick(reference / "runs.csv")

    stopped = tmp_path / "stopped"
    cmd = [sys.executable, "-m", "experiments.cli", "sweep", "t3", "--set", "comms.pose.loss=0,1",
           "--seeds", "4", "--jobs", "2", "--local", "--out", str(stopped), "--quiet"]  # fmt: skip
    q = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_children(q.pid)) < 2:
        time.sleep(0.05)
    workers = _children(q.pid)
    assert len(workers) >= 2, "the pool never started"
    q.send_signal(signal.SIGTERM)
    _, err = q.communicate(timeout=30)
    assert q.returncode == 130, err.decode()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.05)
    assert not any(Path(f"/proc/{w}").exists() for w in workers)


def test_until_width_adds_seed_batches_until_the_intervals_are_narrow_or_the_cap(tmp_path: Path) -> None:
    """--until-width: 2 seeds give Wilson intervals about 0.8 wide, so a second batch of 2 runs,
    and the cap of 4 ends it (4 runs still leave 0.6); the seeds continue from the last, 0..3."""
    out = tmp_path / "seq"
    args = ("t3", "--set", "comms.pose.loss=0,1", "--set", "duration=5", "--seeds", "2", "--jobs", "2")
    p = _sweep(out, *args, "--local", "--until-width", "0.5", "--max-seeds", "4")
    assert p.returncode == 0, p.stderr
    with open(out / "runs.csv", newline="") as f:
        seeds = sorted((r["comms.pose.loss"], int(r["seed"])) for r in csv.DictReader(f))
    assert seeds == [(loss, s) for loss in ("0", "1") for s in range(4)]
    with open(out / "summary.csv", newline="") as f:
        assert all(r["success.n"] == "4" for r in csv.DictReader(f))
    wide = _sweep(tmp_path / "wide", *args, "--local", "--until-width", "0.95", "--max-seeds", "4")
    assert wide.returncode == 0, wide.stderr
    with open(tmp_path / "wide" / "runs.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 4  # 2 seeds were narrow enough: no second batch
    bad = _sweep(tmp_path / "bad", *args, "--until-width", "2")
    assert bad.returncode == 2 and "--until-width" in bad.stderr


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def test_bad_set_is_one_line_and_exit_2_before_anything_runs(tmp_path: Path) -> None:
    for bad in ("comms.pose.los=0,1", "comms.pose.loss=0,oops", "agents.0.goal=[5,3],[5"):
        p = _sweep(tmp_path / "bad", "t3", "--set", bad, "--seeds", "1")
        assert p.returncode == 2, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith("rasteirinho: t3.toml: ")
        assert not (tmp_path / "bad" / "runs.csv").exists()
