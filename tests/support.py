"""Shared helpers for tests that run the real command as real processes (import from tests)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class CliRun:
    status: int
    stdout: str
    stderr: str
    result: dict[str, Any] | None


def rasteirinho(*args: str, out: Path | None = None, timeout: float = 240.0) -> CliRun:
    """Run ``rasteirinho ARGS`` (with ``--out`` when given) and read its result.json."""
    cmd = [sys.executable, "-m", "experiments.cli", *args]
    if out is not None:
        cmd += ["--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    result_file = out / "result.json" if out is not None else None
    result = json.loads(result_file.read_text()) if result_file and result_file.exists() else None
    return CliRun(p.returncode, p.stdout, p.stderr, result)
