"""The force filter (agents/smoothing.py, ``controller.force_tau``) on its own.

The family claim (the filter at τ = 1/γ keeps t3, t4 and S5 under the chattering bound, the
sources' field far above it) is ``test_fidelity.test_the_force_filter_keeps_the_meeting_smooth``.
Here: the filter is a first-order lag with the stated time constant, and off means off.
"""

from __future__ import annotations

import math

import pytest

from agents.smoothing import smooth_force

DT = 0.1  # [s]


def test_off_passes_the_force_through() -> None:
    assert smooth_force((1.0, 2.0), (-3.0, 4.0), DT, 0.0) == (-3.0, 4.0)
    assert smooth_force(None, (-3.0, 4.0), DT, 2.5) == (-3.0, 4.0)  # the first tick starts on F(0)


@pytest.mark.parametrize("tau", [1.0, 2.5])
def test_a_jump_of_the_force_is_spread_over_its_time_constant(tau: float) -> None:
    """A force that jumps from +1 to -1 (the look-ahead goal leaping behind the robot) crosses
    zero only after about τ ln 2 and is 1 - e^-1 of the way after τ, as tau dF/dt = F_in - F."""
    f: tuple[float, float] = (1.0, 0.0)
    crossed = None
    for k in range(1, round(5 * tau / DT) + 1):
        f = smooth_force(f, (-1.0, 0.0), DT, tau)
        if crossed is None and f[0] <= 0.0:
            crossed = k * DT
        if k == round(tau / DT):
            assert 2.0 * (1.0 - math.exp(-1.0)) == pytest.approx(1.0 - f[0], rel=0.05)
    assert crossed == pytest.approx(tau * math.log(2.0), abs=2 * DT)
    assert f[0] == pytest.approx(-1.0, abs=0.02)
