"""The agents' template process (experiments/forkserver.py), alone: what each forked child is
(its own session, its log, its title), what the launcher hears of its end, and that no child
outlives a template that is stopped or killed. Real processes; the run-level checks (a run
interrupted at any instant leaves nothing behind, its hash) are tests/test_faults.py's and
tests/test_kill_loop.py's, which start every agent this way."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from harness import ROOT, alive, cmdline, descendants, kill_all, wait_gone

from experiments.forkserver import Forked, Template

# how an agent ends on SIGTERM: interrupted (130) or unreachable (1) by its own handler, or by the
# signal itself before it installed one
STOPPED = (1, 130, -signal.SIGTERM)


def _dead_endpoint() -> str:
    """A loopback port nobody listens on: an agent told to connect there keeps trying (~30 s)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def template(tmp_path: Path) -> Iterator[Template]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.forkserver"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=open(tmp_path / "forkserver.log", "wb"),  # noqa: SIM115 - the child holds it
        cwd=ROOT,
        start_new_session=True,
    )
    t = Template(proc)
    try:
        yield t
    finally:
        kids = sorted(descendants(proc.pid))
        kill_all([*kids, proc.pid])
        proc.wait(10)
        assert not wait_gone(kids, 5.0)


def _waiting_agent(t: Template, tmp_path: Path, name: str = "agent-a") -> Forked:
    child = t.fork(
        name,
        ["agent", "--run", "r0", "--id", "a", "--connect", _dead_endpoint()],
        str(tmp_path / f"{name}.log"),
    )
    assert child is not None
    return child


def test_a_child_is_its_command_in_its_own_session_with_its_log(template: Template, tmp_path: Path) -> None:
    child = template.fork("list", ["scenarios"], str(tmp_path / "list.log"))
    assert child is not None
    assert child.wait(30) == 0
    assert "t3" in (tmp_path / "list.log").read_text()  # its stdout went to its log
    bad = template.fork(
        "bad", ["agent", "--run", "no such run", "--id", "a", "--connect", "x"], str(tmp_path / "bad.log")
    )
    assert bad is not None and bad.wait(30) == 2  # one clear line, exit 2, as the command itself
    assert "run" in (tmp_path / "bad.log").read_text()
    agent = _waiting_agent(template, tmp_path)
    deadline = time.monotonic() + 10  # between the fork and its title it shows the template's
    while "experiments.cli" not in (words := cmdline(agent.pid)) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert words[words.index("experiments.cli") :][:3] == ["experiments.cli", "agent", "--run"], words
    assert os.getpgid(agent.pid) == agent.pid and os.getsid(agent.pid) == agent.pid
    assert agent.poll() is None
    os.kill(agent.pid, signal.SIGKILL)
    assert agent.wait(10) == -signal.SIGKILL  # Popen's convention


def test_a_terminated_template_ends_its_children_then_itself(template: Template, tmp_path: Path) -> None:
    kids = [_waiting_agent(template, tmp_path, f"agent-{i}") for i in range(3)]
    assert all(alive(k.pid) for k in kids)
    template.proc.send_signal(signal.SIGTERM)  # what the launcher's death sends it
    for k in kids:
        assert k.wait(10) in STOPPED  # reported
    assert template.proc.wait(10) == 0
    assert template.fork("late", ["scenarios"], str(tmp_path / "late.log")) is None


def test_a_killed_template_takes_no_child_with_it(template: Template, tmp_path: Path) -> None:
    kids = [_waiting_agent(template, tmp_path, f"agent-{i}") for i in range(2)]
    template.proc.kill()
    template.proc.wait(10)
    for k in kids:  # the parent-death signal; the launcher sees them end though nobody reports it
        assert k.wait(10) == -signal.SIGTERM
        assert not alive(k.pid)


def test_closing_the_template_lets_it_exit_after_its_last_child(template: Template, tmp_path: Path) -> None:
    child = _waiting_agent(template, tmp_path)
    template.close()
    time.sleep(0.5)
    assert template.proc.poll() is None  # a child still runs: the template stays to reap it
    os.kill(child.pid, signal.SIGTERM)
    assert child.wait(10) in STOPPED
    assert template.proc.wait(10) == 0
