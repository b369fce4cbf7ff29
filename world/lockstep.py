"""The world's side of the lockstep, free of I/O: command intake and the run's result.

Both the world process (``world.runtime``, which hears commands over Zenoh) and the in-process
runner (``experiments.local``) hand every agent's ``Command`` to :meth:`Intake.accept` (or its
lockstep and realtime filters :meth:`Intake.take` and :meth:`Intake.take_newest`), step the
``Sim`` with :attr:`Intake.last`, put every agent's newest ``Stats`` in the books with
:meth:`Intake.stats`, and build the result with :func:`run_result`, so the two keep
the same books by construction.
"""

from __future__ import annotations

from comms import messages
from comms.schema import RunResult
from world.guard import CommandGuard
from world.sim import CommandIn, Sim

STOP = CommandIn(0.0, 0.0, (), False)


class Intake:
    """Per agent: the net watermark (its highest sequence accepted), the tick of its last
    accepted command, how many were accepted, and the command the robot drives by."""

    def __init__(self, sim: Sim) -> None:
        self.sim = sim
        ids = list(sim.agents)
        self.seqs = dict.fromkeys(ids, -1)  # net watermark per agent, from its last command
        self.cmd_tick = dict.fromkeys(ids, -1)  # tick of each agent's last accepted command
        self.commands = dict.fromkeys(ids, 0)  # accepted commands per agent
        self.last = {a: STOP for a in ids}  # what each robot drives by this tick
        self.late_commands = 0  # commands that answered an earlier tick's Sense, or none in time

    def accept(self, aid: str, cmd: messages.Command, k: int) -> str | None:
        """Apply one command for tick ``k`` if its sequence is plausible; else the reason."""
        reason = CommandGuard.check_seq(cmd.seq, self.seqs[aid], k - self.cmd_tick[aid])
        if reason is not None:
            return reason
        self.seqs[aid] = max(self.seqs[aid], cmd.seq)
        self.cmd_tick[aid] = k
        self.commands[aid] += 1
        self.last[aid] = CommandIn(cmd.v, cmd.w, cmd.est, cmd.done)
        return None

    def stats(self, aid: str, stats: messages.Stats) -> None:
        """Put an agent's statistics in its track: its newest ``Stats`` is what ``result.json``
        reports (a crashed agent's are at most a second of simulated time old)."""
        track = self.sim.metrics.tracks[aid]
        track.net.update(sent=stats.sent, received=stats.received, dropped=stats.dropped)
        track.links = stats.links
        track.rejected = dict(stats.rejected)
        track.fixes = dict(stats.fixes)
        track.plan = (stats.plan_calls, stats.plan_us_total, stats.plan_us_max)
        track.cpu = dict(stats.cpu_us)
        if isinstance(stats.transport, dict):
            track.transport = stats.transport

    def take(self, aid: str, cmd: messages.Command, k: int, got: set[str]) -> str | None:
        """Lockstep: accept a command only for tick ``k``, one per agent (the first plausible
        one is the agent's); ``got`` gains who answered. Else the reason it was refused."""
        if cmd.tick != k:
            return "stale-tick" if cmd.tick < k else "future-tick"
        if aid in got:
            return "duplicate"
        reason = self.accept(aid, cmd, k)
        if reason is None:
            got.add(aid)
        return reason

    def take_newest(self, aid: str, cmd: messages.Command, k: int, got: set[str]) -> str | None:
        """Realtime: accept the newest command (any tick since the agent's last one, up to
        ``k``), at its own tick; ``got`` gains who answered. Else the reason it was refused."""
        if cmd.tick > k:
            return "future-tick"
        if cmd.tick <= self.cmd_tick[aid]:
            return "stale-tick"
        if cmd.tick < k:
            self.late_commands += 1  # answered a Sense of an earlier period: still the newest
        reason = self.accept(aid, cmd, cmd.tick)
        if reason is None:
            got.add(aid)
        return reason


def run_result(sim: Sim) -> RunResult:
    """What every run's result has, the in-process runner's and the world process's (which
    fills in the rest of its own)."""
    m = sim.metrics
    return RunResult(
        scenario=sim.scenario.name,
        seed=sim.scenario.seed,
        sim_time=sim.t,
        ticks=sim.tick,
        collisions=m.collisions,
        trajectory_sha256=m.trajectory_sha256,
        agents=m.agents(),
    )
