"""Receiver-side link models for peer messages (docs/algorithms.md §6).

One `Link` is what one receiver hears from one sender on one topic. For every peer message it
decides a `Fate`: delivered or not, after how many ticks, in how many copies.

Loss models
-----------
- ``perfect``: no random loss. Delay, jitter, duplication and the range limit still apply if set.
- ``bernoulli``: each message is dropped independently with probability ``loss``.
- ``gilbert-elliott``: a two-state hidden Markov chain (Gilbert 1960, "Capacity of a burst-noise
  channel", Bell Syst. Tech. J. 39; Elliott 1963, "Estimates of error rates for codes on
  burst-noise channels", Bell Syst. Tech. J. 42). Message n sees the channel in state X_n in
  {Good, Bad}; it is delivered with probability k in Good and h in Bad; then the chain moves,
  P(G->B) = p, P(B->G) = r. The first message sees Good. This is Linux netem's
  ``loss gemodel p r 1-h 1-k`` (tc-netem(8); ``loss_gilb_ell`` in net/sched/sch_netem.c, which
  also decides the loss from the state the packet finds and then moves the chain).

Delay: ``delay + jitter`` seconds, jitter uniform in [-jitter, +jitter] or normal(0, jitter),
clipped at 0 s, then rounded UP to whole ticks of ``dt`` (lockstep, docs/design.md "Time: lockstep by
default"). Reordering follows from jitter. A delivered message is duplicated with probability
``duplicate``; both copies arrive on the same tick. Beyond ``range`` metres nothing is delivered.

Determinism
-----------
The generator is seeded from (run seed, sender, receiver, topic) by a stable hash (BLAKE2b of the
UTF-8 strings, never Python's salted ``hash()``). Every call to `Link.fate` consumes exactly
`DRAWS_PER_FATE` uniforms, whatever the model and the outcome, in a fixed role per slot (chain
move, loss, jitter, duplication): the k-th call always gets the k-th tuple, so changing e.g. the
jitter does not move any loss decision. Draws are per *call*, consumed in call order: the caller
guarantees that calls come in increasing sequence order per link (a sequence number the sender
skipped consumes nothing). Uniforms are drawn from the generator in blocks for speed; the block
size does not change the values.
"""

from __future__ import annotations

import hashlib
import heapq
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from comms.errors import FieldError

MODELS = ("perfect", "bernoulli", "gilbert-elliott")
JITTER_DISTS = ("uniform", "normal")
DRAWS_PER_FATE = 4  # uniforms per fate() call: [chain move, loss, jitter, duplicate]
_BLOCK = 1024  # fate() calls per block of uniforms
_TICK_EPS = 1e-9  # [ticks] so that e.g. 0.3 s / 0.1 s = 3.0000000000000004 still rounds to 3

_PROBABILITIES = ("loss", "p", "r", "h", "k", "duplicate")


