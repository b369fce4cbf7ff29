"""Run a benchmark's child step with another source tree's code: the A/B half of ``--against``.

The child runs in a fresh interpreter of this venv, in ``tree``, with ``tree`` first on
``PYTHONPATH`` (before the editable install of this checkout), and prints its figures as one
JSON object on its last line of output.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PACKAGES = ("agents", "comms", "world", "viz", "experiments")
_compiled: set[Path] = set()


def compiled(tree: Path) -> None:
    """Byte-compile ``tree``'s packages once, as ``make setup`` does: a tree unpacked with
    ``git archive`` has no bytecode, and where ``PYTHONDONTWRITEBYTECODE`` is set every process
    would compile every module again, which would weigh on its start-up and memory figures."""
    if tree in _compiled:
        return
    subprocess.run(
        [sys.executable, "-m", "compileall", "-q", *PACKAGES], cwd=tree, check=True, stdout=subprocess.DEVNULL
    )
    _compiled.add(tree)


def in_tree(tree: Path, args: Sequence[str]) -> Any:
    """``python ARGS`` run with ``tree``'s code (byte-compiled first); its last line of output,
    parsed as JSON."""
    compiled(tree)
    p = subprocess.run(
        [sys.executable, *args],
        cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    if p.returncode != 0:
        sys.exit(f"{tree}: {' '.join(args)}: {p.stderr.strip().splitlines()[-1:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])
