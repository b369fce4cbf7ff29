"""Shared fixtures and the ``process`` marker.

The marker: a test is marked ``process`` when it starts real processes (the command, a world or
an agent, a pool). Nothing in a test file needs to say so: at collection, the names that the test
function, its fixtures and the helpers of the tests folder they use (transitively) refer to are
read from their code, and a test that reaches one of `PROCESS_NAMES` is marked. Select with
``pytest -m process`` or ``-m "not process"``. While the tests run, an audit hook notes every test
that does start a process (a ``subprocess.Popen``, an ``os.fork``, a multiprocessing start)
without the marker, and the run's summary lists them, so the rule is kept honest: add the name
that reaches the process to `PROCESS_NAMES`.

Every test also has a time limit, ``timeout`` in pyproject.toml's ``[tool.pytest.ini_options]``
(pytest-timeout), so a hung process fails one test instead of stalling the suite.
"""

from __future__ import annotations

import ast
import functools
import inspect
import multiprocessing.process
import sys
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from support import CliRun, local_results, rasteirinho

TESTS = Path(__file__).resolve().parent

# Names whose use starts a process: the standard library's, and the project's own entry points
# that start worker processes (experiments.fidelity.family and the sweep and compare runners with
# jobs > 1 use a process pool).
PROCESS_NAMES = frozenset(
    {
        "subprocess",
        "Popen",
        "executable",  # sys.executable: a Python child
        "multiprocessing",
        "ProcessPoolExecutor",
        "family",
        "run_sweep",
        "run_compare",
    }
)
_SPAWN_EVENTS = frozenset(
    {"subprocess.Popen", "os.fork", "os.forkpty", "os.posix_spawn", "os.spawn", "os.system"}
)


# ------------------------------------------------------------------------------------- fixtures


@pytest.fixture
def run_cli(tmp_path: Path) -> Callable[..., CliRun]:
    """``run_cli(*args, timeout=240.0)``: ``rasteirinho ARGS`` as a real process, each call with
    its own ``--out`` directory under the test's tmp_path; its status, output and result.json."""
    counter = iter(range(1_000_000))

    def go(*args: str, timeout: float = 240.0) -> CliRun:
        return rasteirinho(*args, out=tmp_path / f"run{next(counter)}", timeout=timeout)

    return go


@pytest.fixture
def local_family() -> Callable[..., list[dict[str, Any]]]:
    """``local_family(name, overrides=(), seeds=range(10))``: the result.json of each in-process
    run (experiments.local) of the scenario, one per seed."""
    return local_results


# ------------------------------------------------------------------------------ process marker


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "process: starts real processes (the command, a world, agents or a pool); set here",
    )


@functools.cache
def _names(obj: Callable[..., Any] | type) -> frozenset[str]:
    """Every name and attribute the code of ``obj`` refers to (not its strings or comments)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(obj)))
    except (OSError, TypeError, SyntaxError):
        return frozenset()
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            out.add(node.id)
        elif isinstance(node, ast.Attribute):
            out.add(node.attr)
    return frozenset(out)


def _ours(obj: object) -> bool:
    """A function or class defined in the tests folder (a helper to read further)."""
    if not (inspect.isfunction(obj) or inspect.isclass(obj)):
        return False
    try:
        return Path(inspect.getfile(obj)).resolve().is_relative_to(TESTS)
    except TypeError:  # a built-in class
        return False


def _starts_processes(roots: list[Callable[..., Any]]) -> bool:
    seen: set[int] = set()
    todo = list(roots)
    while todo:
        obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        names = _names(obj)
        if names & PROCESS_NAMES:
            return True
        scope = getattr(sys.modules.get(obj.__module__), "__dict__", {})
        todo += [scope[n] for n in names if n in scope and _ours(scope[n])]
    return False


def _roots(item: pytest.Function) -> list[Callable[..., Any]]:
    roots: list[Callable[..., Any]] = [item.obj]
    for defs in item._fixtureinfo.name2fixturedefs.values():
        roots += [d.func for d in defs if _ours(d.func)]
    return roots


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if isinstance(item, pytest.Function) and _starts_processes(_roots(item)):
            item.add_marker(pytest.mark.process)


class _Spawns:
    """Which test started a process, from the interpreter's audit events."""

    def __init__(self) -> None:
        self.current: str | None = None
        self.unmarked: dict[str, str] = {}  # test id -> what it started
        self.marked = False

    def saw(self, what: str) -> None:
        if self.current is not None and not self.marked:
            self.unmarked.setdefault(self.current, what)

    def audit(self, event: str, args: tuple[object, ...]) -> None:
        if event in _SPAWN_EVENTS:
            self.saw(event)


_SPAWNS = _Spawns()
sys.addaudithook(_SPAWNS.audit)  # a hook cannot be removed; it only records while a test runs
_start = multiprocessing.process.BaseProcess.start


def _noting_start(self: multiprocessing.process.BaseProcess) -> None:  # spawn starts raise no event
    _SPAWNS.saw("multiprocessing start")
    _start(self)


multiprocessing.process.BaseProcess.start = _noting_start  # type: ignore[method-assign]


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    _SPAWNS.current, _SPAWNS.marked = item.nodeid, item.get_closest_marker("process") is not None
    try:
        return (yield)
    finally:
        _SPAWNS.current = None


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _SPAWNS.unmarked:
        terminalreporter.section("tests that started a process without the process marker")
        for nodeid, what in sorted(_SPAWNS.unmarked.items()):
            terminalreporter.write_line(f"{nodeid}: {what} (add the name that reaches it to PROCESS_NAMES)")