@dataclass(frozen=True)
class LinkSpec:
    """How one receiver hears one sender on one topic. Validated on construction."""

    model: str = "bernoulli"  # "perfect" | "bernoulli" | "gilbert-elliott"
    loss: float = 0.0  # Bernoulli drop probability [-]
    p: float = 0.0  # Gilbert-Elliott P(Good -> Bad) per message [-]
    r: float = 1.0  # Gilbert-Elliott P(Bad -> Good) per message [-]
    h: float = 0.0  # delivery probability in Bad (netem loss 1-h) [-]
    k: float = 1.0  # delivery probability in Good (netem loss 1-k) [-]
    delay: float = 0.0  # fixed one-way delay [s]
    jitter: float = 0.0  # jitter scale [s]: half-width (uniform) or sigma (normal)
    jitter_dist: str = "uniform"  # "uniform" | "normal"
    duplicate: float = 0.0  # probability a delivered message arrives twice [-]
    range: float = math.inf  # no delivery beyond this sender-receiver distance [m]

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise FieldError (a ValueError) naming the first field that is out of range."""
        if self.model not in MODELS:
            raise FieldError("model", f"unknown model {self.model!r}", f"expected one of {MODELS}", LinkSpec)
        if self.jitter_dist not in JITTER_DISTS:
            raise FieldError(
                "jitter_dist",
                f"unknown distribution {self.jitter_dist!r}",
                f"expected one of {JITTER_DISTS}",
                LinkSpec,
            )
        for f in fields(self):
            if f.name in ("model", "jitter_dist"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise FieldError(f.name, f"expected a number, got {value!r}", owner=LinkSpec)
        for name in _PROBABILITIES:
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise FieldError(name, f"a probability must be in [0, 1], got {value!r}", owner=LinkSpec)
        for name in ("delay", "jitter"):
            value = getattr(self, name)
            if not 0.0 <= value < math.inf:
                raise FieldError(name, f"must be finite and >= 0 s, got {value!r}", owner=LinkSpec)
        if not self.range >= 0.0:  # also rejects NaN; inf means unlimited
            raise FieldError("range", f"must be >= 0 m (inf = unlimited), got {self.range!r}", owner=LinkSpec)


@dataclass(frozen=True, slots=True)
class Fate:
    """What happens to one peer message on one link."""

    delivered: bool
    delay_ticks: int  # [ticks] >= 0; 0 = handed over on the tick it was received
    copies: int  # 0 when not delivered, 1, or 2 when duplicated
    reason: str  # "delivered" | "dropped" | "out-of-range"


_DROPPED = Fate(False, 0, 0, "dropped")
_OUT_OF_RANGE = Fate(False, 0, 0, "out-of-range")
_ON_TIME = Fate(True, 0, 1, "delivered")


def _stable_hash(text: str) -> int:
    """64-bit hash of a string that is the same in every process and on every machine."""
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little")


def link_seed(run_seed: int, sender: str, receiver: str, topic: str) -> np.random.SeedSequence:
    """The seed of the link (run_seed, sender, receiver, topic)."""
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or run_seed < 0:
        raise ValueError(f"run_seed: expected an int >= 0, got {run_seed!r}")
    return np.random.SeedSequence(
        [run_seed, _stable_hash(sender), _stable_hash(receiver), _stable_hash(topic)]
    )


class Link:
    """One receiver hearing one sender on one topic; owned by that receiver (mutable)."""

    def __init__(
        self, spec: LinkSpec, run_seed: int, sender: str, receiver: str, topic: str, dt: float
    ) -> None:
        if not 0.0 < dt < math.inf:
            raise ValueError(f"dt: the tick period must be finite and > 0 s, got {dt!r}")
        spec.validate()
        self.spec = spec
        self.dt = dt  # [s]
        self._rng = np.random.default_rng(link_seed(run_seed, sender, receiver, topic))
        self._bad = False  # Gilbert-Elliott state the next message will see; starts Good
        # Per-model constants: (delivery prob in Good, in Bad, P(G->B), P(B->G)).
        if spec.model == "perfect":
            self._k, self._h, self._p, self._r = 1.0, 1.0, 0.0, 1.0
        elif spec.model == "bernoulli":
            self._k = self._h = 1.0 - spec.loss
            self._p, self._r = 0.0, 1.0
        else:
            self._k, self._h, self._p, self._r = spec.k, spec.h, spec.p, spec.r
        self._move: list[float] = []
        self._loss: list[float] = []
        self._ticks: list[int] = []
        self._dup: list[float] = []
        self._i = _BLOCK  # index into the current block; forces a refill on the first call
        self._delivered: dict[tuple[int, int], Fate] = {}
        # A link that never drops, delays or duplicates decides every message alike: its draws
        # would change nothing, and the generator is this link's alone, so it takes none.
        self._lossless = (
            self._k >= 1.0 and self._h >= 1.0 and spec.delay == 0.0 and spec.jitter == 0.0
            and spec.duplicate <= 0.0
        )

    def _refill(self) -> None:
        u = self._rng.random((_BLOCK, DRAWS_PER_FATE))  # [0, 1)
        spec = self.spec
        if spec.jitter > 0.0:
            if spec.jitter_dist == "uniform":
                offset = (2.0 * u[:, 2] - 1.0) * spec.jitter  # [s] in [-jitter, +jitter)
            else:
                from scipy.special import ndtri  # here: importing scipy costs every process ~0.2 s

                with np.errstate(divide="ignore"):  # ndtri(0) = -inf, clipped to 0 s below
                    offset = ndtri(u[:, 2]) * spec.jitter  # [s] normal(0, jitter)
            total = np.maximum(spec.delay + offset, 0.0)  # [s]
        else:
            total = np.full(_BLOCK, spec.delay)  # [s]
        ticks = np.maximum(np.ceil(total / self.dt - _TICK_EPS), 0.0)  # [ticks]
        self._move = u[:, 0].tolist()
        self._loss = u[:, 1].tolist()
        self._ticks = ticks.astype(np.int64).tolist()
        self._dup = u[:, 3].tolist()
        self._i = 0

    def fate(self, seq: int, distance: float) -> Fate:
        """Fate of the next message on this link; distance sender-receiver [m].

        Call once per message in increasing `seq` order: the draws belong to the call, not to
        `seq`, which is only part of the contract (gaps the sender skipped cost no draws).
        The Gilbert-Elliott chain advances on every call, in range or not: the channel state is
        a property of the medium, not of the geometry.
        """
        if self._lossless:
            return _OUT_OF_RANGE if distance > self.spec.range else _ON_TIME
        if self._i >= _BLOCK:
            self._refill()
        i = self._i
        self._i = i + 1
        if self._bad:
            ok = self._loss[i] < self._h
            self._bad = self._move[i] >= self._r
        else:
            ok = self._loss[i] < self._k
            self._bad = self._move[i] < self._p
        if distance > self.spec.range:
            return _OUT_OF_RANGE
        if not ok:
            return _DROPPED
        copies = 2 if self._dup[i] < self.spec.duplicate else 1
        key = (self._ticks[i], copies)
        fate = self._delivered.get(key)
        if fate is None:  # Fate is immutable, so equal fates can be one object (saves ~1 µs)
            fate = self._delivered[key] = Fate(True, key[0], copies, "delivered")
        return fate


def closed_form_ge(spec: LinkSpec) -> tuple[float, float]:
    """Stationary (mean loss rate [-], mean loss-burst length [messages]) of a link's loss model.

    For Gilbert-Elliott with stationary state probabilities pi_G = r/(p+r), pi_B = p/(p+r)
    (pi_G = 1 when p = r = 0, as the chain starts in Good), delivery probabilities d = (k, h),
    losses l = 1 - d and transition matrix P:

        loss rate  L = pi_G (1-k) + pi_B (1-h)
        burst      B = L / P(message n delivered, message n+1 lost) = L / (pi diag(d) P l)

    B is the mean length of a run of consecutive losses: each run starts with exactly one
    delivered->lost transition. With h > 0 or k < 1 runs of losses are not Bad-state sojourns;
    for the simple Gilbert model (h = 0, k = 1) B reduces to 1/r. Bernoulli gives
    B = 1/(1-loss) (a geometric run); perfect gives (0, 0). B is 0 when nothing is lost and inf
    when everything is lost. The range limit is geometry and is not part of this.
    """
    spec.validate()
    if spec.model == "perfect":
        return 0.0, 0.0
    if spec.model == "bernoulli":
        p, r, k, h = 0.0, 1.0, 1.0 - spec.loss, 1.0 - spec.loss
    else:
        p, r, k, h = spec.p, spec.r, spec.k, spec.h
    pi_g, pi_b = (r / (p + r), p / (p + r)) if p + r > 0.0 else (1.0, 0.0)
    loss = pi_g * (1.0 - k) + pi_b * (1.0 - h)
    # P(delivered now, lost next), summed over the state now and the state next.
    from_good = pi_g * k * ((1.0 - p) * (1.0 - k) + p * (1.0 - h))
    from_bad = pi_b * h * (r * (1.0 - k) + (1.0 - r) * (1.0 - h))
    start = from_good + from_bad
    if loss <= 0.0:
        return 0.0, 0.0
    if start <= 0.0:
        return loss, math.inf
    return loss, loss / start


@dataclass(slots=True)
class _Counts:
    received: int = 0  # messages seen by the loss model (before its decision)
    delivered: int = 0
    dropped: int = 0
    out_of_range: int = 0
    late: int = 0  # delivered with delay_ticks > 0
    duplicates: int = 0  # extra copies delivered
    last_seq: int | None = None  # highest sequence number recorded


class Ledger:
    """Per receiver: the fate of every peer message, counted per (sender, topic)."""

    def __init__(self) -> None:
        self._counts: dict[tuple[str, str], _Counts] = {}

    def record(self, sender: str, topic: str, seq: int, fate: Fate) -> None:
        c = self._counts.get((sender, topic))
        if c is None:
            c = self._counts[(sender, topic)] = _Counts()
        c.received += 1
        if fate.delivered:
            c.delivered += 1
            c.late += fate.delay_ticks > 0
            c.duplicates += fate.copies - 1
        elif fate.reason == "out-of-range":
            c.out_of_range += 1
        else:
            c.dropped += 1
        if c.last_seq is None or seq > c.last_seq:
            c.last_seq = seq

    def totals(self) -> dict[str, dict[str, dict[str, Any]]]:
        """{sender: {topic: counts}}, plain JSON types; loss_rate = 1 - delivered/received."""
        out: dict[str, dict[str, dict[str, Any]]] = {}
        for (sender, topic), c in sorted(self._counts.items()):
            out.setdefault(sender, {})[topic] = {
                "received": c.received,
                "delivered": c.delivered,
                "dropped": c.dropped,
                "out_of_range": c.out_of_range,
                "late": c.late,
                "duplicates": c.duplicates,
                "last_seq": c.last_seq,
                "loss_rate": 1.0 - c.delivered / c.received,
            }
        return out


LEDGER_FIELDS = ("received", "delivered", "dropped", "out_of_range", "late", "duplicates")


def compact(ledger: Ledger) -> dict[str, tuple[int, ...]]:
    """The counts as ``{"<sender>/<topic>": (received, delivered, dropped, out_of_range, late,
    duplicates)}``, as an agent's ``Stats`` and telemetry carry them."""
    return {  # the fields spelled out, in LEDGER_FIELDS order: this runs for every telemetry
        f"{s}/{t}": (c.received, c.delivered, c.dropped, c.out_of_range, c.late, c.duplicates)
        for (s, t), c in sorted(ledger._counts.items())
    }


def expand(links: dict[str, tuple[int, ...]]) -> dict[str, dict[str, dict[str, Any]]]:
    """Inverse of :func:`compact`, with the observed loss rate: ``{sender: {topic: counts}}``."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for key, values in sorted(links.items()):
        sender, topic = key.rsplit("/", 1)
        counts: dict[str, Any] = dict(zip(LEDGER_FIELDS, values, strict=False))
        received = counts.get("received", 0)
        counts["loss_rate"] = 1.0 - counts.get("delivered", 0) / received if received else None
        out.setdefault(sender, {})[topic] = counts
    return out


class DelayQueue:
    """Items held until their release tick; released by (release_tick, insertion order)."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Any]] = []
        self._n = 0  # insertion counter: ties never compare items

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, release_tick: int, item: Any) -> None:
        heapq.heappush(self._heap, (release_tick, self._n, item))
        self._n += 1

    def pop_due(self, tick: int) -> list[Any]:
        """All items with release_tick <= tick, earliest first, ties in insertion order."""
        out = []
        while self._heap and self._heap[0][0] <= tick:
            out.append(heapq.heappop(self._heap)[2])
        return out
