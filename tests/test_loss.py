"""Tests of comms/loss.py: statistics against closed forms, determinism, validation, queues."""

from __future__ import annotations

import itertools
import json
import math
import os
import statistics
import subprocess
import sys

import pytest

from comms.loss import DelayQueue, Fate, Ledger, Link, LinkSpec, closed_form_ge

DT = 0.1  # [s]


def fates(spec: LinkSpec, n: int, seed: int = 7, distance: float = 0.0, **names: str) -> list[Fate]:
    ids = {"sender": "r1", "receiver": "r2", "topic": "pose"} | names
    link = Link(spec, seed, ids["sender"], ids["receiver"], ids["topic"], DT)
    return [link.fate(seq, distance) for seq in range(n)]


def loss_and_burst(fs: list[Fate]) -> tuple[float, float]:
    """Observed loss rate and mean length of runs of consecutive losses [messages]."""
    lost = [not f.delivered for f in fs]
    runs = sum(1 for i, x in enumerate(lost) if x and (i == 0 or not lost[i - 1]))
    return sum(lost) / len(lost), sum(lost) / runs


@pytest.mark.parametrize("loss", [0.0, 0.05, 0.3, 0.7, 1.0])
def test_bernoulli_loss_rate(loss: float) -> None:
    fs = fates(LinkSpec(model="bernoulli", loss=loss), 100_000)
    observed = sum(not f.delivered for f in fs) / len(fs)
    assert abs(observed - loss) <= 0.01
    assert all(f.reason == ("delivered" if f.delivered else "dropped") for f in fs)


def test_perfect_never_loses_but_keeps_delay() -> None:
    fs = fates(LinkSpec(model="perfect", loss=0.9, delay=0.25), 10_000)
    assert all(f.delivered and f.copies == 1 and f.delay_ticks == 3 for f in fs)  # ceil(2.5)


@pytest.mark.parametrize(
    "params",
    [
        {"p": 0.02, "r": 0.25, "h": 0.0, "k": 1.0},  # simple Gilbert: burst = 1/r
        {"p": 0.05, "r": 0.3, "h": 0.2, "k": 0.99},  # losses in both states
        {"p": 0.08, "r": 0.5, "h": 0.1, "k": 1.0},  # a DA2GC-like netem setting
    ],
)
def test_gilbert_elliott_matches_closed_form(params: dict[str, float]) -> None:
    spec = LinkSpec(model="gilbert-elliott", **params)
    loss, burst = closed_form_ge(spec)
    # 400k messages: the chain is correlated, so 100k leaves the loss rate only ~3 sigma from 5 %.
    observed_loss, observed_burst = loss_and_burst(fates(spec, 400_000))
    assert observed_loss == pytest.approx(loss, rel=0.05)
    assert observed_burst == pytest.approx(burst, rel=0.05)


def test_closed_form_special_cases() -> None:
    assert closed_form_ge(LinkSpec(model="gilbert-elliott", p=0.1, r=0.4)) == pytest.approx((0.2, 2.5))
    assert closed_form_ge(LinkSpec(model="bernoulli", loss=0.2)) == pytest.approx((0.2, 1.25))
    assert closed_form_ge(LinkSpec(model="perfect")) == (0.0, 0.0)
    assert closed_form_ge(LinkSpec(model="bernoulli", loss=1.0)) == (1.0, math.inf)
    # Stuck in Good (p = r = 0, start Good): loss 1-k, geometric runs.
    assert closed_form_ge(LinkSpec(model="gilbert-elliott", p=0.0, r=0.0, k=0.9)) == pytest.approx(
        (0.1, 1 / 0.9)
    )
    # p + r = 1 with k = h: memoryless, same as Bernoulli.
    ge = LinkSpec(model="gilbert-elliott", p=0.3, r=0.7, h=0.8, k=0.8)
    assert closed_form_ge(ge) == pytest.approx((0.2, 1.25))


def test_gilbert_elliott_starts_good_and_decides_before_moving() -> None:
    # Message 0 finds Good (delivered), then the chain moves to Bad for good (r = 0, h = 0).
    fs = fates(LinkSpec(model="gilbert-elliott", p=1.0, r=0.0, h=0.0, k=1.0), 5)
    assert [f.reason for f in fs] == ["delivered"] + ["dropped"] * 4


def test_uniform_jitter_bounds_and_mean() -> None:
    # total in [0.1, 0.3) s = [2, 6) ticks of 0.05 s; ceil gives 3..6 evenly (2 only at exactly 0.1 s).
    spec = LinkSpec(model="perfect", delay=0.2, jitter=0.1, jitter_dist="uniform")
    link = Link(spec, 3, "r1", "r2", "pose", 0.05)
    ticks = [link.fate(seq, 0.0).delay_ticks for seq in range(100_000)]
    assert min(ticks) >= 2 and max(ticks) == 6
    assert {3, 4, 5, 6} <= set(ticks)
    assert statistics.fmean(ticks) == pytest.approx(4.5, abs=0.02)


