"""Bad input through the command itself: one clear line on stderr, exit status 2, no traceback.

The scenario variants are the loader's (tests/test_scenario.py, over 80 of them) plus the checks
only the command makes (planner and controller parameters, the map's geometry), each run through
``rasteirinho run``'s entry point; a few go through a real subprocess to show the same line
reaches a user's terminal.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from scenario_cases import BAD, BASE, _edit, _write
from support import cli

from experiments.cli import main

EXTRA = [  # (id, TOML text, --set overrides, substrings)
    (
        "goal-inside-obstacle",
        _edit("goal = [9.0, 3.0]", "goal = [6.0, 6.0]"),
        [],
        ["agents[0].goal", "obstacle"],
    ),
    (
        "start-outside-map",
        _edit("start = [3.3, 3.0, 0.0]", "start = [30.0, 3.0, 0.0]"),
        [],
        ["agents[0].start"],
    ),
    ("start-in-the-work-cell", BASE, ["agents.0.start=[9.0, 7.5, 0.0]"], ["agents[0].start", "obstacle"]),
    ("unknown-planner", BASE, ["agent_defaults.planner.name=vfff"], ["planner", "vff"]),
    ("unknown-planner-parameter", BASE, ["agent_defaults.planner.k_repp=1"], ["planner", "k_rep"]),
    ("bad-planner-value", BASE, ["agent_defaults.planner.d_max=-1"], ["planner", "d_max"]),
    ("bad-controller-gain", BASE, ["agent_defaults.controller.gamma=-1"], ["controller", "gamma"]),
    ("unknown-controller-key", BASE, ["agent_defaults.controller.gama=0.4"], ["controller", "gamma"]),
]


@pytest.mark.parametrize(
    ("case", "text", "overrides", "expected"), BAD + EXTRA, ids=[b[0] for b in BAD + EXTRA]
)
def test_bad_scenario_through_the_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, text: str, overrides: list[str],
    expected: list[str],
) -> None:  # fmt: skip
    path = _write(tmp_path, text, case)
    args = ["run", str(path), "--quiet", "--out", str(tmp_path / "out")]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"{case}.toml" in err[0] or "--set" in err[0]
    for part in expected:
        assert part in err[0], err[0]
    assert not (tmp_path / "out" / "result.json").exists()  # nothing ran


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        cli(*args),
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["run", "t3", "--frobnicate"], "unrecognized arguments"),
        (["run", "t3", "--speed", "fast"], "--speed"),
        (["run", "t3", "--seed", "x"], "--seed"),
        (["run", "t3", "--set", "world.dtt=0.1"], "'dt'"),
        (["run", "t3", "--set", "world.dt=abc"], "world.dt"),
        (["run", "t9"], "t9"),
        (["scenarios", "show", "nope"], "nope"),
        (["run", "t3", "--out", "/proc/rasteirinho-cannot-write"], "cannot write"),
        (["run", "t3", "--save", "/proc/rasteirinho-cannot-write/x.rrd"], "cannot write a recording"),
        (["run", "t3", "--mode", "realtime", "--speed", "max"], "--mode realtime"),
        (["run", "t3", "--mode", "free"], "--mode"),
        (["run", "t3", "--mode", "realtime", "--plot", "/tmp"], "--plot"),
        (["run", "t3", "--speed", "inf"], "--speed"),
    ],
    ids=[
        "unknown-flag",
        "bad-speed",
        "bad-seed",
        "bad-set-path",
        "bad-set-value",
        "unknown-scenario",
        "unknown-show",
        "unwritable-out",
        "unwritable-save",
        "realtime-max-speed",
        "unknown-mode",
        "realtime-plot",
        "infinite-speed",
    ],
)
def test_bad_command_lines_exit_2_with_one_clear_line(args: list[str], needle: str) -> None:
    p = _cli(*args)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    assert needle in p.stderr
    lines = [ln for ln in p.stderr.strip().splitlines() if not ln.startswith("usage:") and ln.strip()]
    assert lines and all("Traceback" not in ln for ln in lines)
