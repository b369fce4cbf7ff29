"""Localization after a kidnap (world/kidnap.py, agents/localization.py "Recovery from a kidnap").

The true robot is moved 0.5 m and turned 20 deg mid-run without its odometry seeing it. The
plain gated filter (``ekf.recover_after = 0``, the control) rejects every honest fix from then
on; the re-initialisation rule must bring the estimate back within 0.1 m within 10 s, keep it
there, and the robot must never call itself done away from its goal. Families run in-process;
one member runs as real processes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import stats
from support import rasteirinho, unmeasured

from agents.localization import EkfParams, EkfState, ekf_init, ekf_step
from agents.pipeline import Outputs
from experiments.local import run_local
from world.scenario import load_scenario
from world.sim import Sim

FAMILY = range(1, 11)  # members (seeds) of the perturbed family
BACK_WITHIN = 10.0  # [s] after the kidnap the estimate must stay within TOLERANCE
TOLERANCE = 0.1  # [m]
ARRIVE = 0.2  # [m]


def _member(seed: int, recover_after: int | None) -> dict[str, object]:
    sets = [f"seed={seed}"]
    if recover_after is not None:
        sets.append(f"agent_defaults.ekf.recover_after={recover_after}")
    s = load_scenario("kidnap", sets)
    (event,) = s.events
    goal = s.agents[0].goal
    done_at: list[tuple[float, float]] = []  # true (x, y) at each tick the agent said done

    def watch(sim: Sim, outs: dict[str, Outputs]) -> None:
        if outs["a"].done:
            done_at.append(sim.prev["a"][:2])

    run = run_local(s, on_tick=watch)
    truth, est = run.trajectories["a"], run.estimates["a"]
    k0 = round(event.time / s.world.dt)  # the tick the kidnap happens in
    err = [math.dist(t[:2], e[:2]) for t, e in zip(truth, est, strict=True)]
    late = err[k0 + round(BACK_WITHIN / s.world.dt) :]
    return {
        "moved": math.dist(truth[k0 + 1][:2], truth[k0][:2]) > 0.45,
        "error_after_kidnap": max(err[k0 + 1 : k0 + 5]),
        "back": bool(late) and max(late) < TOLERANCE,
        "false_done": any(math.dist(p, goal) > ARRIVE for p in done_at),
        "result": run.result["agents"]["a"],
    }


def test_plain_filter_locks_out_and_the_rule_recovers_over_a_family() -> None:
    rule = [_member(seed, None) for seed in FAMILY]  # the default: recovery on
    plain = [_member(seed, 0) for seed in FAMILY]
    for m in rule + plain:
        assert m["moved"] and m["error_after_kidnap"] > 0.4  # the kidnap happened, unseen
    # the control: every honest fix gated out for good, the robot done far from its goal
    assert sum(m["back"] for m in plain) <= 1
    assert all(m["result"]["fix_recoveries"] == 0 for m in plain)
    assert sum(m["false_done"] for m in plain) >= len(plain) - 1
    assert all(m["result"]["fix_rejected"] > 50 for m in plain)
    # the rule: back within 0.1 m within 10 s and kept, never done away from the goal
    assert all(m["back"] for m in rule), [m["result"]["loc_lost_time"] for m in rule]
    assert not any(m["false_done"] for m in rule)
    assert all(m["result"]["arrived"] and not m["result"]["false_done"] for m in rule)
    assert all(m["result"]["fix_recoveries"] >= 1 for m in rule)
    assert all(m["result"]["loc_lost_time"] < BACK_WITHIN for m in rule)
    table = [[sum(m["back"] for m in rule), len(rule) - sum(m["back"] for m in rule)]]
    table.append([sum(m["back"] for m in plain), len(plain) - sum(m["back"] for m in plain)])
    assert stats.fisher_exact(table).pvalue < 0.01


def _offset_fixes(params: EkfParams, fixes: list[tuple[float, float]]) -> list[EkfState]:
    state = ekf_init((0.0, 0.0, 0.0), params)
    out = []
    for fix in fixes:
        for _ in range(4):  # a fix every 5th tick at 10 Hz, standing still
            state = ekf_step(
                state, gyro=0.0, compass=0.0, odo_left=0.0, odo_right=0.0, fix=None, dt=0.1, params=params
            )
        state = ekf_step(
            state, gyro=0.0, compass=0.0, odo_left=0.0, odo_right=0.0, fix=fix, dt=0.1, params=params
        )
        out.append(state)
    return out


def test_rule_needs_consecutive_consistent_rejections() -> None:
    rng = np.random.default_rng(7)
    moved = [(0.4 + 0.05 * a, 0.3 + 0.05 * b) for a, b in rng.standard_normal((12, 2))]
    plain = _offset_fixes(EkfParams(recover_after=0), moved)
    assert plain[-1].fixes_rejected == 12 and plain[-1].fixes_accepted == 0  # locked out
    rule = _offset_fixes(EkfParams(), moved)
    assert rule[3].recoveries == 1 and rule[2].recoveries == 0  # on the 4th rejection
    assert math.dist(rule[3].mean[:2], moved[3]) < 1e-9
    assert rule[-1].fixes_accepted == 8 and rule[-1].recoveries == 1  # then the fixes are let in
    # scattered outliers (0.5-2 m in random directions), even many in a row, are not a kidnap
    angles = rng.uniform(0, 2 * math.pi, 12)
    scattered = [(1.2 * math.cos(a), 1.2 * math.sin(a)) for a in angles]
    assert _offset_fixes(EkfParams(), scattered)[-1].recoveries == 0


def test_kidnap_over_real_processes_reports_the_fix_counters(tmp_path: Path) -> None:
    r = rasteirinho("run", "kidnap", "--quiet", out=tmp_path / "run")
    assert r.status == 0, r.stderr
    a = r.result["agents"]["a"]
    assert a["arrived"] and not a["false_done"] and a["fix_recoveries"] >= 1
    assert a["fix_rejected"] >= 4 and a["fix_accepted"] > 100
    assert a["loc_lost_time"] < BACK_WITHIN
    local = run_local(load_scenario("kidnap")).result
    assert local["trajectory_sha256"] == r.result["trajectory_sha256"]
    assert unmeasured(local["agents"]["a"]) == unmeasured(a)
