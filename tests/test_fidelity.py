"""The dissertation's claims as rates over families of perturbed starts, each against a control.

Every built-in T and S scenario declares a ``[perturb]`` spread (±0.15 m, ±8°); member s of its
family is seed s. Each test runs a reduced family (``N`` members, in process, the same
trajectories as the real processes; durations shortened where the claim is decided early),
computes rates with Wilson 95% intervals, and asserts
- the claim in at least ``HOLDS`` (80%) of the family where the dissertation's algorithm and
  parameters reproduce it, or what we measured where they do not (docs/fidelity.md says which);
- that the control differs (Fisher exact test, p < ``P``) where the claim is about a difference;
- one member over real processes: the same trajectory hash as in process, so the family is what
  ``rasteirinho run`` and ``rasteirinho sweep`` produce.
Measures and the stall are defined in ``experiments.fidelity``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from scipy.stats import binomtest
from support import rasteirinho

from experiments.fidelity import (
    BLIND,
    Rate,
    RunOutcome,
    agent_rate,
    family,
    fisher,
    load_member,
    measure,
    rate,
    run_rate,
)

N = 10  # members per reduced family
JOBS = 2
HOLDS = 0.8  # a claim must hold in this share of the family
P = 0.05  # the control differs: Fisher exact p below this
REACH = 2.7 + 0.2 + 0.15  # d_max from the other's rim, its radius, a tick of approach [m]
ONE_SIDED = (  # b hears nothing from a and its camera sees nothing: only a knows where the other is
    'comms.links=[{from="a", to="b", topic="pose", loss=1.0}]',
    *(f"agents.1.{o}" for o in BLIND),
)
OFF = ("agent_defaults.communicates=false",)
PL = "agent_defaults.planner"


_FAMILIES: dict[tuple[str, tuple[str, ...], float | None], list[RunOutcome]] = {}


def fam(name: str, overrides: tuple[str, ...] = (), duration: float | None = None) -> list[RunOutcome]:
    """The reduced family, measured once per module (tests share controls)."""
    key = (name, overrides, duration)
    if key not in _FAMILIES:
        _FAMILIES[key] = family(name, range(1, N + 1), overrides, duration, jobs=JOBS)
    return _FAMILIES[key]


def holds(r: Rate) -> bool:
    return r.p >= HOLDS


def never(r: Rate) -> bool:
    return r.p <= 1 - HOLDS


def differs(a: Rate, b: Rate) -> bool:
    return fisher(a, b) < P


def real_member(
    tmp_path: Path, name: str, overrides: tuple[str, ...], duration: float, seed: int = 1
) -> None:
    """Member ``seed`` over real processes has the in-process member's trajectory hash (the
    member as the test's family measured it, so it is not run twice)."""
    args = ["run", name, "--quiet", "--seed", str(seed), "--duration", str(duration)]
    for o in overrides:
        args += ["--set", o]
    r = rasteirinho(*args, out=tmp_path / name)
    assert r.status == 0, r.stderr
    assert r.result is not None
    local = fam(name, overrides, duration)[seed - 1] if 1 <= seed <= N else None
    sha = local.sha if local is not None else measure(load_member(name, seed, overrides, duration)).sha
    assert r.result["trajectory_sha256"] == sha


def show(label: str, **rates: Rate) -> None:
    print(label, "; ".join(f"{k} {v}" for k, v in rates.items()))


# --- T3, T4, S5: communication on, off, one-sided ---------------------------------------------


