"""Telemetry costs nothing without a viewer: an agent builds and publishes it only while someone
subscribes (its publisher's Zenoh matching status), and a viewer that subscribes mid-run gets it
from then on, every tick. Its payload is typed (``comms.schema.TelemetryData``) and checked."""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import pytest
import zenoh
from harness import ManualRun, TruthLog

from agents.config import from_config
from agents.inbox import Inbox
from agents.receiver import Receiver
from agents.runtime import AgentOptions, AgentRuntime
from comms import messages
from comms.keys import Keys
from comms.schema import AgentSetup, KnownMap, TelemetryData
from world.scenario import agent_config, load_scenario
from world.sim import CommandIn, Sim


class _Status:
    def __init__(self) -> None:
        self.matching = False


class _Pub:
    """A stand-in for a Zenoh publisher: records what is put, with a settable matching status."""

    def __init__(self) -> None:
        self.matching_status = _Status()
        self.puts: list[bytes] = []
        self.put_event = threading.Event()

    def put(self, payload: bytes) -> None:
        self.puts.append(payload)
        self.put_event.set()


def test_telemetry_is_built_only_while_someone_subscribes() -> None:
    scenario = load_scenario("t3")
    sim = Sim(scenario)
    known = KnownMap.from_wire(sim.geometry.known())
    config = from_config(AgentSetup.from_wire(agent_config(scenario, "a")), known)
    rt = AgentRuntime(AgentOptions(run="rtele", id="a", connect="tcp/127.0.0.1:1"))
    inbox = Inbox("a", config.peers)
    cmd, tele = _Pub(), _Pub()
    net = {"pose": _Pub(), "obstacle": _Pub()}
    args = (config, inbox, Receiver(config), cmd, net, tele, lambda final: None, 10)
    worker = threading.Thread(target=rt._steps, args=args)  # type: ignore[arg-type]
    worker.start()
    try:
        for k in range(8):
            tele.matching_status.matching = k >= 5  # a viewer subscribes before tick 5's Sense
            cmd.put_event.clear()
            rt._sense.put(messages.decode(sim.sense_all({"a": -1, "b": -1})[0], messages.Sense))
            assert cmd.put_event.wait(10.0), f"no command for tick {k}"
            sim.step({a: CommandIn(0.0, 0.0, (), False) for a in sim.agents})
    finally:
        rt._done.set()
        worker.join(10.0)
    assert not worker.is_alive()
    assert len(cmd.puts) == 8
    heard = [messages.decode(p, messages.Telemetry) for p in tele.puts]
    assert [m.tick for m in heard] == [5, 6, 7]  # none before anyone listened, then every tick
    for m in heard:  # what the agent builds passes the viewer's check
        data = TelemetryData.from_wire(m.data)
        assert data.peers.keys() <= {"b"} and data.links.keys() <= {"b/pose", "b/obstacle"}
        assert len(data.depth) == 4 * len(config.angles) and data.subgoal is not None


def test_telemetry_data_is_checked_strictly() -> None:
    good = TelemetryData(
        est=(1.0, 2.0, 0.5), cmd=(0.1, 0.0), V=3.0, done=False, peers={"b": (4.0, 5.0)}, sent=7,
        links={"b/pose": (7, 7, 0, 0, 0, 0)}, rejected={}, depth=b"\0" * 8,
    ).to_wire()  # fmt: skip
    assert "held" not in good and "forces" not in good  # none: left out on the wire
    assert TelemetryData.from_wire(good).sent == 7
    for bad, reason, field in [
        ({**good, "V": "high"}, "bad-type", "V"),
        ({**good, "est": [1.0, float("nan"), 0.0]}, "non-finite", "est"),
        ({**good, "ledger": {}}, "extra-field", "ledger"),
        ({k: v for k, v in good.items() if k != "links"}, "missing-field", "links"),
    ]:
        with pytest.raises(messages.DecodeError) as e:
            TelemetryData.from_wire(bad)
        assert e.value.reason == reason and field in str(e.value)


def test_a_viewer_subscribing_mid_run_gets_every_tick_from_then_on(tmp_path: Path) -> None:
    run = ManualRun(tmp_path, world_args=["--speed", "4", "--duration", "6"])
    truth = TruthLog(run.run, run.endpoint)
    heard: queue.SimpleQueue[tuple[str, int]] = queue.SimpleQueue()

    def on(sample: zenoh.Sample) -> None:
        m = messages.decode(sample.payload.to_bytes(), messages.Telemetry)
        heard.put((m.agent, m.tick))

    try:
        run.wait_sim(2.0)
        at = max(truth.poses)  # the newest tick the world has stepped
        sub = truth._z.declare_subscriber(Keys(run.run).all_telemetry, on)
        result = run.finish()
        time.sleep(0.5)  # the last ticks' telemetry races the world's end
        sub.undeclare()
    finally:
        truth.close()
        run.close()
    assert result["completed"] is True
    got: dict[str, list[int]] = {}
    while not heard.empty():
        a, k = heard.get()
        got.setdefault(a, []).append(k)
    last = result["ticks"] - 1
    for a in ("a", "b"):
        ticks = sorted(got.get(a, []))
        assert ticks, f"agent {a}: no telemetry after the subscription"
        assert ticks == list(range(ticks[0], last + 1)), f"agent {a}: ticks missing after the first"
        assert ticks[0] <= at + 20, f"agent {a}: telemetry only from tick {ticks[0]}, subscribed at {at}"
