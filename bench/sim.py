"""Simulator benchmark (DESIGN §6, §8): (b) laser ray casting alone, full 360-beam scans per second.

Scenes: the default museum's static segments (`shared.museum.static_segments`) and a generated
30 x 30 m hall of ~400 segments, each with 50 visitors (circles) standing in free space and the
robot at random free poses. The grid-accelerated caster (what `sim.sensors.Laser` uses) is timed
against the brute-force kernel, measured in the same run, and the once-per-scan prefilter too.
JIT compilation is warmed up first; each figure is the median of repeated timed runs.
Part (a): the whole simulator (the sim node: pymunk world, 50 visitors of mixed behaviour, both
lasers, sonar, infrared, bumpers, encoders, ground truth, every message encoded onto an in-memory
bus) in simulated time: simulated seconds per wall second, median of repeated runs; the same world
stepped without sensors or bus is measured beside it, so the sensors' share shows.
Last line of stdout: one JSON object with exactly the issue's keys; the details go to stderr.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from shared.robot import DEFAULT_ROBOT  # noqa: E402
from sim import kernels  # noqa: E402
from sim.sensors import LASER_MASK, PERSON, STOOL, WALL, Laser, SegmentGrid  # noqa: E402

N_VISITORS = 50
N_POSES = 200
REPEATS = 7
SEED = 1999

Bounds = tuple[float, float, float, float]          # x_min, y_min, x_max, y_max
Clearance = Callable[[np.ndarray], np.ndarray]      # points (N, 2) -> distance to the nearest solid (N,)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _free_points(rng: np.random.Generator, n: int, bounds: Bounds, clearance: Clearance,
                 min_clear: float) -> np.ndarray:
    """n random points inside bounds at least min_clear from every static solid."""
    x0, y0, x1, y1 = bounds
    out: list[np.ndarray] = []
    while sum(len(o) for o in out) < n:
        pts = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)])
        out.append(pts[clearance(pts) >= min_clear])
    return np.vstack(out)[:n]


def _people_and_poses(rng: np.random.Generator, bounds: Bounds,
                      clearance: Clearance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """50 visitor circles and N_POSES robot poses, all in free space and not overlapping each other."""
    centres = _free_points(rng, N_VISITORS, bounds, clearance, 0.3)
    circles = np.column_stack([centres, rng.uniform(0.2, 0.3, N_VISITORS)])
    circ_cls = np.full(N_VISITORS, PERSON, dtype=np.int32)

    def clear_of_all(pts: np.ndarray) -> np.ndarray:
        d_people = np.hypot(pts[:, None, 0] - circles[None, :, 0], pts[:, None, 1] - circles[None, :, 1])
        return np.minimum(clearance(pts), (d_people - circles[None, :, 2]).min(axis=1))

    xy = _free_points(rng, N_POSES, bounds, clear_of_all, DEFAULT_ROBOT.radius)
    poses = np.column_stack([xy, rng.uniform(-math.pi, math.pi, N_POSES)])
    return circles, circ_cls, poses


def museum_scene(rng: np.random.Generator) -> dict:
    """The default museum's static segments, its stools, 50 visitors and random free robot poses."""
    from shared.museum import load_default_museum, solid_clearance, static_segments

    m = load_default_museum()
    segs, seg_cls = static_segments(m)
    circles, circ_cls, poses = _people_and_poses(rng, m.bounds, lambda p: solid_clearance(m, p))
    stools = np.array([[*s.position, s.radius] for s in m.stools], dtype=np.float64).reshape(-1, 3)
    circles = np.vstack([circles, stools])
    circ_cls = np.concatenate([circ_cls, np.full(len(stools), STOOL, dtype=np.int32)])
    return dict(name=f"museum {m.name}", segs=segs, seg_cls=seg_cls, circles=circles, circ_cls=circ_cls,
                poses=poses)


