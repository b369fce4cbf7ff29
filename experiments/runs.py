"""A sweep's rows: the columns of ``runs.csv``, one row per finished run, and the durable file.

``RunsFile`` appends one line per finished run, flushed and fsynced under a lock, so a crash or
Ctrl-C loses no finished row; ``load`` repairs a torn last line and refuses another sweep's header.
"""

from __future__ import annotations

import csv
import io
import os
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from comms.osutil import fsync_path, write_atomic
from experiments.grid import Axis, Job
from experiments.summary import SUMMARY
from world.scenario import ScenarioError

AGENT_METRICS = (
    "arrived", "time_to_goal", "path_length", "min_clearance", "min_agent_distance",
    "collisions", "iae", "avg_speed", "loc_rmse", "crashed_at", "stalled", "longest_stall",
    "fix_accepted", "fix_rejected", "fix_recoveries", "loc_lost_time", "false_done",
    "chatter_v", "chatter_w", "collided_with", "plan_ms", "plan_ms_max",
)  # fmt: skip
NET_METRICS = ("sent", "received", "dropped")
TOP_METRICS = (
    "completed", "sim_time", "ticks", "wall_time", "ticks_per_s", "collisions", "late_commands",
    "trajectory_sha256",
)  # fmt: skip
TIMING = ("run_wall_time", "startup_time")  # [s] measured here: launch to exit, launch to first tick
WALL_COLUMNS = frozenset({"wall_time", "ticks_per_s", *TIMING})  # differ between identical runs
PLAN_TIMING = ("plan_ms", "plan_ms_max")  # per agent, measured by the agent: differ between identical runs


def wall_column(name: str) -> bool:
    """Whether a runs.csv column is a wall-clock figure (it differs between identical runs)."""
    return name in WALL_COLUMNS or name.rpartition(".")[2] in PLAN_TIMING


def columns(axes: Sequence[Axis], agent_ids: Sequence[str]) -> list[str]:
    head = ["point", *(a.key for a in axes), "seed", "status", *(m for m, _ in SUMMARY), *TOP_METRICS]
    head += ["rejected", *TIMING]
    head += [f"{a}.{m}" for a in agent_ids for m in (*AGENT_METRICS, *(f"net.{n}" for n in NET_METRICS))]
    head.append("message")
    dup = {c for c in head if head.count(c) > 1}
    if dup:
        raise ScenarioError("sweep", f"--set {sorted(dup)[0]}", "clashes with a metric column", "rename it")
    return head


def aggregates(result: Mapping[str, Any]) -> dict[str, Any]:
    """Run-level outcomes: any collision and all arrived (0/1), means over agents, observed loss."""
    agents = list(result["agents"].values())
    ttg = [m["time_to_goal"] for m in agents if m.get("arrived") and m.get("time_to_goal") is not None]
    paths = [m["path_length"] for m in agents if m.get("path_length") is not None]
    dists = [m["min_agent_distance"] for m in agents if m.get("min_agent_distance") is not None]
    received = sum(m["net"]["received"] for m in agents)
    dropped = sum(m["net"]["dropped"] for m in agents)
    clearances = [m["min_clearance"] for m in agents if m.get("min_clearance") is not None]
    collided = result.get("collisions", 0) > 0 or any(m.get("collisions", 0) > 0 for m in agents)
    return {
        "collision": int(collided),
        "success": int(bool(agents) and all(m.get("arrived") for m in agents)),
        "deadlock": int(any(m.get("stalled") for m in agents)),
        "min_clearance": min(clearances) if clearances else None,
        "mean_time_to_goal": sum(ttg) / len(ttg) if ttg else None,
        "mean_path_length": sum(paths) / len(paths) if paths else None,
        "min_agent_distance": min(dists) if dists else None,
        "observed_loss": dropped / received if received else None,
        **{f"observed_loss_{topic}": _topic_loss(agents, topic) for topic in ("pose", "obstacle")},
    }


def _topic_loss(agents: Sequence[Mapping[str, Any]], topic: str) -> float | None:
    """Observed loss of one topic over every link of the run (from the per-link ledgers)."""
    received = delivered = 0
    for m in agents:
        for topics in m["net"].get("links", {}).values():
            link = topics.get(topic)
            if link:
                received += link["received"]
                delivered += link["delivered"]
    return 1.0 - delivered / received if received else None


def row(
    job: Job, axes: Sequence[Axis], status: int, result: Mapping[str, Any] | None, timing: Mapping[str, Any],
    message: str = "",
) -> dict[str, Any]:  # fmt: skip
    out: dict[str, Any] = {"point": job.point.id, "seed": job.seed, "status": status, "message": message}
    out.update(zip((a.key for a in axes), job.point.values, strict=True))
    out.update(timing)
    if result is not None:
        out.update(aggregates(result))
        out.update({m: result.get(m) for m in TOP_METRICS})
        out["rejected"] = sum(result.get("rejected", {}).values())
        for aid, m in result["agents"].items():
            out.update({f"{aid}.{k}": m.get(k) for k in AGENT_METRICS})
            out.update({f"{aid}.net.{k}": m.get("net", {}).get(k) for k in NET_METRICS})
    return out


def cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(int(v))
    return " | ".join(str(v).splitlines()) if isinstance(v, str) else str(v)


class RunsFile:
    """``runs.csv``: one line per finished run, appended durably; tolerant of a torn last line."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path, self.header = path, list(header)
        self._lock = threading.Lock()
        self._file: io.TextIOWrapper | None = None

    def load(self) -> list[dict[str, str]]:
        """Rows already there (a final line without newline is cut off); ValueError for a foreign header."""
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):  # torn by a crash mid-write: drop the partial line
            with open(self.path, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
            data = data[: data.rfind(b"\n") + 1]
        lines = list(csv.reader(io.StringIO(data.decode("utf-8", errors="replace"))))
        if not lines:
            return []
        if lines[0] != self.header:
            if not self._older(lines[0]):
                raise ValueError("its columns are those of another sweep")
            lines = self._widen(lines)
        return [dict(zip(self.header, r, strict=True)) for r in lines[1:] if len(r) == len(self.header)]

    def _older(self, old: Sequence[str]) -> bool:
        """Whether ``old`` is this header from before a version added per-agent metric columns:
        the same columns in the same order, less some whose metric is one of AGENT_METRICS."""
        added = [c for c in self.header if c not in old]
        kept = [c for c in self.header if c in old]
        return kept == list(old) and all(c.rpartition(".")[2] in AGENT_METRICS for c in added)

    def _widen(self, lines: list[list[str]]) -> list[list[str]]:
        """Rewrite the file under this header (the new columns empty in the old rows), atomically."""
        old = lines[0]
        cells = [dict(zip(old, r, strict=True)) for r in lines[1:] if len(r) == len(old)]
        rows = [self.header] + [[r.get(c, "") for c in self.header] for r in cells]
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(rows)
        write_atomic(self.path, buf.getvalue().encode("utf-8"))
        return rows

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - closed in close()
        if self._file.tell() == 0:
            self._write(self.header)
            fsync_path(self.path.parent)

    def append(self, values: Mapping[str, Any]) -> None:
        self._write([cell(values.get(c)) for c in self.header])

    def _write(self, cells: Sequence[str]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        with self._lock:
            assert self._file is not None, "RunsFile.open() first"
            self._file.write(buf.getvalue())  # one write per line: a crash tears at most the last
            self._file.flush()
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