def test_normal_jitter_mean_and_std() -> None:
    # total ~ N(0.5, 0.1) s = N(50, 10) ticks of 0.01 s; ceil adds +0.5 to the mean, 1/12 to the variance.
    spec = LinkSpec(model="perfect", delay=0.5, jitter=0.1, jitter_dist="normal")
    link = Link(spec, 3, "r1", "r2", "pose", 0.01)
    ticks = [link.fate(seq, 0.0).delay_ticks for seq in range(100_000)]
    assert statistics.fmean(ticks) == pytest.approx(50.5, abs=0.15)
    assert statistics.pstdev(ticks) == pytest.approx(math.sqrt(100 + 1 / 12), rel=0.02)


@pytest.mark.parametrize("dist", ["uniform", "normal"])
def test_jitter_is_clipped_at_zero_delay(dist: str) -> None:
    fs = fates(LinkSpec(model="perfect", delay=0.0, jitter=0.3, jitter_dist=dist), 20_000)
    ticks = [f.delay_ticks for f in fs]
    assert min(ticks) == 0
    assert 0.4 < ticks.count(0) / len(ticks) < 0.6  # half the jitter draws are negative


def test_delay_rounds_up_to_ticks() -> None:
    for delay, expected in [(0.0, 0), (0.01, 1), (0.1, 1), (0.3, 3), (0.7, 7), (0.31, 4)]:
        assert fates(LinkSpec(model="perfect", delay=delay), 3)[0].delay_ticks == expected


def test_jitter_reorders_and_no_jitter_does_not() -> None:
    def arrivals(spec: LinkSpec) -> list[int]:  # one message per tick: arrival tick = seq + delay
        return [seq + f.delay_ticks for seq, f in enumerate(fates(spec, 2_000))]

    jittery = arrivals(LinkSpec(model="perfect", delay=0.3, jitter=0.3))
    assert any(later < earlier for earlier, later in itertools.pairwise(jittery))
    steady = arrivals(LinkSpec(model="perfect", delay=0.3))
    assert steady == sorted(steady)


def test_duplication_rate() -> None:
    fs = fates(LinkSpec(model="bernoulli", loss=0.2, duplicate=0.1), 100_000)
    delivered = [f for f in fs if f.delivered]
    assert abs(sum(f.copies == 2 for f in delivered) / len(delivered) - 0.1) <= 0.01
    assert all(f.copies == 0 for f in fs if not f.delivered)
    assert {f.copies for f in delivered} == {1, 2}


def test_range_limit() -> None:
    spec = LinkSpec(model="perfect", range=5.0)
    link = Link(spec, 1, "r1", "r2", "pose", DT)
    assert link.fate(0, 5.0).delivered  # at the limit: still heard
    far = link.fate(1, 5.01)
    assert (far.delivered, far.copies, far.reason) == (False, 0, "out-of-range")


def test_out_of_range_consumes_draws_like_any_message() -> None:
    spec = LinkSpec(model="gilbert-elliott", p=0.1, r=0.3, h=0.2, k=0.95, range=10.0)
    near = fates(spec, 1_000)
    link = Link(spec, 7, "r1", "r2", "pose", DT)
    mixed = [link.fate(seq, 20.0 if seq % 3 == 0 else 0.0) for seq in range(1_000)]
    assert all(m == n for seq, (m, n) in enumerate(zip(mixed, near, strict=True)) if seq % 3)
    assert all(m.reason == "out-of-range" for m in mixed[::3])


def test_settings_do_not_shift_other_decisions() -> None:
    plain = fates(LinkSpec(model="bernoulli", loss=0.3), 5_000)
    busy = fates(LinkSpec(model="bernoulli", loss=0.3, delay=0.1, jitter=0.2, duplicate=0.5), 5_000)
    assert [f.delivered for f in plain] == [f.delivered for f in busy]


def test_same_link_same_fates_and_different_links_differ() -> None:
    spec = LinkSpec(model="gilbert-elliott", p=0.1, r=0.3, h=0.2, k=0.9, jitter=0.2, duplicate=0.1)
    reference = fates(spec, 2_000)
    assert fates(spec, 2_000) == reference
    assert fates(spec, 2_000, seed=8) != reference
    assert fates(spec, 2_000, sender="r3") != reference
    assert fates(spec, 2_000, receiver="r3") != reference
    assert fates(spec, 2_000, topic="obstacle") != reference
    # The two directions of one pair are distinct links.
    assert fates(spec, 2_000, sender="r2", receiver="r1") != reference