def generated_scene(rng: np.random.Generator, n_boxes: int = 99, size: float = 30.0) -> dict:
    """A 30 x 30 m hall: 4 outer walls and n_boxes rectangular exhibits, 4 + 4 * n_boxes segments."""
    segs = [(0, 0, size, 0), (size, 0, size, size), (size, size, 0, size), (0, size, 0, 0)]
    for _ in range(n_boxes):
        cx, cy = rng.uniform(1.5, size - 1.5, 2)
        w, h = rng.uniform(0.3, 2.0, 2)
        x0, y0, x1, y1 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
        segs += [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
    segs = np.array(segs, dtype=np.float64)
    seg_cls = np.full(len(segs), WALL, dtype=np.int32)

    def clearance(pts: np.ndarray) -> np.ndarray:
        # Distance to the nearest segment (inside a box counts as clear: fine for a benchmark).
        a, b = segs[None, :, :2], segs[None, :, 2:]
        p = pts[:, None, :]
        e = b - a
        u = np.clip(((p - a) * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
        return np.linalg.norm(p - (a + u[..., None] * e), axis=-1).min(axis=1)

    circles, circ_cls, poses = _people_and_poses(rng, (0.0, 0.0, size, size), clearance)
    return dict(name=f"generated {len(segs)} segments", segs=segs, seg_cls=seg_cls, circles=circles,
                circ_cls=circ_cls, poses=poses)


def _scans_per_s(scan: Callable[[float, float, np.ndarray], object], poses: np.ndarray, angles: np.ndarray,
                 n: int) -> float:
    """Median over REPEATS timed runs of n scans (cycling through the poses) of scans per second."""
    world = [p[2] + angles for p in poses]
    for i in range(min(n, len(poses))):   # warm up: JIT compilation and caches
        scan(poses[i, 0], poses[i, 1], world[i])
    rates = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for i in range(n):
            k = i % len(poses)
            scan(poses[k, 0], poses[k, 1], world[k])
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def bench_scene(scene: dict) -> dict:
    """Scans per second of the grid, prefilter and brute-force casters, and of Laser.scan with noise."""
    spec = DEFAULT_ROBOT.laser
    angles = spec.angles()
    segs, seg_cls, circles, circ_cls = scene["segs"], scene["seg_cls"], scene["circles"], scene["circ_cls"]
    grid = SegmentGrid.build(segs, seg_cls)
    r = spec.max_range

    def grid_scan(x, y, a):
        return grid.cast(x, y, a, r, circles, circ_cls, LASER_MASK)

    def culled_scan(x, y, a):
        return kernels.cast_rays_culled(x, y, a, r, segs, seg_cls, circles, circ_cls, LASER_MASK)

    def brute_scan(x, y, a):
        return kernels.cast_rays(x, y, a, r, segs, seg_cls, circles, circ_cls, LASER_MASK)

    laser = Laser(spec)
    rng = np.random.default_rng(SEED)

    def full_scan(x, y, a):
        return laser.scan((x, y, a[0] - angles[0]), segs, seg_cls, circles, circ_cls, rng)

    poses = scene["poses"]
    out = {}
    for name, fn, n in (("grid", grid_scan, 2000), ("culled", culled_scan, 500), ("brute", brute_scan, 300),
                        ("laser_scan", full_scan, 2000)):
        out[name] = _scans_per_s(fn, poses, angles, n)
        log(f"  {scene['name']}: {name:10s} {out[name]:9.0f} scans/s")
    return out


def bench_laser_scans_per_s() -> dict:
    """Part (b): laser ray casting alone, full 360-beam scans per second, grid vs brute force."""
    rng = np.random.default_rng(SEED)
    scenes = {"museum": museum_scene(rng), "gen400": generated_scene(rng)}
    res = {}
    for key, scene in scenes.items():
        log(f"(b) laser ray casting, {scene['name']}, {len(scene['circles'])} circles, "
            f"{len(scene['poses'])} poses, median of {REPEATS} runs")
        res[key] = bench_scene(scene)
    m, g = res["museum"], res["gen400"]
    return {
        "laser_scans_per_s": round(m["grid"], 1),
        "laser_scans_per_s_brute": round(m["brute"], 1),
        "laser_grid_speedup": round(m["grid"] / m["brute"], 2),
        "laser_scans_per_s_culled": round(m["culled"], 1),
        "laser_scan_with_noise_per_s": round(m["laser_scan"], 1),
        "museum_segments": int(len(scenes["museum"]["segs"])),
        "laser_scans_per_s_400seg": round(g["grid"], 1),
        "laser_scans_per_s_400seg_brute": round(g["brute"], 1),
        "laser_grid_speedup_400seg": round(g["grid"] / g["brute"], 2),
        "laser_scans_per_s_400seg_culled": round(g["culled"], 1),
    }


def bench_realtime_factor(sim_seconds: float = 60.0, repeats: int = 5) -> dict:
    """Part (a): simulated seconds per wall second of the sim node with 50 visitors and all sensors."""
    import asyncio

    from compose.lockstep import Lockstep
    from shared.bus import InMemoryBus
    from shared.clock import SimClock
    from sim.node import SimNode, SimSettings

    mix = {"wander": 0.6, "follow": 0.1, "crowd": 0.1, "block": 0.1, "herd": 0.1}

    async def run(seed: int, seconds: float) -> tuple[float, float]:
        clock = SimClock()
        bus = InMemoryBus(clock=clock, maxlen=200)
        node = SimNode(bus, clock, SimSettings(seed=seed, visitors=N_VISITORS, mix=mix))
        node.world.set_motor(0.4, 0.1)     # the robot circles, so sensors see a changing scene
        ls = Lockstep([node], bus, clock)
        await ls.start()
        t0 = time.perf_counter()
        await ls.run_for(seconds)
        full = seconds / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        n = int(seconds / node.world.dt)
        for _ in range(n):
            node.world.step()
        physics = seconds / (time.perf_counter() - t0)
        return full, physics

    asyncio.run(run(0, 5.0))    # warm-up: JIT kernels, flow fields
    fulls, phys = [], []
    for r in range(repeats):
        f, p = asyncio.run(run(r + 1, sim_seconds))
        fulls.append(f)
        phys.append(p)
        log(f"(a) run {r + 1}/{repeats}: whole simulator {f:6.1f}x real time, physics alone {p:6.1f}x")
    return {"sim_realtime_factor_50_visitors": round(statistics.median(fulls), 1),
            "physics_only_realtime_factor_50_visitors": round(statistics.median(phys), 1)}


def main() -> None:
    a = bench_realtime_factor()
    b = bench_laser_scans_per_s()
    log("details: " + json.dumps({**a, **b}))
    print(json.dumps({"sim_realtime_factor_50_visitors": a["sim_realtime_factor_50_visitors"],
                      "laser_scans_per_s": b["laser_scans_per_s"]}))


if __name__ == "__main__":
    main()
