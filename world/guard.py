"""What the world accepts as a command, beyond strict decoding (docs/security.md, "What each
process accepts").

Decoding (``comms.messages``) already refuses garbage: wrong kinds and versions, wrong types,
NaN and infinity, oversized payloads. This module refuses what decodes but cannot be a real
robot's command for this tick: a speed far past the robot's limits, an estimate far outside the
map, a sequence number going backwards or jumping ahead of what the agent could have published;
and, in an agent's ``Stats``, malformed counts or ledger. Each refusal has a reason, which the
world counts in ``result.json`` ``rejected``. A command that passes is indistinguishable from
the agent's own on an open run; ``run --secure`` (Zenoh access control) is what stops another
process from sending one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from comms import messages
from comms.keys import TOPICS
from comms.loss import LEDGER_FIELDS

SPEED_SLACK = 1.5  # a command may exceed the controller's saturation by this factor [-]
EST_MARGIN = 50.0  # [m] how far outside the free-space bounds an estimate may be (only absurd ones go)
SEQ_PER_TICK = 2  # net messages an agent publishes per tick at most (a pose and an obstacle)
SEQ_SLACK = 2  # extra sequence numbers tolerated on top of that
MAX_REJECTED_KEYS = 32  # reasons an agent may report (they end up in result.json)
MAX_TRANSPORT_LINKS = 4  # links an agent may report in realtime (it has one UDP session)
FIX_KEYS = frozenset({"accepted", "rejected", "recovered"})  # Stats.fixes counters
# agents.control.ControllerParams defaults, for scenarios that leave v_max / w_max unset (the
# world does not import agents; tests/test_intruders.py checks the two stay equal)
V_MAX_DEFAULT = 0.15  # [m/s]
W_MAX_DEFAULT = 1.0  # [rad/s]


@dataclass(frozen=True)
class Limits:
    v: float  # [m/s] largest plausible |v|
    w: float  # [rad/s] largest plausible |w|


def limits(controller: Mapping[str, object]) -> Limits:
    v = controller.get("v_max", V_MAX_DEFAULT)
    w = controller.get("w_max", W_MAX_DEFAULT)
    return Limits(float(v) * SPEED_SLACK, float(w) * SPEED_SLACK)  # type: ignore[arg-type]


class CommandGuard:
    """Plausibility of decoded commands for one run."""

    def __init__(
        self,
        ids: Sequence[str],
        limits_by_agent: Mapping[str, Limits],
        bounds: tuple[float, float, float, float],
        realtime: bool = False,
    ) -> None:
        self.ids = frozenset(ids)
        self.realtime = realtime
        self.limits = dict(limits_by_agent)
        x0, y0, x1, y1 = bounds
        m = EST_MARGIN
        self.box = (x0 - m, y0 - m, x1 + m, y1 + m)
        self._link_keys = {f"{p}/{t}" for p in ids for t in TOPICS}

    def check(self, aid: str, cmd: messages.Command) -> str | None:
        """The reason to refuse ``cmd`` from agent ``aid`` whatever the run's state, or None."""
        lim = self.limits[aid]
        if abs(cmd.v) > lim.v or abs(cmd.w) > lim.w:
            return "implausible-speed"
        if len(cmd.est) != 3 or not self._inside(cmd.est[0], cmd.est[1]):
            return "implausible-estimate"
        return None

    def check_stats(self, aid: str, stats: messages.Stats) -> str | None:
        """The reason to refuse agent ``aid``'s ``stats`` (they end up in result.json), or None."""
        if min(stats.sent, stats.received, stats.dropped) < 0 or stats.dropped > stats.received:
            return "bad-counts"
        for key, counts in stats.links.items():
            if key not in self._link_keys or len(counts) != len(LEDGER_FIELDS) or min(counts, default=0) < 0:
                return "bad-links"
        if len(stats.rejected) > MAX_REJECTED_KEYS or any(
            len(r) > 64 or n < 0 for r, n in stats.rejected.items()
        ):
            return "bad-rejected"
        if not self._transport_ok(aid, stats.transport):
            return "bad-transport"
        if not stats.fixes.keys() <= FIX_KEYS or min(stats.fixes.values(), default=0) < 0:
            return "bad-fixes"
        return None

    def _transport_ok(self, aid: str, transport: object) -> bool:
        """None in lockstep; in realtime ``{"links": [{"dst": str, "reliability": str}, ...],
        "lost": {peer: int >= 0}}``, small (it ends up in result.json)."""
        if transport is None:
            return True
        if not self.realtime or not isinstance(transport, dict) or transport.keys() != {"links", "lost"}:
            return False
        links, lost = transport["links"], transport["lost"]
        if not isinstance(links, list) or len(links) > MAX_TRANSPORT_LINKS:
            return False
        for link in links:
            if not isinstance(link, dict) or link.keys() != {"dst", "reliability"}:
                return False
            if not all(isinstance(v, str) and len(v) <= 128 for v in link.values()):
                return False
        peers = self.ids - {aid}
        return isinstance(lost, dict) and all(
            p in peers and isinstance(n, int) and not isinstance(n, bool) and n >= 0 for p, n in lost.items()
        )

    @staticmethod
    def check_seq(seq: int, last_seq: int, ticks_since: int) -> str | None:
        """``last_seq``: the highest sequence accepted from the agent, ``ticks_since`` ago."""
        if seq < last_seq:
            return "seq-backwards"
        if seq > last_seq + SEQ_PER_TICK * max(1, ticks_since) + SEQ_SLACK:
            return "seq-jump"
        return None

    def _inside(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.box
        return x0 <= x <= x1 and y0 <= y <= y1