def test_fates_do_not_depend_on_python_hash_seed() -> None:
    code = (
        "from comms.loss import LinkSpec, Link\n"
        "l = Link(LinkSpec(loss=0.5, jitter=0.3), 11, 'alpha', 'beta', 'pose', 0.1)\n"
        "print([(f.delivered, f.delay_ticks) for f in (l.fate(s, 0.0) for s in range(64))])\n"
    )
    outputs = {
        subprocess.run(
            [sys.executable, "-c", code],
            env=os.environ | {"PYTHONHASHSEED": hash_seed},
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for hash_seed in ("1", "2")
    }
    assert len(outputs) == 1


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"model": "gilbert"}, "model"),
        ({"jitter_dist": "laplace"}, "jitter_dist"),
        ({"loss": 1.5}, "loss"),
        ({"loss": -0.1}, "loss"),
        ({"p": math.nan}, "p"),
        ({"r": 2.0}, "r"),
        ({"h": -1.0}, "h"),
        ({"k": 1.01}, "k"),
        ({"duplicate": 1.1}, "duplicate"),
        ({"delay": -0.01}, "delay"),
        ({"delay": math.inf}, "delay"),
        ({"jitter": -1.0}, "jitter"),
        ({"range": -1.0}, "range"),
        ({"loss": "0.1"}, "loss"),
    ],
)
def test_validation_names_the_field(kwargs: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=rf"LinkSpec\.{name}\b"):
        LinkSpec(**kwargs)  # type: ignore[arg-type]


def test_link_rejects_bad_dt_and_seed() -> None:
    with pytest.raises(ValueError, match="dt"):
        Link(LinkSpec(), 1, "a", "b", "pose", 0.0)
    with pytest.raises(ValueError, match="run_seed"):
        Link(LinkSpec(), -1, "a", "b", "pose", DT)


def test_ledger_totals() -> None:
    ledger = Ledger()
    ledger.record("r1", "pose", 0, Fate(True, 0, 1, "delivered"))
    ledger.record("r1", "pose", 1, Fate(True, 2, 2, "delivered"))
    ledger.record("r1", "pose", 3, Fate(False, 0, 0, "dropped"))
    ledger.record("r1", "pose", 4, Fate(False, 0, 0, "out-of-range"))
    ledger.record("r3", "obstacle", 0, Fate(False, 0, 0, "dropped"))
    totals = json.loads(json.dumps(ledger.totals()))
    assert totals["r1"]["pose"] == {
        "received": 4,
        "delivered": 2,
        "dropped": 1,
        "out_of_range": 1,
        "late": 1,
        "duplicates": 1,
        "last_seq": 4,
        "loss_rate": 0.5,
    }
    assert totals["r3"]["obstacle"]["loss_rate"] == 1.0


def test_ledger_matches_link_statistics() -> None:
    ledger = Ledger()
    spec = LinkSpec(loss=0.25, delay=0.05, duplicate=0.1)
    for seq, fate in enumerate(fates(spec, 10_000)):
        ledger.record("r1", "pose", seq, fate)
    counts = ledger.totals()["r1"]["pose"]
    assert counts["received"] == 10_000
    assert counts["delivered"] + counts["dropped"] == 10_000
    assert counts["late"] == counts["delivered"]  # 0.05 s rounds up to one tick
    assert abs(counts["loss_rate"] - 0.25) < 0.02


def test_delay_queue_orders_by_tick_then_insertion() -> None:
    def run() -> list[list[str]]:
        q = DelayQueue()
        for tick, item in [(3, "a"), (1, "b"), (3, "c"), (2, "d"), (1, "e"), (5, "f")]:
            q.push(tick, item)
        return [q.pop_due(t) for t in range(6)]

    assert run() == [[], ["b", "e"], ["d"], ["a", "c"], [], ["f"]]
    assert run() == run()


def test_delay_queue_late_pop_releases_everything_due_in_order() -> None:
    q = DelayQueue()
    for tick, item in [(4, {"id": 1}), (2, {"id": 2}), (4, {"id": 3}), (9, {"id": 4})]:
        q.push(tick, item)  # dicts do not compare: ties must never compare items
    assert [x["id"] for x in q.pop_due(8)] == [2, 1, 3]
    assert len(q) == 1
    assert q.pop_due(8) == []


@pytest.mark.parametrize(
    ("spec", "lossless"),
    [
        (LinkSpec(), True),
        (LinkSpec(model="bernoulli", loss=0.0, range=3.0), True),
        (LinkSpec(model="bernoulli", loss=0.0, delay=0.1), False),
        (LinkSpec(model="bernoulli", loss=0.0, duplicate=0.1), False),
        (LinkSpec(model="gilbert-elliott", p=0.2, r=0.3, h=0.5), False),
    ],
)
def test_a_link_that_never_loses_decides_without_drawing_what_drawing_decides(
    spec: LinkSpec, lossless: bool
) -> None:
    fast = Link(spec, 7, "a", "b", "pose", 0.1)
    slow = Link(spec, 7, "a", "b", "pose", 0.1)
    slow._lossless = False  # the general path: draws, then decides
    distances = [0.5 * (i % 9) for i in range(3000)]  # in and out of a 3 m range
    assert [fast.fate(i, d) for i, d in enumerate(distances)] == [
        slow.fate(i, d) for i, d in enumerate(distances)
    ]
    assert fast._lossless == lossless
    assert (fast._move == []) == lossless  # a lossless link never drew its uniforms
