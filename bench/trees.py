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


def in_tree(tree: Path, args: Sequence[str]) -> Any:
    """``python ARGS`` run with ``tree``'s code; its last line of output, parsed as JSON."""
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
