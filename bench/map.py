"""Map benchmark (§3.2): cost of integrating one scan, and accuracy of the learned sonar map.

(a) Milliseconds per laser scan integrated (the numba beam walker of `kernels.laser_evidence` plus the
    odds update), against a numpy baseline that samples points along every beam, measured in the same
    run on the same scans; and per sonar scan integrated through the interpretation network (batched
    over every cell within the perceptual range), against evaluating it cell by cell. Scans come from
    the simulator at random free poses in the default museum with 20 visitors. Each figure is the
    median over all scans of the median of REPEATS timed passes; JIT compilation is warmed up first.
(b) On the held-out museum (`carnegie`; the shipped network was trained on `bonn` only): the robot is
    placed at N_POSES random free poses (pose known, as §3.2.1 assumes), and its simulated sonar scans
    build one map with the network and one with the hand-made model, both from P = 0.5 (Table 3). The
    truth of what is sensible: the cells the sonar could perceive (line of sight within the perceptual
    range against walls, exhibits, glass and stools, traced with 720 rays per pose), labelled occupied
    when they lie on such a solid. The accuracy is the fraction of those observed cells that a map
    classifies correctly (P > 0.5 occupied, P < 0.5 free; P = 0.5 counts as wrong).
Last line of stdout: one JSON object.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from compose.commands.train_sensor_net import circle_cells, random_free_points, sensible_truth  # noqa: E402
from services.map import kernels  # noqa: E402
from services.map.core import LaserMapper, OccupancyGrid, RingMapper, logit  # noqa: E402
from services.map.interpretation import InterpretationNetwork, hand_model, weights_path  # noqa: E402
from services.map.node import MapSettings  # noqa: E402
from shared.museum import cad_map, load_museum, museum_path, static_segments  # noqa: E402
from shared.robot import DEFAULT_ROBOT  # noqa: E402
from sim.sensors import SONAR_MASK, Laser, Sonar, cast_rays  # noqa: E402
from sim.world import World  # noqa: E402

SEED = 1999
N_SCANS = 200
N_BASELINE = 20
REPEATS = 5
N_POSES = 400
RES = 0.15
HIDDEN_MARGIN = MapSettings().hidden_margin     # as the map service runs the ring models


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _median_per_scan(fn, scans, repeats: int) -> float:
    """Median over scans of the median of `repeats` timings of fn(scan), in ms."""
    per = []
    for s in scans:
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn(s)
            ts.append((time.perf_counter() - t0) * 1000.0)
        per.append(statistics.median(ts))
    return statistics.median(per)


def simulated_scans(museum_name: str, n: int, rng: np.random.Generator, visitors: int = 20):
    """(pose, laser ranges (360,), sonar ranges (24,)) at random free poses among visitors."""
    museum = load_museum(museum_path(museum_name))
    world = World(museum, seed=int(rng.integers(2 ** 31)), visitors=visitors)
    segs, seg_cls = static_segments(museum)
    laser = Laser(DEFAULT_ROBOT.laser)
    sonar = Sonar(DEFAULT_ROBOT.sonar, DEFAULT_ROBOT.radius)
    out = []
    for x, y in random_free_points(museum, rng, n):
        pose = (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
        world.kidnap(*pose)
        circles, circ_cls, _ = world.geometry()
        lr = laser.add_noise(laser.true_ranges(pose, segs, seg_cls, circles, circ_cls), rng)
        sr = sonar.scan(pose, segs, seg_cls, circles, circ_cls, rng)
        out.append((pose, lr, sr))
    return museum, out


# --------------------------------------------------------------------------------------------------
# Baselines
# --------------------------------------------------------------------------------------------------

def numpy_laser_update(grid: OccupancyGrid, pose, ranges, angle_min, angle_inc, range_max, p_occ=0.9,
                       p_free=0.3) -> None:
    """The same laser update without numba: points every res/4 along each beam, cells deduplicated
    (occupied wins), then the clamped log-odds update."""
    g = grid.grid
    x, y, th = pose
    a = th + angle_min + angle_inc * np.arange(len(ranges))
    d = np.minimum(ranges, range_max)
    step = g.resolution / 4.0
    n = np.ceil(d / step).astype(np.int64) + 1
    beam = np.repeat(np.arange(len(ranges)), n)
    start = np.cumsum(n) - n
    t = (np.arange(n.sum()) - np.repeat(start, n)) * step
    t = np.minimum(t, np.repeat(d, n))
    px, py = x + t * np.cos(a[beam]), y + t * np.sin(a[beam])
    ix, iy = g.world_to_cell(px, py)
    end = t >= np.repeat(d, n) - 1e-12
    occ = end & (np.repeat(ranges, n) < range_max)
    ok = (ix >= 0) & (ix < g.nx) & (iy >= 0) & (iy < g.ny)
    flat = iy[ok] * g.nx + ix[ok]
    kind = np.where(occ[ok], 2, 1)
    best = np.zeros(g.nx * g.ny, dtype=np.int8)
    np.maximum.at(best, flat, kind)
    cells = np.flatnonzero(best)
    dl = np.where(best[cells] == 2, logit(p_occ), logit(p_free)).astype(np.float32)
    lo = grid.logodds.reshape(-1)
    lo[cells] = np.clip(lo[cells] + dl, grid.l_min, grid.l_max)


def cellwise_ring_update(mapper: RingMapper, pose, ranges) -> None:
    """The sonar update with the network evaluated one cell at a time (the loop the batch replaces)."""
    iy, ix, dx, dy = mapper.cells_in_range(pose[0], pose[1])
    from services.map.interpretation import encode_cells

    feats, _ = encode_cells(dx, dy, pose[2], ranges, mapper.ring)
    p = np.array([mapper.model.predict(feats[k:k + 1])[0] for k in range(len(feats))])
    mapper.grid.update_cells(iy, ix, p)


# --------------------------------------------------------------------------------------------------
# (a) timing
# --------------------------------------------------------------------------------------------------

def bench_timing(rng: np.random.Generator, sonar_net: InterpretationNetwork) -> dict:
    museum, scans = simulated_scans("bonn", N_SCANS, rng)
    grid = cad_map(museum, RES).grid
    spec = DEFAULT_ROBOT.laser
    a0, inc = float(spec.angles()[0]), math.pi / spec.beams_per_device
    laser = LaserMapper(OccupancyGrid(grid))
    for pose, lr, _ in scans[:5]:     # JIT warm-up
        laser.integrate(pose, lr, a0, inc, spec.min_range, spec.max_range)
    laser_ms = _median_per_scan(lambda s: laser.integrate(s[0], s[1], a0, inc, spec.min_range, spec.max_range),
                                scans, REPEATS)
    base_grid = OccupancyGrid(grid)
    laser_np_ms = _median_per_scan(lambda s: numpy_laser_update(base_grid, s[0], s[1], a0, inc, spec.max_range),
                                   scans[:N_BASELINE], REPEATS)
    log(f"laser: {laser_ms:.3f} ms per scan (numba beam walker) vs {laser_np_ms:.3f} ms numpy baseline "
        f"({laser_np_ms / laser_ms:.1f}x)")
    if weights_path("laser").exists():
        laser_net = RingMapper(OccupancyGrid(grid), InterpretationNetwork.load(weights_path("laser")),
                               HIDDEN_MARGIN)
        for pose, lr, _ in scans[:3]:
            laser_net.integrate(pose, lr)
        net_ms = _median_per_scan(lambda s: laser_net.integrate(s[0], s[1]), scans, REPEATS)
        n_cells = len(laser_net.cells_in_range(*scans[0][0][:2])[0])
        log(f"laser with the interpretation network instead (laser_model=network, {n_cells} cells within "
            f"{laser_net.ring.perceptual_range} m): {net_ms:.3f} ms per scan")
    sonar = RingMapper(OccupancyGrid(grid), sonar_net, HIDDEN_MARGIN)
    hand = RingMapper(OccupancyGrid(grid), hand_model(sonar_net.ring), HIDDEN_MARGIN)
    for pose, _, sr in scans[:5]:
        sonar.integrate(pose, sr)
        hand.integrate(pose, sr)
    sonar_ms = _median_per_scan(lambda s: sonar.integrate(s[0], s[2]), scans, REPEATS)
    hand_ms = _median_per_scan(lambda s: hand.integrate(s[0], s[2]), scans, REPEATS)
    cellwise = RingMapper(OccupancyGrid(grid), sonar_net)
    cell_ms = _median_per_scan(lambda s: cellwise_ring_update(cellwise, s[0], s[2]), scans[:5], 1)
    n_cells = len(sonar.cells_in_range(*scans[0][0][:2])[0])
    log(f"sonar: {sonar_ms:.3f} ms per scan (network, batched over ~{n_cells} cells) vs {cell_ms:.1f} ms cell by "
        f"cell ({cell_ms / sonar_ms:.0f}x); hand-made model {hand_ms:.3f} ms")
    full = OccupancyGrid(grid)
    t_decay = []
    for _ in range(20):
        t0 = time.perf_counter()
        full.decay(0.5)
        t_decay.append((time.perf_counter() - t0) * 1000)
    log(f"decay of a {grid.nx}x{grid.ny} grid: {statistics.median(t_decay):.3f} ms")
    return {"laser_update_ms_p50": laser_ms, "sonar_update_ms_p50": sonar_ms}


# --------------------------------------------------------------------------------------------------
# (b) accuracy on the held-out museum
# --------------------------------------------------------------------------------------------------

def observable_cells(grid, pose, segs, seg_cls, circles, circ_cls, reach: float, stamp, slot, scan_id, bufs):
    """Cells the sonar could perceive from a pose: line of sight within `reach`, plus the first solid cell."""
    angles = pose[2] + np.arange(720) * (2 * math.pi / 720)
    r, _, _ = cast_rays(pose[0], pose[1], angles, reach, segs, seg_cls, circles, circ_cls, SONAR_MASK)
    ix, iy, kind = bufs
    n = kernels.laser_evidence(pose[0], pose[1], 0.0, r, float(angles[0] - pose[2]), 2 * math.pi / 720, 0.0,
                               reach, reach, np.zeros(720, np.bool_), grid.origin_x, grid.origin_y,
                               grid.resolution, grid.nx, grid.ny, stamp, slot, scan_id, ix, iy, kind)
    return iy[:n].copy(), ix[:n].copy()


def bench_accuracy(rng: np.random.Generator, sonar_net: InterpretationNetwork, museum_name: str = "carnegie",
                   hidden_margin: float | None = HIDDEN_MARGIN) -> dict:
    museum = load_museum(museum_path(museum_name))
    world = World(museum, seed=int(rng.integers(2 ** 31)), visitors=0)
    segs, seg_cls = static_segments(museum)
    grid = cad_map(museum, RES).grid
    truth = sensible_truth(museum, grid, "sonar")
    circles, circ_cls, _ = world.geometry()
    circles, circ_cls = circles.copy(), circ_cls.copy()
    gx, gy = grid.cell_centers()
    truth |= circle_cells(gx.ravel(), gy.ravel(), 0.0, 0.0, circles, RES).reshape(grid.shape)   # the stools
    sonar = Sonar(DEFAULT_ROBOT.sonar, DEFAULT_ROBOT.radius)
    ring = sonar_net.ring
    maps = {"nn": RingMapper(OccupancyGrid(grid), sonar_net, hidden_margin),
            "handmade": RingMapper(OccupancyGrid(grid), hand_model(ring), hidden_margin)}
    observed = np.zeros(grid.shape, dtype=bool)
    stamp, slot = np.zeros(grid.shape, np.int32), np.zeros(grid.shape, np.int32)
    bufs = (np.empty(720 * 80, np.int64), np.empty(720 * 80, np.int64), np.empty(720 * 80, np.int8))
    for k, (x, y) in enumerate(random_free_points(museum, rng, N_POSES)):
        pose = (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
        z = sonar.scan(pose, segs, seg_cls, circles, circ_cls, rng)
        for m in maps.values():
            m.integrate(pose, z)
        iy, ix = observable_cells(grid, pose, segs, seg_cls, circles, circ_cls, ring.perceptual_range, stamp,
                                  slot, k + 1, bufs)
        observed[iy, ix] = True
    out = {}
    n_obs = int(observed.sum())
    for name, m in maps.items():
        p = m.grid.probability()[observed]
        t = truth[observed]
        correct = ((p > 0.5) & t) | ((p < 0.5) & ~t)
        out[name] = float(correct.mean())
        occ_recall = float(((p > 0.5) & t).sum() / max(t.sum(), 1))
        free_recall = float(((p < 0.5) & ~t).sum() / max((~t).sum(), 1))
        log(f"{museum_name} sonar map, {name} (hidden margin {hidden_margin} m): accuracy {out[name]:.4f} "
            f"over {n_obs} observed cells "
            f"({int(t.sum())} occupied): occupied recall {occ_recall:.3f}, free recall {free_recall:.3f}")
    return {"sonar_map_accuracy_nn": out["nn"], "sonar_map_accuracy_handmade": out["handmade"]}


def main() -> None:
    rng = np.random.Generator(np.random.PCG64(SEED))
    net = InterpretationNetwork.load(weights_path("sonar"))
    log(f"sonar network: {weights_path('sonar')} (trained on {net.meta.get('museums')}, "
        f"held-out loss {net.meta.get('heldout_loss')} vs hand-made {net.meta.get('hand_heldout_loss')})")
    result = bench_timing(rng, net)
    state = rng.bit_generator.state
    result |= bench_accuracy(rng, net)
    rng.bit_generator.state = state          # the same poses and readings, every cell behind echoes mapped too
    bench_accuracy(rng, net, hidden_margin=None)
    print(json.dumps({k: round(v, 4) for k, v in result.items()}))


if __name__ == "__main__":
    main()
