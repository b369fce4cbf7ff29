"""End to end: the real command, one world process and one process per agent over Zenoh."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from harness import alive, descendants
from support import rasteirinho


@pytest.fixture
def run_cli(tmp_path: Path):
    counter = iter(range(1000))

    def go(*args: str, timeout: float = 240.0):
        return rasteirinho(*args, out=tmp_path / f"run{next(counter)}", timeout=timeout)

    return go


def _assert_all_arrived_safely(result: dict, radius: float = 0.2) -> None:
    assert result["completed"], result
    assert result["collisions"] == 0
    for aid, m in result["agents"].items():
        assert m["arrived"], f"agent {aid} did not arrive: {m}"
        assert m["collisions"] == 0


@pytest.mark.parametrize("name", ["t3", "t4"])
def test_two_agents_arrive_without_touching(run_cli, name: str) -> None:
    r = run_cli("run", name, "--quiet")
    assert r.status == 0, r.stderr
    _assert_all_arrived_safely(r.result)
    for m in r.result["agents"].values():
        assert m["min_agent_distance"] > 2 * 0.2 + 0.1
        assert m["net"]["received"] > 0  # they really heard each other
    # the agents' own CPU split per tick reached the result: every phase took some
    cpu = r.result["agent_cpu"]
    assert set(cpu) == {"intake", "pipeline", "publish", "other"} and min(cpu.values()) > 0.0, cpu


def test_t1_arrives_without_collision(run_cli) -> None:
    r = run_cli("run", "t1", "--quiet")
    assert r.status == 0, r.stderr
    _assert_all_arrived_safely(r.result)


def test_same_seed_same_trajectory_other_seed_other(run_cli) -> None:
    a = run_cli("run", "t3", "--quiet", "--duration", "20")
    b = run_cli("run", "t3", "--quiet", "--duration", "20")
    c = run_cli("run", "t3", "--quiet", "--duration", "20", "--seed", "2")
    assert a.status == b.status == c.status == 0
    assert a.result["ticks"] == 200
    assert a.result["trajectory_sha256"] == b.result["trajectory_sha256"]
    assert a.result["trajectory_sha256"] != c.result["trajectory_sha256"]


def test_two_runs_at_once_are_isolated(tmp_path: Path) -> None:
    with ThreadPoolExecutor(2) as pool:
        futures = [
            pool.submit(
                rasteirinho,
                "run",
                "t3",
                "--quiet",
                "--duration",
                "20",
                "--seed",
                str(s),
                out=tmp_path / str(s),
            )
            for s in (1, 2)
        ]
        runs = [f.result() for f in futures]
    alone = rasteirinho("run", "t3", "--quiet", "--duration", "20", "--seed", "1", out=tmp_path / "alone")
    assert all(r.status == 0 for r in runs), [r.stderr for r in runs]
    assert runs[0].result["run"] != runs[1].result["run"]
    # each concurrent run is exactly what it would have been alone
    assert runs[0].result["trajectory_sha256"] == alone.result["trajectory_sha256"]
    assert runs[1].result["trajectory_sha256"] != alone.result["trajectory_sha256"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_leaves_no_process(tmp_path: Path, sig: int) -> None:
    cmd = [
        sys.executable,
        "-m",
        "experiments.cli",
        "run",
        "t3",
        "--quiet",
        "--speed",
        "1",
        "--out",
        str(tmp_path),
    ]
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 30
    kids: set[int] = set()
    while time.monotonic() < deadline and len(kids) < 4:  # world, the agents' template, two agents
        kids = descendants(p.pid)
        time.sleep(0.1)
    assert len(kids) >= 4, "the launcher never started its processes"
    time.sleep(2.0)  # mid-run
    p.send_signal(sig)
    p.wait(timeout=10)
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and any(alive(k) for k in kids):
        time.sleep(0.05)
    assert not [k for k in kids if alive(k)], "child processes survived the interrupt"
    assert p.returncode == 130


@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        (
            'name="x"\nduration=10.0\n[[agents]]\nid="a"\nstart=[1.0,1.0,0.0]\ngoal=[2.0,2.0]\nplaner={}\n',
            "planer",
        ),
        ('name="x"\nduration="long"\n[[agents]]\nid="a"\nstart=[1.0,1.0,0.0]\ngoal=[2.0,2.0]\n', "duration"),
        ('name="x"\nduration=10.0\n[[agents]]\nid="a"\nstart=[1.0,1.0,0.0]\n', "goal"),
        (
            'name="x"\nduration=10.0\n[[agents]]\nid="a"\nstart=[1.0,1.0,0.0]\ngoal=[2.0,2.0]\nplanner={name="vfff"}\n',
            "vff",
        ),
    ],
    ids=["misspelled-key", "wrong-type", "missing-agent-field", "unknown-planner"],
)
def test_bad_scenario_is_one_line_and_status_2(tmp_path: Path, toml: str, needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    r = rasteirinho("run", str(path), "--quiet", out=tmp_path / "out")
    assert r.status == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "bad.toml" in lines[0] and needle in lines[0]
    assert "Traceback" not in r.stderr


def test_scenarios_listing_and_show() -> None:
    p = subprocess.run([sys.executable, "-m", "experiments.cli", "scenarios"], capture_output=True, text=True)
    assert p.returncode == 0
    names = [line.split()[0] for line in p.stdout.splitlines()]
    assert {"t1", "t2", "t3", "t4"} <= set(names)
    show = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "scenarios", "show", "t3"], capture_output=True, text=True
    )
    assert show.returncode == 0 and 'name = "t3"' in show.stdout
