"""The viewer bridge: painting hand-made messages, the bridge against a stand-in world, and real
runs of `rasteirinho run t3 --save/--web` read back from the recording and seen in Chromium."""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import zenoh
from support import CliRun, cli, rasteirinho

from comms import messages, session
from comms.keys import Keys
from comms.schema import TelemetryData
from viz import chromium, rrd
from viz import scene as sc
from viz.frames import Frame, FrameQueue
from viz.paint import Painter
from viz.sinks import SinkOptions, Sinks
from viz.telemetry import Delivery, ratio_color

KNOWN = {
    "bounds": [0.0, 0.0, 10.0, 5.0],
    "polygons": [[[4.0, 4.0], [6.0, 4.0], [6.0, 5.0], [4.0, 5.0]]],
    "circles": [],
}


def _config(aid: str, goal: list[float], peers: list[str]) -> dict:
    sensor = {"fov_deg": 57.0, "columns": 64, "max_range": 2.7}
    return {"agent": {"id": aid, "goal": goal, "radius": 0.2, "sensor": sensor}, "peers": peers, "dt": 0.1}


CONFIGS = {"a": _config("a", [9.0, 1.0], ["b"]), "b": _config("b", [1.0, 1.0], ["a"])}


def _truth(k: int, collide: bool = False) -> messages.Truth:
    poses: dict[str, tuple[float, ...]] = {"a": (1.0 + 0.1 * k, 1.0, 0.0), "b": (9.0 - 0.1 * k, 1.2, math.pi)}
    return messages.Truth(k, 0.1 * k, poses, {}, (("a", "b"),) if collide else ())