@pytest.mark.parametrize(
    ("name", "duration", "apart"),
    [("t3", 50.0, 2.0), ("t4", 40.0, 1.2), ("s5-opposite", 40.0, 1.5), ("s5-perpendicular", 40.0, 2.0)],
)
def test_agents_react_within_the_danger_distance_and_only_who_knows_deviates(
    tmp_path: Path, name: str, duration: float, apart: float
) -> None:
    """Sharing poses: both agents react when the other comes within d_max of them, keep more than
    ``apart`` metres between centres and never collide. One-sided (Fig. 15: b neither hears a nor
    sees anything): a still reacts, b never does, and they still do not collide. Off: what each
    camera alone gives."""
    on, off, one = fam(name, (), duration), fam(name, OFF, duration), fam(name, ONE_SIDED, duration)
    both = run_rate(on, lambda r: all(o.reacted for o in r.agents.values()))
    near = run_rate(
        on,
        lambda r: all(o.react_distance is not None and o.react_distance <= REACH for o in r.agents.values()),
    )
    sep_on, sep_off = (run_rate(x, lambda r: r.min_separation > apart) for x in (on, off))
    b_on, b_one = agent_rate(on, "b", lambda o: o.reacted), agent_rate(one, "b", lambda o: o.reacted)
    a_one = agent_rate(one, "a", lambda o: o.reacted)
    b_dev = agent_rate(one, "b", lambda o: o.deviated)
    safe = [run_rate(x, lambda r: r.collisions == 0) for x in (on, off, one)]
    show(name, both=both, near=near, sep_on=sep_on, sep_off=sep_off, b_on=b_on, b_one=b_one, a_one=a_one)
    assert holds(both) and holds(near) and holds(sep_on)
    assert holds(a_one) and never(b_one) and never(b_dev) and differs(b_on, b_one)
    assert all(holds(s) for s in safe)
    if name in ("t3", "t4"):  # the Kinect alone lets them come closer: communication matters
        assert never(sep_off) and differs(sep_on, sep_off)
    else:  # 360° sensing: each sees the other anyway, sharing poses changes little
        assert holds(run_rate(off, lambda r: all(o.reacted for o in r.agents.values())))
    real_member(tmp_path, name, ONE_SIDED, duration)


def test_t4_only_b_reacts_without_communication_and_the_paths_do_not_cross(tmp_path: Path) -> None:
    """Fig. 23-25: the paths cross, the robots never touch. With our starts B (from above) stops
    at its goal 0.9 m above A's line before A passes, so the paths do not cross (measured, see
    docs/fidelity.md); without communication A's camera never sees B (A does not react)."""
    on, off = fam("t4", (), 40.0), fam("t4", OFF, 40.0)
    a_on, a_off = agent_rate(on, "a", lambda o: o.reacted), agent_rate(off, "a", lambda o: o.reacted)
    crossed = run_rate(on, lambda r: r.crossed)
    show("t4", a_on=a_on, a_off=a_off, crossed=crossed)
    assert holds(a_on) and never(a_off) and differs(a_on, a_off)
    assert never(crossed)
    real_member(tmp_path, "t4", OFF, 40.0)


SWERVE = 15.0  # [s] from the first reaction to 0.25 m off the line: a prompt deviation


def test_s5_aligned_opposite_agents_deviate_later_not_more_abruptly() -> None:
    """The conclusion: "when agents are aligned and moving in opposite directions, they have a
    more abrupt behavior when they deviate". Measured as how soon the pair leaves its line after
    first feeling the other (0.25 m off within 15 s): misaligned (s5-opposite, Fig. 14, the
    control) in most members, aligned (s5-aligned, the same line) in none: pushed straight back,
    the aligned pair backs off before it breaks sideways. Not reproduced (docs/fidelity.md)."""
    misaligned, aligned = fam("s5-opposite", (), 40.0), fam("s5-aligned", (), 40.0)

    def prompt(r: RunOutcome) -> bool:
        return any(o.swerve_time is not None and o.swerve_time <= SWERVE for o in r.agents.values())

    rates = [run_rate(x, prompt) for x in (misaligned, aligned)]
    show("s5 swerve within 15 s", misaligned=rates[0], aligned=rates[1])
    assert holds(rates[0]) and never(rates[1]) and differs(*rates)
    assert run_rate(aligned, lambda r: r.collisions == 0).p >= HOLDS


