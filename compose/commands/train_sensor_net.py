"""rhino train-sensor-net: train the map's interpretation network (§3.2.2) from simulated scans.

"Training data for learning P(c_xy | o) is obtained by placing the robot at random places in a known
environment, and recording its sensor readings. For each (x, y) within the robot's perceptual range
... a training pattern is generated, whose label reflects whether or not the (x, y) is occupied."
Here the known environments are museum files, the robot is placed at random free poses among random
visitors and stools (sim.world.World), the readings come from the simulator's sensor models
(sim.sensors), and the label is the museum's true geometry of what the sensor can detect: walls and
exhibits, people and stools, and for the sonar also glass (never the metal plates; glass is not
sensible to the lasers). This is an offline tool, so it uses the simulator directly.

The shipped weights (services/map/weights/*.npz) were made with

    rhino train-sensor-net --sensor sonar --museums bonn --samples 3000 --epochs 40 --seed 1
    rhino train-sensor-net --sensor laser --museums bonn --samples 1500 --epochs 25 --seed 1

(about 5 and 3 minutes on 2 cores). `carnegie` is left out on purpose: it is the museum the network
is measured on (bench/map.py).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:   # the heavy imports (numba kernels, the simulator) wait until the command runs
    from services.map.interpretation import RingGeometry
    from shared.geometry import GridSpec
    from shared.museum import Museum

POSE_CLEARANCE = 0.35        # m from every solid: the robot's radius and a little


@dataclass(frozen=True)
class Patterns:
    """Training patterns: features (N, 6), labels (N,), the index of the pose each came from (N,)."""

    x: np.ndarray
    y: np.ndarray
    pose: np.ndarray


def sensible_truth(museum: Museum, grid: GridSpec, sensor: str) -> np.ndarray:
    """Static cells the sensor can detect (bool, [iy, ix]): walls and exhibits, plus glass for sonar."""
    from services.map.obstacles import rasterise_polygon
    from shared.museum import cad_map

    cad = cad_map(museum, grid.resolution)
    if cad.grid != grid:
        raise ValueError(f"grid {grid} is not the museum's CAD grid {cad.grid}")
    truth = cad.visible.copy()
    if sensor == "sonar":
        for g in museum.glass_cases:
            (ix0, iy0, ix1, iy1), cells = rasterise_polygon(np.asarray(g.polygon, dtype=np.float64), grid)
            truth[iy0:iy1, ix0:ix1] |= cells
    return truth


def circle_cells(dx: np.ndarray, dy: np.ndarray, x: float, y: float, circles: np.ndarray,
                 res: float) -> np.ndarray:
    """Which cells (centres at (x + dx, y + dy)) a circle covers: centre within r + res / 2."""
    if len(circles) == 0:
        return np.zeros(dx.shape, dtype=bool)
    cx, cy = x + dx, y + dy
    d = np.hypot(cx[:, None] - circles[None, :, 0], cy[:, None] - circles[None, :, 1])
    return (d <= circles[None, :, 2] + 0.5 * res).any(axis=1)


def random_free_points(museum: Museum, rng: np.random.Generator, n: int, clearance: float = POSE_CLEARANCE
                       ) -> np.ndarray:
    """n points inside the operational boundary, `clearance` away from every static solid."""
    from shared.museum import points_in_polygon, solid_clearance

    b = museum.boundary
    (x0, y0), (x1, y1) = b.min(axis=0), b.max(axis=0)
    out: list[np.ndarray] = []
    while sum(len(o) for o in out) < n:
        p = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)])
        p = p[points_in_polygon(p, b)]
        out.append(p[solid_clearance(museum, p) >= clearance])
    return np.vstack(out)[:n]


def generate_patterns(museum_name: str, sensor: str, n_poses: int, rng: np.random.Generator,
                      ring: RingGeometry | None = None, cells_per_pose: int | None = 600,
                      max_visitors: int = 30, resolution: float = 0.15, log=None) -> Patterns:
    """Patterns from `n_poses` random free poses in one museum, with random visitors and moved stools."""
    from services.map.core import OccupancyGrid, RingMapper
    from services.map.interpretation import default_ring, encode_cells, hand_model
    from shared.museum import cad_map, load_museum, museum_path, static_segments
    from shared.robot import DEFAULT_ROBOT
    from sim.sensors import Laser, Sonar
    from sim.world import World

    ring = ring or default_ring(sensor)
    museum = load_museum(museum_path(museum_name))
    world = World(museum, seed=int(rng.integers(2 ** 31)), visitors=0)
    segs, seg_cls = static_segments(museum)
    grid = cad_map(museum, resolution).grid
    truth = sensible_truth(museum, grid, sensor)
    mapper = RingMapper(OccupancyGrid(grid), hand_model(ring))
    sonar = Sonar(DEFAULT_ROBOT.sonar, DEFAULT_ROBOT.radius)
    laser = Laser(DEFAULT_ROBOT.laser)
    xs, ys, ps = [], [], []
    block = 25
    t0 = time.monotonic()
    for start in range(0, n_poses, block):
        # A new crowd and new stool positions every block of poses.
        world.set_visitors(int(rng.integers(0, max_visitors + 1)), {"wander": 0.8, "crowd": 0.2})
        spots = random_free_points(museum, rng, len(world.stool_ids), clearance=0.3)
        for sid, (sx, sy) in zip(world.stool_ids, spots, strict=True):
            if rng.random() < 0.5:
                world.move_stool(sid, float(sx), float(sy))
        poses = random_free_points(museum, rng, min(block, n_poses - start))
        for k, (x, y) in enumerate(poses):
            theta = float(rng.uniform(-math.pi, math.pi))
            world.kidnap(float(x), float(y), theta)
            circles, circ_cls, _ = world.geometry()
            circles, circ_cls = circles.copy(), circ_cls.copy()
            pose = (float(x), float(y), theta)
            if sensor == "sonar":
                ranges = sonar.scan(pose, segs, seg_cls, circles, circ_cls, rng).astype(np.float64)
            else:
                ranges = laser.add_noise(laser.true_ranges(pose, segs, seg_cls, circles, circ_cls), rng)
            iy, ix, dx, dy = mapper.cells_in_range(float(x), float(y))
            if cells_per_pose is not None and len(iy) > cells_per_pose:
                pick = rng.choice(len(iy), cells_per_pose, replace=False)
                iy, ix, dx, dy = iy[pick], ix[pick], dx[pick], dy[pick]
            label = truth[iy, ix] | circle_cells(dx, dy, float(x), float(y), circles, resolution)
            feats, _ = encode_cells(dx, dy, theta, ranges, ring)
            xs.append(feats)
            ys.append(label)
            ps.append(np.full(len(label), start + k, dtype=np.int32))
        done = min(start + block, n_poses)
        if log is not None and (done % 250 == 0 or done == n_poses):
            log(f"  {museum_name}: {done}/{n_poses} poses "
                f"({time.monotonic() - t0:.1f} s)")
    return Patterns(np.vstack(xs), np.concatenate(ys), np.concatenate(ps))


def split_by_pose(p: Patterns, heldout: float = 0.2) -> tuple[Patterns, Patterns]:
    """Train / held-out split by pose (the last fraction of poses), so no scan is on both sides."""
    n_poses = int(p.pose.max()) + 1 if len(p.pose) else 0
    cut = int(round(n_poses * (1.0 - heldout)))
    a = p.pose < cut
    return Patterns(p.x[a], p.y[a], p.pose[a]), Patterns(p.x[~a], p.y[~a], p.pose[~a] - cut)


def _train(args: argparse.Namespace) -> int:
    from services.map.interpretation import (
        InterpretationError,
        balanced_log_loss,
        default_ring,
        hand_model,
        train_network,
    )

    def log(msg: str) -> None:
        print(msg, flush=True)

    try:
        hidden = tuple(int(h) for h in args.hidden.split(",") if h.strip())
    except ValueError:
        print(f"rhino train-sensor-net: --hidden: expected sizes like 32,32, got {args.hidden!r}", file=sys.stderr)
        return 2
    museums = [m.strip() for m in args.museums.split(",") if m.strip()]
    if (not museums or args.samples < 10 or args.epochs < 1 or not hidden or min(hidden) < 1
            or not 0 < args.heldout < 1 or args.cells_per_pose < 1 or args.batch < 1 or not args.lr > 0):
        print("rhino train-sensor-net: need >= 1 museum, --samples >= 10, --epochs >= 1, positive --hidden, "
              "--cells-per-pose, --batch and --lr, and 0 < --heldout < 1", file=sys.stderr)
        return 2
    rng = np.random.Generator(np.random.PCG64(args.seed))
    try:
        ring = default_ring(args.sensor, args.perceptual_range)
    except InterpretationError as e:
        print(f"rhino train-sensor-net: {e}", file=sys.stderr)
        return 2
    log(f"train-sensor-net: {args.sensor}, museums {museums}, {args.samples} poses per museum, "
        f"perceptual range {ring.perceptual_range} m, hidden {hidden}, seed {args.seed}")
    parts = []
    for name in museums:
        try:
            parts.append(generate_patterns(name, args.sensor, args.samples, rng, ring, args.cells_per_pose,
                                           args.max_visitors, args.resolution, log))
        except (OSError, ValueError) as e:
            print(f"rhino train-sensor-net: {name}: {e}", file=sys.stderr)
            return 2
    trains, tests = zip(*(split_by_pose(p, args.heldout) for p in parts), strict=True)
    x = np.vstack([p.x for p in trains])
    y = np.concatenate([p.y for p in trains])
    xv = np.vstack([p.x for p in tests])
    yv = np.concatenate([p.y for p in tests])
    log(f"patterns: {len(y)} training ({y.mean():.1%} occupied), {len(yv)} held-out")
    hand = hand_model(ring)
    hand_loss = balanced_log_loss(hand.predict(xv), yv)
    log(f"hand-made model: held-out loss {hand_loss:.4f} nats")

    def progress(epoch: int, train: float, val: float) -> None:
        log(f"epoch {epoch:3d}/{args.epochs}: training loss {train:.4f}, held-out loss {val:.4f}")

    res = train_network(x, y, xv, yv, ring, rng, hidden=hidden, epochs=args.epochs, batch=args.batch,
                        lr=args.lr, progress=progress)
    net = res.network
    best = res.heldout_loss[res.best_epoch - 1]
    net.meta.update({"museums": museums, "samples": args.samples, "epochs": args.epochs, "seed": args.seed,
                     "hidden": list(hidden), "heldout_loss": round(best, 6),
                     "hand_heldout_loss": round(hand_loss, 6), "best_epoch": res.best_epoch,
                     "cells_per_pose": args.cells_per_pose, "max_visitors": args.max_visitors})
    net.save(args.out)
    log(f"held-out loss {best:.4f} nats (epoch {res.best_epoch}) vs hand-made {hand_loss:.4f}; wrote {args.out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-sensor-net", help="train the map's sensor interpretation network (§3.2.2)")
    p.add_argument("--sensor", choices=("sonar", "laser"), default="sonar")
    p.add_argument("--museums", default="bonn", help="comma-separated museums to train in")
    p.add_argument("--samples", type=int, default=3000, help="random robot poses per museum")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default=None, help="weights file (default services/map/weights/<sensor>.npz)")
    p.add_argument("--hidden", default="32,32", help="hidden layer sizes")
    p.add_argument("--cells-per-pose", type=int, default=600, help="patterns drawn per pose (cells in range)")
    p.add_argument("--perceptual-range", type=float, default=None, help="m (default 4 sonar, 5 laser)")
    p.add_argument("--max-visitors", type=int, default=30)
    p.add_argument("--resolution", type=float, default=0.15)
    p.add_argument("--heldout", type=float, default=0.2, help="fraction of poses held out")
    p.add_argument("--batch", type=int, default=512)
    p.add_argument("--lr", type=float, default=3e-3)
    p.set_defaults(func=lambda a: _train(_with_out(a)))


def _with_out(args: argparse.Namespace) -> argparse.Namespace:
    if args.out is None:       # the shipped weights, wherever the command is run from
        from services.map.interpretation import weights_path

        args.out = str(weights_path(args.sensor))
    return args