def _telemetry(aid: str, k: int) -> messages.Telemetry:
    x = 1.0 + 0.1 * k if aid == "a" else 9.0 - 0.1 * k
    peer = "b" if aid == "a" else "a"
    data = TelemetryData(
        est=(x + 0.01, 1.0, 0.0),
        cmd=(0.1, 0.0),
        V=10.0 - 0.1 * k,
        done=False,
        held=(5.0, 3.0) if k % 2 else None,
        peers={peer: (5.0, 1.0)},
        forces={"attraction": (1.0, 0.0), "repulsion": (-0.2, 0.1)},
        force=(0.8, 0.1),
        subgoal=(9.0, 1.0),
        depth=messages.pack_f32(np.full(64, 2.0)),
        sent=k,
        links={f"{peer}/pose": (k, k - k // 3, k // 3, 0, 0, 0)},
        rejected={},
    ).to_wire()
    return messages.Telemetry(aid, k, 0.1 * k, data)


def _scene() -> sc.Scene:
    return sc.from_configs([(CONFIGS["a"], KNOWN), (CONFIGS["b"], KNOWN)])


# --------------------------------------------------------------------------- units


def test_frame_queue_drops_the_oldest_and_counts() -> None:
    q = FrameQueue(3)
    for i in range(5):
        q.put(Frame("truth", bytes([i])))
    assert (q.received, q.dropped, len(q)) == (5, 2, 3)
    assert [f.payload for f in q.take(0.0)] == [b"\x02", b"\x03", b"\x04"]
    assert q.take(0.01) == []
    with pytest.raises(ValueError):
        FrameQueue(0)


def test_scene_geometry() -> None:
    s = _scene()
    assert s.agent_ids() == ["a", "b"] and s.agents["a"].goal == (9.0, 1.0)
    assert s.focus(margin=1.0) == (0.0, 0.0, 10.0, 2.0)  # around the goals (1, 1) and (9, 1)
    assert s.agents["a"].color != s.agents["b"].color
    assert not s.map.complete and s.map.strips(False) == []
    # distance to the box [4, 6] x [4, 5]: below it, and off its corner
    d = s.map.distance(np.array([[5.0, 3.0], [7.0, 5.0]]))
    assert d == pytest.approx([1.0, 1.0])
    full = sc.map_from_geometry(
        {
            "bounds": [0, 0, 10, 5],
            "polygons": [{"points": [[0, 0], [1, 0], [1, 1]], "mapped": True, "name": "p"}],
            "circles": [{"center": [5, 2], "radius": 0.5, "mapped": False, "name": "c"}],
        }
    )
    assert full.complete and len(full.strips(True)) == 1 and len(full.strips(False)) == 1
    assert full.distance(np.array([[5.0, 3.0]])) == pytest.approx([0.5])
    c = sc.cones(np.array([[1.0, 2.0, 0.0]]), np.array([90.0]), np.array([2.0]), arc=4)
    assert c.shape == (1, 7, 2)
    assert c[0, 0] == pytest.approx([1.0, 2.0]) and c[0, -1] == pytest.approx([1.0, 2.0])
    assert np.linalg.norm(c[0, 1:-1] - [1.0, 2.0], axis=1) == pytest.approx([2.0] * 5)


def geometry_dict(geometry: object) -> dict:
    """The full-scene geometry contract (proposed ``world.maps.MapGeometry.to_dict``)."""
    from world import maps

    assert isinstance(geometry, maps.MapGeometry)
    polygons = [s for s in geometry.shapes if isinstance(s, maps.Polygon)]
    circles = [s for s in geometry.shapes if isinstance(s, maps.Circle)]
    return {
        "bounds": list(geometry.bounds),
        "polygons": [
            {"points": [list(p) for p in s.points], "mapped": s.mapped, "name": s.name} for s in polygons
        ],
        "circles": [
            {"center": list(s.center), "radius": s.radius, "mapped": s.mapped, "name": s.name}
            for s in circles
        ],
    }


def test_full_scene_draws_unmapped_obstacles_and_movers(tmp_path: Path) -> None:
    from world import maps
    from world.scenario import builtin_text, parse_toml, scenario_from_dict, scenario_to_dict

    extra = '[[obstacles]]\nshape = "box"\ncenter = [6.0, 1.5]\nsize = [0.5, 0.5]\nmapped = false\n'
    extra += '[[movers]]\nid = "p1"\npath = [[1.0, 1.0], [2.0, 1.0]]\nspeed = 0.5\nradius = 0.3\n'
    scenario = scenario_from_dict(parse_toml(builtin_text("t3") + "\n" + extra, "x.toml"), "x.toml")
    scene = sc.from_scene(geometry_dict(maps.build(scenario)), scenario_to_dict(scenario))
    assert scene.map.complete and scene.agent_ids() == [a.id for a in scenario.agents]
    assert len(scene.map.strips(False)) == 1 and scene.mover_radius == {"p1": 0.3}
    rec = rr.RecordingStream("rasteirinho", recording_id="full")
    rec.set_sinks(rr.FileSink(str(tmp_path / "f.rrd")))
    painter = Painter(rec, scene)
    truth = _truth(1)
    poses = {a.id: truth.poses["a" if i == 0 else "b"] for i, a in enumerate(scenario.agents)}
    painter.paint([("truth", messages.encode(messages.Truth(1, 0.1, poses, {"p1": (1.05, 1.0)}, ())))])
    rec.flush()
    rec.disconnect()
    r = rrd.read(tmp_path / "f.rrd")
    assert "world/map/unmapped" in r and "world/map/mapped" in r
    assert r["world/movers"].static["Points2D:radii"] == pytest.approx([0.3])
    assert "events" not in r  # no "unmapped obstacles are not drawn" warning


def test_delivery_ratio_window_and_colours() -> None:
    d = Delivery()
    assert d.add(0.0, 0, 0) is None
    assert d.add(1.0, 10, 5) == pytest.approx(0.5)
    assert d.add(1.0, 20, 20) is None  # a tick already seen
    assert d.add(5.0, 20, 15) == pytest.approx(1.0)  # the window forgets t = 0 and t = 1
    red, green = ratio_color(0.0), ratio_color(1.0)
    assert red[0] == 255 and red[1] == 0 and green[0] == 0 and green[1] == 255
    assert ratio_color(None)[:3] == (128, 128, 128)


def _record(path: Path, frames: list[tuple[str, bytes]], passes: int = 2) -> Painter:
    rec = rr.RecordingStream("rasteirinho", recording_id="unit")
    rec.set_sinks(rr.FileSink(str(path)))
    painter = Painter(rec, _scene())
    step = math.ceil(len(frames) / passes)
    for i in range(0, len(frames), step):
        painter.paint(frames[i : i + step])
    painter.note("done")
    rec.flush()
    rec.disconnect()
    return painter


def test_painter_logs_the_entity_tree(tmp_path: Path) -> None:
    frames: list[tuple[str, bytes]] = []
    for k in range(1, 31):
        frames.append(("truth", messages.encode(_truth(k, collide=k == 20))))
        frames += [("telemetry", messages.encode(_telemetry(a, k))) for a in ("a", "b")]
    frames.append(("truth", b"\x93garbage"))
    painter = _record(tmp_path / "u.rrd", frames, passes=3)
    assert painter.rejected == {"malformed": 1} and painter.missing_ticks == 0
    r = rrd.read(tmp_path / "u.rrd")
    for aid in ("a", "b"):
        for part in ("goal", "trail", "est", "est/heading", "forces", "subgoal", "held", "depth", "links"):
            assert f"world/agents/{aid}/{part}" in r, part
        for metric in ("V", "speed", "distance_to_goal", "clearance"):
            assert len(r[f"metrics/{metric}/{aid}"]) >= 29, metric
        assert f"metrics/messages/{aid}/sent" in r
    assert "world/map/mapped" in r and "world/map/unmapped" not in r
    poses = r["world/agents/poses"]
    assert len(poses) == 30 and list(poses.ticks()) == list(range(1, 31))
    assert poses.sim_time()[-1] == pytest.approx(3.0)
    last = np.array(poses.column("Points2D:positions")[-1])
    assert last == pytest.approx(np.array([[4.0, 1.0], [6.0, 1.2]]), abs=1e-6)
    held = r["world/agents/a/held"].column("Points2D:positions")
    assert [len(h) for h in held[:4]] == [1, 0, 1, 0]  # an empty row when nothing is held
    assert {len(f) for f in r["world/agents/a/forces"].column("Arrows2D:vectors")} == {7}
    assert r["metrics/V/a"].column("Scalars:scalars")[-1] == pytest.approx([7.0])
    assert r["metrics/messages/a/b/dropped"].column("Scalars:scalars")[-1] == pytest.approx([10.0])
    events = r["events"].column("TextLog:text")
    assert any("collision: a - b" in e[0] for e in events) and len(r["world/collisions"]) == 1
    speed = r["metrics/speed/a"].column("Scalars:scalars")
    assert speed[-1] == pytest.approx([1.0])  # 0.1 m per 0.1 s


def test_file_sink_is_moved_into_place_complete(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "x.rrd"
    rec = rr.RecordingStream("rasteirinho", recording_id="atomic")
    sinks = Sinks(rec)
    sinks.open(SinkOptions(save=target))
    rec.set_time("tick", sequence=1)
    rec.log("x", rr.Scalars(1.0))
    partial = list(target.parent.glob(".x.rrd.*.partial"))
    assert len(partial) == 1 and not target.exists()
    assert sinks.finish_file() == target.resolve()
    sinks.close()
    assert target.exists() and not partial[0].exists()
    assert len(rrd.read(target)["x"]) == 1


def test_no_display_viewer_falls_back(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    sinks = Sinks(rr.RecordingStream("rasteirinho", recording_id="nodisplay"))
    sinks.open(SinkOptions(viewer=True))
    assert not sinks.active and "no display" in sinks.notes[0] and "--web" in sinks.notes[0]
    sinks.close()


# --------------------------------------------------------------------------- a stand-in world


class FakeWorld:
    """The world's side of the protocol, by hand: config queryable, liveliness, truth, telemetry."""

    def __init__(self, run: str) -> None:
        self.keys = Keys(run)
        self.endpoint = session.endpoint(session.LOOPBACK, session.free_port())
        self.z = session.open_world_session(self.endpoint)
        self.viewer = threading.Event()
        self.z.declare_queryable(f"{self.keys.prefix}/config/*", self._config)
        self.z.liveliness().declare_subscriber(self.keys.all_alive("viewer"), self._alive, history=True)
        self.token = self.z.liveliness().declare_token(self.keys.alive("world", "main"))

    def _config(self, q: zenoh.Query) -> None:
        aid = Keys.last_chunk(str(q.key_expr))
        if aid in CONFIGS:
            q.reply(self.keys.config(aid), messages.encode(messages.Config(agent=CONFIGS[aid], map=KNOWN)))

    def _alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.viewer.set()

    def play(self, ticks: int) -> None:
        for k in range(ticks):
            for a in ("a", "b"):
                self.z.put(self.keys.telemetry(a), messages.encode(_telemetry(a, k)))
            self.z.put(self.keys.truth, messages.encode(_truth(k + 1)))
            time.sleep(0.002)

    def close(self) -> None:
        if not self.z.is_closed():
            self.z.close()


@pytest.mark.parametrize("ending", ["done", "world-vanishes"])
def test_bridge_against_a_stand_in_world(tmp_path: Path, ending: str) -> None:
    world = FakeWorld("fake1")
    save = tmp_path / "b.rrd"
    cmd = [
        sys.executable,
        "-m",
        "viz.bridge",
        "--run",
        "fake1",
        "--connect",
        world.endpoint,
        "--save",
        str(save),
    ]
    bridge = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert world.viewer.wait(20), "the bridge never declared its liveliness token"
        world.play(100)
        if ending == "done":  # and the world exits at once, as a real one does after a short run
            world.z.put(world.keys.state, messages.encode(messages.RunState(phase="done", tick=100)))
            world.close()
        else:
            world.token.undeclare()
        _, err = bridge.communicate(timeout=20)
    finally:
        if bridge.poll() is None:
            bridge.kill()
        world.close()
    assert bridge.returncode == (0 if ending == "done" else 1), err
    assert b"0 dropped" in err and b"0 ticks missing" in err, err
    r = rrd.read(save)
    assert len(r["world/agents/poses"]) == 100 and len(r["metrics/V/b"]) == 100
    assert r["world/agents/poses"].static["Points2D:labels"] == ["a", "b"]  # the world's order
    assert not list(tmp_path.glob("*.partial"))


def test_bridge_without_a_world_gives_up(tmp_path: Path) -> None:
    endpoint = session.endpoint(session.LOOPBACK, session.free_port())  # nobody listens there
    cmd = [sys.executable, "-m", "viz.bridge", "--run", "nobody", "--connect", endpoint]
    cmd += ["--join-timeout", "1", "--save", str(tmp_path / "x.rrd")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
    assert p.returncode == 1 and "cannot connect to the world" in p.stderr, p.stderr
    assert not list(tmp_path.glob("*.partial")) and not (tmp_path / "x.rrd").exists()  # nothing to keep


# --------------------------------------------------------------------------- real runs


@pytest.fixture(scope="module")
def t3_base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("viz-t3")


@pytest.fixture(scope="module")
def t3_runs(t3_base: Path) -> dict[str, CliRun]:
    """t3 three ways, full length at --speed max: plain, --save, --web."""
    save = t3_base / "save" / "t3.rrd"
    runs = {
        "plain": rasteirinho("run", "t3", "--quiet", out=t3_base / "plain"),
        "save": rasteirinho("run", "t3", "--quiet", "--save", str(save), out=t3_base / "save"),
        "web": rasteirinho("run", "t3", "--quiet", "--web", out=t3_base / "web"),
    }
    for name, r in runs.items():
        assert r.status == 0 and r.result is not None, f"{name}: {r.stderr}"
    return runs


def test_t3_recording_holds_the_run(t3_runs: dict[str, CliRun], t3_base: Path) -> None:
    result = t3_runs["save"].result
    assert result is not None
    path = t3_base / "save" / "t3.rrd"
    r = rrd.read(path)
    assert r.application_id == "rasteirinho" and r.recording_id == result["run"] and r.blueprints == 1
    for aid in result["agents"]:
        for entity in (f"world/agents/{aid}/trail", f"world/agents/{aid}/forces", f"metrics/V/{aid}"):
            assert len(r[entity]) > 0, entity
    poses = r["world/agents/poses"]
    assert poses.static["Points2D:labels"] == list(result["agents"])
    assert len(poses) == result["ticks"]
    t = poses.sim_time()
    assert t[0] == pytest.approx(result["config"]["world"]["dt"]) and t[-1] == pytest.approx(
        result["sim_time"]
    )
    assert r["metrics/V/a"].sim_time()[-1] >= result["sim_time"] - 2 * result["config"]["world"]["dt"]
    last = poses.column("Points2D:positions")[-1]
    for i, (aid, m) in enumerate(result["agents"].items()):
        assert last[i] == pytest.approx(m["final_pose"][:2], abs=1e-5), aid  # float32 in the recording
    log = (path.parent / "viz.log").read_text()
    assert "0 dropped" in log and "0 ticks missing" in log, log


def test_viewing_never_changes_the_trajectory(t3_runs: dict[str, CliRun]) -> None:
    hashes = {name: r.result["trajectory_sha256"] for name, r in t3_runs.items() if r.result}
    assert len(set(hashes.values())) == 1, hashes


def test_view_serves_a_saved_recording(t3_runs: dict[str, CliRun], t3_base: Path) -> None:
    from viz.view import check_recording, focus_of

    path = t3_base / "save" / "t3.rrd"
    assert check_recording(path) is None
    assert "not a Rerun recording" in (check_recording(t3_base / "save" / "result.json") or "")
    assert "no such file" in (check_recording(t3_base / "nope.rrd") or "")
    x0, y0, x1, y1 = focus_of(rrd.read(path)) or (0, 0, 0, 0)
    assert x0 < 3.3 < 9.0 < x1 and y0 < 2.7 < 3.0 < y1  # t3's starts and goals
    code = f"import sys; from viz.view import view; sys.exit(view({str(path)!r}, web=True))"
    p = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert p.stdout is not None and p.stderr is not None
        line = p.stdout.readline()
        assert line.startswith("viewer-url http://127.0.0.1:"), (line, p.stderr.read() if p.poll() else "")
        page = urllib.request.urlopen(line.split()[1], timeout=10).read().decode()
        assert "<title>Rerun Viewer</title>" in page
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=15) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


URL = re.compile(r"http://127\.0\.0\.1:\d+/\?url=\S+")


def _viewer_url(files: list[Path], proc: subprocess.Popen[bytes], timeout: float) -> str | None:
    """The web viewer's URL, from the bridge's ``viewer-url`` line wherever it went: the run's
    viz.log, or the command's own output if the launcher passes it on."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        for f in files:
            m = URL.search(f.read_text(errors="replace")) if f.exists() else None
            if m:
                return m.group(0)
        time.sleep(0.2)
    return None


@pytest.mark.skipif(chromium.find_chromium() is None, reason="no chromium (apt-get install -y chromium)")
def test_web_viewer_loads_in_headless_chromium(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = cli("run", "t3", "--quiet", "--web", "--speed", "1")
    cmd += ["--duration", "60", "--out", str(out)]
    said = tmp_path / "cli.out"
    with open(said, "wb") as sink:
        p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=sink, stderr=subprocess.STDOUT)
    try:
        url = _viewer_url([said], p, 30.0)  # the command itself prints it
        assert url is not None and url.startswith("http://127.0.0.1:"), "the bridge printed no viewer URL"
        shot = tmp_path / "viewer.png"
        t0 = time.monotonic()
        state = chromium.snapshot(url, shot, timeout=40.0, settle=4.0)
        print(f"chromium: viewer running after {time.monotonic() - t0:.1f} s: {state}")
        assert state.viewer_running, state
        assert shot.stat().st_size > 50_000  # a rendered viewer, not a blank or loading page
        if p.poll() is None:  # the usual case: stop the run from the keyboard, as a user would
            p.send_signal(signal.SIGINT)
            assert p.wait(timeout=15) == 130
        else:  # a heavily loaded machine: the browser took longer than the whole run
            assert p.returncode == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_sweep_saves_one_recording_per_run(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    cmd = cli("sweep", "t3", "--set", "comms.pose.loss=0,0.5")
    cmd += [
        "--set",
        "duration=5",
        "--seeds",
        "1",
        "--jobs",
        "2",
        "--out",
        str(out),
        "--quiet",
        "--save-recordings",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    recordings = sorted(out.glob("runs/*/run.rrd"))
    assert len(recordings) == 2
    for path in recordings:
        rec = rrd.read(path)
        assert "world/agents/poses" in rec
        assert rec["world/agents/poses"].sim_time().max() == pytest.approx(5.0)