# --- T3, T4, S5: chattering ---------------------------------------------------------------------

TAU = "agent_defaults.controller.force_tau=2.5"  # the force filter at the controller's 1/γ [s]
SMOOTH = 0.4 / 0.15  # γ / v_max: one reversal per 0.375 m, what full speed covers in 1/γ [1/m]


def smooth(r: RunOutcome) -> bool:
    return all(max(o.chatter_v, o.chatter_w) <= SMOOTH for o in r.agents.values())


@pytest.mark.parametrize(
    ("name", "duration"), [("t3", 50.0), ("t4", 40.0), ("s5-opposite", 40.0), ("s5-perpendicular", 40.0)]
)
def test_the_force_filter_keeps_the_meeting_smooth(name: str, duration: float) -> None:
    """The dissertation's figures show smooth deviations: no command reverses faster than the
    Aicardi controller can follow (its time constant 1/γ = 2.5 s, 0.375 m at v_max), i.e. at most
    γ / v_max = 2.67 speed-change or turn-rate reversals per metre. The sources' α = 0 field
    (the control, the default) chatters on the danger zone's edge far above that; filtered at
    τ = 1/γ (``controller.force_tau``, our option) every agent stays under it, collision-free."""
    plain, filtered = fam(name, (), duration), fam(name, (TAU,), duration)
    under = [run_rate(x, smooth) for x in (plain, filtered)]
    safe = run_rate(filtered, lambda r: r.collisions == 0)
    show(f"{name} chatter", smooth_plain=under[0], smooth_filtered=under[1], safe=safe)
    assert holds(under[1]) and holds(safe) and never(under[0]) and differs(*under)


# --- T5, T6: the held point ---------------------------------------------------------------------

OSCILLATING = 8.0  # heading-rate sign changes per metre above which a run oscillates [1/m]


@pytest.mark.parametrize(("name", "held", "duration"), [("t5", False, 60.0), ("t6", True, 120.0)])
def test_holding_the_nearest_point_stops_the_oscillation(
    tmp_path: Path, name: str, held: bool, duration: float
) -> None:
    """T5 (no hold) oscillates as the obstacle leaves and re-enters the 57° view; T6 (hold 1 s)
    avoids smoothly. Each against the other hold setting on its own family: without the hold
    most members oscillate (more than 8 sign changes per metre) and each member oscillates more
    than with it. With the hold T5's family is smooth; T6's (two obstacles) still oscillates in
    about a third of its members (measured, docs/fidelity.md)."""
    other = (f"agent_defaults.sensor.hold_time={0.0 if held else 1.0}",)
    written, flipped = fam(name, (), duration), fam(name, other, duration)
    no_hold, hold = (flipped, written) if held else (written, flipped)
    osc_off, osc_on = (agent_rate(x, "a", lambda o: o.oscillation > OSCILLATING) for x in (no_hold, hold))
    paired = rate(
        a.agents["a"].oscillation > b.agents["a"].oscillation for a, b in zip(no_hold, hold, strict=True)
    )
    safe = agent_rate(hold, "a", lambda o: o.collisions == 0)
    show(name, oscillating_without_hold=osc_off, oscillating_with_hold=osc_on, more_without=paired, safe=safe)
    assert holds(osc_off) and differs(osc_off, osc_on) and holds(paired) and holds(safe)
    if not held:  # T5's family with the hold: smooth in most members
        assert never(osc_on)
    real_member(tmp_path, name, (), duration)


def test_t5_without_hold_passes_tangent_to_the_obstacle() -> None:
    """Fig. 26: without the hold the robot "does not surpass the obstacle safely, passing by
    tangent"; with it (the control) it keeps a margin."""
    no_hold, hold = fam("t5", (), 60.0), fam("t5", ("agent_defaults.sensor.hold_time=1.0",), 60.0)
    tangent = [agent_rate(x, "a", lambda o: o.clearance_to["obstacle"] < 0.15) for x in (no_hold, hold)]
    show("t5 tangent", without_hold=tangent[0], with_hold=tangent[1])
    assert holds(tangent[0]) and differs(tangent[0], tangent[1])


