"""``rasteirinho compare``: a tiny grid (2 planners x 2 seeds, 3 s of simulated time) through the
real processes writes its tables with Wilson intervals inside [0, 1], resumes without rerunning,
gives the in-process engine's trajectories, and refuses bad input with one line and exit 2."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from support import rasteirinho

from experiments.compare import CompareSpec, run_compare

SCENARIO = "vfhd-fig7-b"  # one agent, a small room: the cheapest of the compare scenarios


def spec(out: Path, **kw: object) -> CompareSpec:
    base: dict[str, object] = dict(
        scenarios=(SCENARIO,), planners=("vfh+", "orca"), seeds=2, out=out, duration=3.0, jobs=2, quiet=True
    )
    return CompareSpec(**{**base, **kw})  # type: ignore[arg-type]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    assert run_compare(spec(out)) == 0
    return out / SCENARIO


def test_tables_have_every_planner_and_rates_inside_0_1(compared: Path) -> None:
    runs = rows(compared / "runs.csv")
    assert len(runs) == 4 and {r["status"] for r in runs} == {"0"}
    assert {r["seed"] for r in runs} == {"0", "1"}
    table = rows(compared / "compare.csv")
    assert [r["planner"] for r in table] == ["vfh+", "orca"]
    for r in table:
        assert r["runs"] == "2"
        for rate in ("success", "clean", "collision", "deadlock"):
            mean, low, high = (float(r[f"{rate}.{s}"]) for s in ("mean", "ci_low", "ci_high"))
            assert 0.0 <= low <= mean <= high <= 1.0
            assert high - low > 0.0  # two runs never pin a Wilson interval down
    md = (compared / "compare.md").read_text()
    assert "| vfh+ |" in md and "| orca |" in md and "Wilson" in md
    assert "plan time per tick [ms]" in md
    for r in runs:  # every agent process timed its planner (3 s: 30 calls)
        assert 0.0 < float(r["a.plan_ms"]) <= float(r["a.plan_ms_max"])
    for r in table:
        assert float(r["plan_ms.mean"]) > 0.0
    for name in ("pairs.csv", "summary.csv", "bars.png", "trajectories.png"):
        assert (compared / name).stat().st_size > 0


def test_rerun_resumes_without_running_again(compared: Path) -> None:
    before = (compared / "runs.csv").read_bytes()
    results = sorted(compared.glob("runs/*/result.json"))
    stamps = [p.stat().st_mtime_ns for p in results]
    assert len(results) == 4
    assert run_compare(spec(compared.parent)) == 0
    assert (compared / "runs.csv").read_bytes() == before
    assert [p.stat().st_mtime_ns for p in results] == stamps


def test_local_engine_gives_the_processes_trajectories(compared: Path, tmp_path: Path) -> None:
    assert run_compare(spec(tmp_path, engine="local", plots=False)) == 0
    local = {(r["point"], r["seed"]): r["trajectory_sha256"] for r in rows(tmp_path / SCENARIO / "runs.csv")}
    real = {(r["point"], r["seed"]): r["trajectory_sha256"] for r in rows(compared / "runs.csv")}
    assert local == real and all(local.values())


def test_unknown_planner_is_one_line_and_exit_2(tmp_path: Path) -> None:
    run = rasteirinho("compare", SCENARIO, "--planners", "vfh+,warp-drive", "--seeds", "2", out=tmp_path)
    assert run.status == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "warp-drive" in lines[0]
    assert not any(tmp_path.iterdir())  # nothing ran


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"scenarios": ("no-such-scenario",)}, "no-such-scenario"),
        ({"sets": ("agent_defaults.planner.radius=0.3",)}, "--planners"),
        ({"planners": ("vfh+", "vfh+")}, "repeated"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    kw: dict[str, object], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run_compare(spec(tmp_path, **kw)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert not any(tmp_path.iterdir())
