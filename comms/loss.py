"""Receiver-side link models for peer messages (ALGORITHMS.md §6).

STUB: field names of LinkSpec are fixed; the models are being written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class LinkSpec:
    """How one receiver hears one sender on one topic."""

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
