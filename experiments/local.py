"""A whole run in one process, with no network: the world's ``Sim`` and every agent's pure
``pipeline.tick``, stepped in lockstep exactly as the processes do over Zenoh.

The message schedule is the lockstep's: what an agent publishes during tick k is heard by its
peers at tick k+1 (it is under the watermark the world sends with tick k+1), passed through the
same seeded receiver-side links in (sender, sequence) order. So a local run gives the same
trajectory hash as the real processes, which the tests check; it is also the fast way to explore
parameters and to plot trajectories.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from agents import pipeline
from agents.config import AgentConfig, from_config
from agents.receiver import Receiver
from comms import messages
from comms.schema import AgentSetup, KnownMap
from world.lockstep import Intake, run_result
from world.scenario import Scenario, agent_config
from world.sim import Sim


@dataclass
class LocalRun:
    result: dict[str, object]
    trajectories: dict[str, list[tuple[float, float, float]]] = field(
        default_factory=dict
    )  # true, per tick start
    estimates: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    plans: dict[str, list[object]] = field(default_factory=dict)


def run_local(
    scenario: Scenario, on_tick: Callable[[Sim, dict[str, pipeline.Outputs]], None] | None = None
) -> LocalRun:
    sim = Sim(scenario)
    ids = [a.id for a in scenario.agents]
    known = KnownMap.from_wire(sim.geometry.known())  # what the world's config reply carries
    configs: dict[str, AgentConfig] = {
        a: from_config(AgentSetup.from_wire(agent_config(scenario, a)), known) for a in ids
    }
    states = {a: pipeline.initial_state(configs[a]) for a in ids}
    receivers = {a: Receiver(configs[a]) for a in ids}
    intake = Intake(sim)
    outbox: dict[str, tuple[messages.Pose | messages.Obstacle, ...]] = {a: () for a in ids}
    run = LocalRun(result={}, trajectories={a: [] for a in ids}, estimates={a: [] for a in ids})
    n_ticks = round(scenario.duration / sim.dt)
    while sim.tick < n_ticks:
        k = sim.tick
        outs: dict[str, pipeline.Outputs] = {}
        payloads = sim.sense_all(intake.seqs)  # what the world publishes: each agent's encoded Sense
        for i, a in enumerate(ids):
            sense = messages.decode(payloads[i])
            heard = [(p, m.KIND, m) for p in sorted(p for p in ids if p != a) for m in outbox[p]]
            states[a], outs[a] = receivers[a].step(states[a], sense, heard)
        for a in ids:
            outbox[a] = outs[a].net
            reason = intake.accept(a, receivers[a].command(k, states[a], outs[a]), k)
            if reason is not None:  # the world would refuse it too: a bug, not a fault to model
                raise RuntimeError(f"agent {a}'s command for tick {k} refused: {reason}")
            run.estimates[a].append(outs[a].est)
        for a in ids:  # the true pose each estimate is of: the one sensed at the start of the tick
            run.trajectories[a].append(sim.poses[a])
        sim.step(intake.last)
        if on_tick is not None:
            on_tick(sim, outs)
        if all(c.done for c in intake.last.values()):
            break
    for a in ids:  # what each agent process publishes last, just before it exits
        intake.stats(a, receivers[a].stats(sim.tick - 1, states[a], final=True))
    run.result = run_result(sim).to_dict()
    return run