ALL_POINTS = f'{PL}.camera="all-points"'


def test_t5_every_camera_point_repelling_oscillates_too_until_held() -> None:
    """The dissertation's first Kinect approach (its eqs. 11-12: the mean repulsion of every
    camera point, ``camera = "all-points"``): "the obstacle is always entering and leaving the
    field of view, which causes an oscillating movement"; holding the repulsion for a time
    "solves the problem in case of open field". On T5's family: more than 8 sign changes per
    metre in most members without the hold, in none with it held 1 s (the control)."""
    no_hold = fam("t5", (ALL_POINTS,), 60.0)
    hold = fam("t5", (ALL_POINTS, "agent_defaults.sensor.hold_time=1.0"), 60.0)
    osc = [agent_rate(x, "a", lambda o: o.oscillation > OSCILLATING) for x in (no_hold, hold)]
    safe = [agent_rate(x, "a", lambda o: o.collisions == 0 and o.arrived) for x in (no_hold, hold)]
    show("t5 all points", oscillating_without_hold=osc[0], oscillating_with_hold=osc[1])
    assert holds(osc[0]) and never(osc[1]) and differs(*osc) and all(holds(x) for x in safe)


# --- T1, T2: what the repulsion sees --------------------------------------------------------------

CONE = f"{PL}.map_fov_deg=57.0"
ALL_ROUND = f"{PL}.map_fov_deg=360.0"


T2_DURATION = 130.0  # [s] the cell is passed (or not) by then; every measure here is a minimum so far


def test_t2_passes_tangent_to_the_cell_only_when_the_map_is_felt_through_the_camera(tmp_path: Path) -> None:
    """Fig. 18: "it goes more to the tangent in the obstacle". Felt through the 57° cone (as the
    T scenarios run) the robot passes the work cell within 0.3 m; with the whole known map felt in
    every direction (the control) it keeps about 2.3 m. Neither reaches the goal, 1.1 m below the
    top wall: inside the wall's 2.7 m danger zone K_rep 2 > K_att 1 (measured, docs/fidelity.md)."""
    cone, round_ = fam("t2", (), T2_DURATION), fam("t2", (ALL_ROUND,), T2_DURATION)
    tangent = [agent_rate(x, "a", lambda o: o.clearance_to["cell"] < 0.3) for x in (cone, round_)]
    safe = agent_rate(cone, "a", lambda o: o.collisions == 0)
    show("t2", tangent_cone=tangent[0], tangent_360=tangent[1], safe=safe)
    assert holds(tangent[0]) and never(tangent[1]) and differs(*tangent) and holds(safe)
    real_member(tmp_path, "t2", (), T2_DURATION)


def test_t1_deflects_around_the_cell_only_with_the_whole_map() -> None:
    """Fig. 16: the robot "deflects its trajectory when it feels the forces of repulsion". With
    the whole map felt (control) it bends more than 0.25 m off its straight line; through the
    camera cone it sees the cell only edge-on and goes nearly straight (measured). Both arrive
    (within 110 s: the 30-member families arrive by 96 s)."""
    cone, round_ = fam("t1", (), 110.0), fam("t1", (ALL_ROUND,), 110.0)
    dev = [agent_rate(x, "a", lambda o: o.deviated) for x in (cone, round_)]
    arrived = [agent_rate(x, "a", lambda o: o.arrived) for x in (cone, round_)]
    show("t1", deviated_cone=dev[0], deviated_360=dev[1], arrived_cone=arrived[0], arrived_360=arrived[1])
    assert never(dev[0]) and holds(dev[1]) and differs(*dev)
    assert all(holds(a) for a in arrived)


# --- T7: people ---------------------------------------------------------------------------------


