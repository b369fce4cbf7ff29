"""Shared helpers for tests (import from tests): the real command as a real process, and families
of in-process runs. The fixtures that wrap them are in tests/conftest.py."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class CliRun:
    status: int
    stdout: str
    stderr: str
    result: dict[str, Any] | None


def cli(*args: str) -> list[str]:
    """The command line of ``rasteirinho ARGS`` with this interpreter."""
    return [sys.executable, "-m", "experiments.cli", *args]


def rasteirinho(*args: str, out: Path | None = None, timeout: float = 240.0) -> CliRun:
    """Run ``rasteirinho ARGS`` (with ``--out`` when given) and read its result.json."""
    cmd = cli(*args) + (["--out", str(out)] if out is not None else [])
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    result_file = out / "result.json" if out is not None else None
    result = json.loads(result_file.read_text()) if result_file and result_file.exists() else None
    return CliRun(p.returncode, p.stdout, p.stderr, result)


def local_results(
    name: str, overrides: Sequence[str] = (), seeds: Iterable[int] = range(10)
) -> list[dict[str, Any]]:
    """``result.json`` of each in-process run of scenario ``name`` with ``overrides``, one per seed."""
    from experiments.local import run_local
    from world.scenario import load_scenario

    return [run_local(load_scenario(name, [*overrides, f"seed={s}"])).result for s in seeds]


MEASURED = ("plan_ms", "plan_ms_max")  # per-agent wall-clock figures: never the same in two runs


def unmeasured(metrics: dict[str, Any]) -> dict[str, Any]:
    """One agent's result.json metrics without its wall-clock figures, to compare two runs."""
    return {k: v for k, v in metrics.items() if k not in MEASURED}


@dataclass(frozen=True)
class Payload:
    """A stand-in for a Zenoh sample's payload (unit tests of one module)."""

    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass(frozen=True)
class Sample:
    """A stand-in for a Zenoh sample: what ``Inbox.on_sample`` and ``world.relay`` read of one."""

    key_expr: str
    payload: Payload
