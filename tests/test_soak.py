"""The load soak's correctness, shortened for CI (bench/soak.py holds the 30-agent, 10-minute
benchmark): ten agents for 20 s of sim at --speed max through the real launcher, with no late
command, no refusal, no lost telemetry or truth message, and every process exiting with 0."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_short_soak_is_clean(tmp_path: Path) -> None:
    out = tmp_path / "soak.json"
    p = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "soak.py"), "--agents", "10", "--duration", "20", "--check",
         "--sample", "1", "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads(out.read_text())
    assert r["completed"] and r["ticks"] == 200
    assert r["late_commands"] == 0 and r["lost_telemetry"] == {} and r["lost_truth"] == 0
    assert set(r["exit_codes"].values()) == {0} and len(r["exit_codes"]) == 11