def test_t7_the_robot_sees_the_people_and_avoids_them(tmp_path: Path) -> None:
    """Fig. 31: the robot feels each person and changes course; a blind camera is the control.
    90 s: both people have crossed and the 30-member family has arrived by 84 s."""
    seeing, blind = fam("t7", (), 90.0), fam("t7", tuple(f"agent_defaults.{o}" for o in BLIND), 90.0)
    reacted = agent_rate(seeing, "a", lambda o: o.reacted)
    safe = [run_rate(x, lambda r: r.collisions == 0) for x in (seeing, blind)]
    show("t7", reacted=reacted, safe_seeing=safe[0], safe_blind=safe[1])
    assert holds(reacted) and holds(safe[0]) and differs(*safe)
    real_member(tmp_path, "t7", (), 90.0)


# --- S1-S4: local minima, per planner, on one family ----------------------------------------------

S_DURATION = 300.0  # [s] S3's slow escape: members 1-10 arrive by 277 s; a stall is judged over 60 s
S4_DURATION = 250.0  # [s] S4's members 1-10 arrive by 242 s (the 30-member family, 300 s)
# [s] S1 and S2: every measure asserted is decided by then and cannot change later: a stall
# that has happened, an arrival that has not (the 30-member families, 300 s, arrive nowhere).
# S1's members 1-10 first stall by 69 s (vff), 177 s (vff-com), 184 s (vff-com-aux).
S1_DURATION = 200.0
MINIMUM_DURATION = 150.0


def test_s1_classic_vff_stalls_and_so_does_centre_of_mass_with_the_dissertations_gains(
    tmp_path: Path,
) -> None:
    """Fig. 7: classic VFF stalls at the protuberance; Fig. 9: centre-of-mass VFF passes from the
    same start. On S1's family every planner stalls (a 60 s window without 0.3 m of new progress)
    and none arrives within 200 s (nor within 300 s in the 30-member family): with
    K_cent = K_rep = 2 (the tables list no K_cent) the
    centre of mass does not get the robot past the protuberance, so the success rates of classic
    VFF, centre of mass and centre of mass + auxiliary point do not differ (measured; the former
    k_cent = 0.5 does not pass on this family either, docs/fidelity.md)."""
    runs = {
        planner: fam("s1-vff-minimum", (f'{PL}.name="{planner}"',), S1_DURATION)
        for planner in ("vff", "vff-com", "vff-com-aux")
    }
    stalled = {k: agent_rate(v, "a", lambda o: o.first_stall is not None) for k, v in runs.items()}
    arrived = {k: agent_rate(v, "a", lambda o: o.arrived) for k, v in runs.items()}
    stuck = {k: agent_rate(v, "a", lambda o: o.stuck) for k, v in runs.items()}
    show("s1 ever stalled", **stalled)
    show("s1 stuck at the end", **stuck)
    show("s1 arrived", **arrived)
    assert all(holds(r) for r in stalled.values())
    assert all(never(r) for r in arrived.values())
    assert not differs(arrived["vff"], arrived["vff-com"]) and not differs(
        arrived["vff"], arrived["vff-com-aux"]
    )
    assert all(agent_rate(v, "a", lambda o: o.collisions == 0).p >= HOLDS for v in runs.values())
    real_member(tmp_path, "s1-vff-minimum", (f'{PL}.name="vff"',), S1_DURATION)


