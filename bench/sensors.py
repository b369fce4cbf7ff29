"""Depth-camera cost per agent per frame: numpy ray casting vs a pymunk segment-query baseline.

A lab-like map (a 20 x 11 m room whose walls come in 2 m pieces, two partitions and 16 boxes:
100 segments) holds 10 agents (circles). Every agent renders one frame from a random free pose;
the baseline casts the same rays with ``pymunk.Space.segment_query_first``, one query per column,
excluding the agent's own circle by a shape-filter group. Agent-side perception of the rendered
frame is timed too. Run: ``.venv/bin/python bench/sensors.py``.
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time
from collections.abc import Callable

import numpy as np
import pymunk

from agents.perception import PerceptionParams, PerceptionState, perceive
from comms.camera import column_angles, depth_is_axial
from world.camera import CameraSpec, render_depth

ROOM = (20.0, 11.0)  # [m]
AGENT_RADIUS = 0.18  # [m]


def lab_map(rng: np.random.Generator) -> tuple[np.ndarray, list[tuple[float, float, float, float]]]:
    """Segments (100, 4) [m] and the boxes (x0, y0, x1, y1) they came from (free-space checks)."""
    w, h = ROOM
    segs: list[list[float]] = []
    for x0, y0, x1, y1, pieces in ((0, 0, w, 0, 10), (w, 0, w, h, 6), (w, h, 0, h, 10), (0, h, 0, 0, 6)):
        for k in range(pieces):
            a, b = k / pieces, (k + 1) / pieces
            segs.append([x0 + a * (x1 - x0), y0 + a * (y1 - y0), x0 + b * (x1 - x0), y0 + b * (y1 - y0)])
    segs += [[7.0, 0.0, 7.0, 4.0], [7.0, 4.0, 6.8, 4.0], [13.0, 11.0, 13.0, 6.5], [13.0, 6.5, 13.2, 6.5]]
    boxes: list[tuple[float, float, float, float]] = []
    while len(boxes) < 16:
        cx, cy = rng.uniform(1.5, w - 1.5), rng.uniform(1.5, h - 1.5)
        bw, bh = rng.uniform(0.4, 1.2, 2)
        box = (cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2)
        if any(
            not (box[2] < o[0] - 0.8 or box[0] > o[2] + 0.8 or box[3] < o[1] - 0.8 or box[1] > o[3] + 0.8)
            for o in boxes
        ):
            continue
        boxes.append(box)
        x0, y0, x1, y1 = box
        segs += [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]
    return np.array(segs), boxes


def free_poses(rng: np.random.Generator, boxes: list, n: int) -> np.ndarray:
    """(n, 3) poses [m, m, rad] clear of boxes and walls."""
    out = []
    while len(out) < n:
        x, y = rng.uniform(0.5, ROOM[0] - 0.5), rng.uniform(0.5, ROOM[1] - 0.5)
        if all(not (b[0] - 0.3 < x < b[2] + 0.3 and b[1] - 0.3 < y < b[3] + 0.3) for b in boxes):
            out.append((x, y, rng.uniform(-math.pi, math.pi)))
    return np.array(out)


def pymunk_space(segments: np.ndarray, agents: np.ndarray) -> tuple[pymunk.Space, list[pymunk.Body]]:
    space = pymunk.Space()
    for x0, y0, x1, y1 in segments:
        space.add(pymunk.Segment(space.static_body, (x0, y0), (x1, y1), 0.0))
    bodies = []
    for i, (x, y, _) in enumerate(agents):
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = (x, y)
        shape = pymunk.Circle(body, AGENT_RADIUS)
        shape.filter = pymunk.ShapeFilter(group=i + 1)
        space.add(body, shape)
        bodies.append(body)
    return space, bodies


def best_and_median(fn: Callable[[], object], calls: int, repeats: int) -> tuple[float, float]:
    """Per-call wall time [µs]: best and median over repeats of `calls` calls."""
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - t0) / calls * 1e6)
    return min(runs), statistics.median(runs)


Views = list[tuple[tuple[float, float, float], np.ndarray]]  # (pose, other agents' circles (9, 3))


def views_of(scenes: list[np.ndarray]) -> Views:
    """Every agent of every frame: its pose and the circles of the other agents."""
    out = []
    for poses in scenes:
        for i, pose in enumerate(poses):
            others = np.delete(poses[:, :2], i, axis=0)
            out.append((tuple(pose), np.column_stack([others, np.full(len(others), AGENT_RADIUS)])))
    return out


def run_numpy(
    views: Views, spec: CameraSpec, segments: np.ndarray, rng: np.random.Generator | None
) -> list[np.ndarray]:
    return [render_depth(pose, spec, segments, circles, rng) for pose, circles in views]


def run_perceive(views: Views, depths: list[np.ndarray], spec: CameraSpec) -> None:
    local = column_angles(spec.fov_deg, spec.columns)
    axial = depth_is_axial(spec.fov_deg)
    params = PerceptionParams(max_range=spec.max_range, min_range=spec.min_range)
    for (pose, _), depth in zip(views, depths, strict=True):
        perceive(PerceptionState(), depth, local, axial, pose, 0.0, params)


def run_pymunk(scenes: list[np.ndarray], spaces: list[pymunk.Space], spec: CameraSpec) -> np.ndarray:
    """Ranges [m] (frames * agents, columns), inf for no hit, one segment query per column."""
    local = column_angles(spec.fov_deg, spec.columns)
    # Long enough for every ray whose axial depth can be within max_range [m].
    reach = spec.max_range / math.cos(float(np.max(np.abs(local)))) + 0.1
    out = []
    for poses, space in zip(scenes, spaces, strict=True):
        for i, (x, y, th) in enumerate(poses):
            own = pymunk.ShapeFilter(group=i + 1)  # the agent's own circle is in this group
            row = []
            for a in th + local:
                end = (x + reach * math.cos(a), y + reach * math.sin(a))
                hit = space.segment_query_first((x, y), end, 0.0, own)
                row.append(math.inf if hit is None else hit.alpha * reach)
            out.append(row)
    return np.array(out)


def max_disagreement(views: Views, scenes: list, spaces: list, segments: np.ndarray, columns: int) -> float:
    """Largest |noiseless render - pymunk-derived image| over all frames [m]."""
    clean = CameraSpec(columns=columns, noise_coeff=0.0, dropout=0.0)
    ref = run_pymunk(scenes, spaces, clean)
    if depth_is_axial(clean.fov_deg):
        ref = ref * np.cos(column_angles(clean.fov_deg, columns))
    ref = np.where((ref >= clean.min_range) & (ref <= clean.max_range), ref, 0.0)
    got = np.array(run_numpy(views, clean, segments, None))
    return float(np.max(np.abs(got - ref)))


def main(frames: int, repeats: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    segments, boxes = lab_map(rng)
    n_agents = 10
    scenes = [free_poses(rng, boxes, n_agents) for _ in range(frames)]  # one (10, 3) per frame
    spaces = [pymunk_space(segments, poses)[0] for poses in scenes]
    views = views_of(scenes)
    noise = np.random.default_rng(seed + 1)
    calls = frames * n_agents
    print(
        f"map: {len(segments)} segments, {n_agents} agents (circles r={AGENT_RADIUS} m), "
        f"{frames} frames x {repeats} repeats; µs per agent per frame, best / median"
    )
    header = (
        f"{'columns':>7} | {'render_depth':>15} | {'perceive':>13} | {'pymunk query':>17} "
        "| speed-up | max |diff| [m]"
    )
    print(header)
    print("-" * len(header))
    for columns in (57, 160, 640):
        spec = CameraSpec(columns=columns)
        depths = run_numpy(views, spec, segments, noise)
        nb, nm = best_and_median(functools.partial(run_numpy, views, spec, segments, noise), calls, repeats)
        qb, qm = best_and_median(functools.partial(run_perceive, views, depths, spec), calls, repeats)
        pb, pm = best_and_median(functools.partial(run_pymunk, scenes, spaces, spec), calls, repeats)
        diff = max_disagreement(views, scenes, spaces, segments, columns)
        print(
            f"{columns:>7} | {nb:6.0f} / {nm:6.0f} | {qb:5.0f} / {qm:5.0f} | {pb:7.0f} / {pm:7.0f} | "
            f"{pm / nm:7.1f}x | {diff:.1e}"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30, help="frames (10 agents each) per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.frames, args.repeats, args.seed)