def test_s3_aligned_is_slow_but_escapes_and_s4_auxiliary_point(tmp_path: Path) -> None:
    """Figs. 10-11: start, centre of mass and goal aligned: centre-of-mass VFF nearly stalls
    (a 60 s window without progress) but escapes, late. Variable weights: the dissertation says
    fewer local minima; we measure as many stalls as with unit weights. Figs. 12-13: the
    auxiliary point escapes faster on a longer path; with its attraction added to the goal's (as
    described) it arrives a few seconds earlier on the same path (measured, docs/fidelity.md)."""
    unit = fam("s3-com-aligned", (), S_DURATION)
    variable = fam("s3-com-aligned", (f'{PL}.weights="variable"',), S_DURATION)
    aux = fam("s4-com-aux-aligned", (), S4_DURATION)
    slow = agent_rate(unit, "a", lambda o: o.first_stall is not None and o.arrived)
    arrived = {
        k: agent_rate(v, "a", lambda o: o.arrived)
        for k, v in (("unit", unit), ("variable", variable), ("aux", aux))
    }
    stalled = {
        k: agent_rate(v, "a", lambda o: o.first_stall is not None)
        for k, v in (("unit", unit), ("variable", variable), ("aux", aux))
    }
    pairs = [(a.agents["a"], b.agents["a"]) for a, b in zip(aux, unit, strict=True)]
    faster = rate(x.arrived and (not y.arrived or x.time_to_goal < y.time_to_goal) for x, y in pairs)
    longer = rate(x.path_length > y.path_length for x, y in pairs)
    show("s3/s4 arrived", **arrived)
    show("s3/s4 ever stalled", **stalled, slow_but_escapes=slow, aux_faster=faster, aux_longer=longer)
    assert holds(slow)  # Figs. 10-11 reproduced: a stall on the way, then the goal
    assert all(holds(r) for r in arrived.values())
    assert holds(faster) and never(longer)  # faster, as Fig. 13 says, but not on a longer path
    assert all(agent_rate(v, "a", lambda o: o.collisions == 0).p >= HOLDS for v in (unit, variable, aux))
    assert not differs(stalled["unit"], stalled["variable"])  # no fewer minima measured
    real_member(tmp_path, "s3-com-aligned", (), S_DURATION)


def test_s2_vff90_stalls_where_classic_vff_also_stalls() -> None:
    """Fig. 8: the 90° force (always the same direction) leads the robot into a local minimum;
    the control is classic VFF on the same family, which stalls there as well (the dissertation
    says the 90° force improves on classic VFF; not on this family)."""
    v90 = fam("s2-vff90-minimum", (), MINIMUM_DURATION)
    classic = fam("s2-vff90-minimum", (f'{PL}.name="vff"',), MINIMUM_DURATION)
    stuck = [
        agent_rate(x, "a", lambda o: o.first_stall is not None and not o.arrived) for x in (v90, classic)
    ]
    show("s2 minimum stalled, not arrived", vff90=stuck[0], vff=stuck[1])
    assert holds(stuck[0]) and holds(stuck[1]) and not differs(*stuck)  # no better than classic VFF here


def test_s2_vff90_oscillates_more_than_classic_vff_on_the_way() -> None:
    """Fig. 8's second case: the 90° force makes the robot oscillate. Over the first
    ``MINIMUM_DURATION`` the turn rate reverses more often than ``SMOOTH`` per metre with either
    planner, and member by member more often with the 90° force than with classic VFF on the
    same start (the control; a sign test). Over the 30-member family's 300 s it is the other
    way round: classic VFF stalls longer and dithers in place (docs/fidelity.md). Neither
    arrives: the goal lies inside the bottom wall's danger zone."""
    v90 = fam("s2-vff90-oscillation", (), MINIMUM_DURATION)
    classic = fam("s2-vff90-oscillation", (f'{PL}.name="vff"',), MINIMUM_DURATION)
    swings = [agent_rate(x, "a", lambda o: o.chatter_w > SMOOTH) for x in (v90, classic)]
    more = rate(a.agents["a"].chatter_w > b.agents["a"].chatter_w for a, b in zip(v90, classic, strict=True))
    arrived = [agent_rate(x, "a", lambda o: o.arrived) for x in (v90, classic)]
    show("s2 oscillation", swings_vff90=swings[0], swings_vff=swings[1], more_with_vff90=more)
    assert holds(swings[0]) and holds(swings[1])
    assert holds(more) and binomtest(more.k, more.n, 0.5, alternative="greater").pvalue < P
    assert arrived[0].k == 0 and arrived[1].k == 0
