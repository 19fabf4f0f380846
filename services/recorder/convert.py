"""The bus as Foxglove's well-known schemas: pure conversions from our messages (no I/O, no clock).

Frames follow REP 105 as Foxglove shows them: `map` (the museum's world frame, where localize.belief
lives) → `odom` (the base's dead-reckoning frame) → `base_link` (the robot) → `laser` (the merged scan,
which our laser service already expresses in the robot frame, so base_link → laser is the identity).
Every function takes a message and returns a Foxglove message object ready for `Channel.log`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from foxglove.messages import (
    Color,
    CompressedImage,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    Grid,
    LaserScan,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    PoseInFrame,
    PosesInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from shared import messages as m
from shared.geometry import compose, inverse

MAP, ODOM, BASE, LASER = "map", "odom", "base_link", "laser"


def stamp(t: float) -> Timestamp:
    """A message's `t` (s) as a Foxglove timestamp; simulated time starts at 0, wall time at the epoch."""
    t = max(0.0, float(t))
    sec = int(math.floor(t))
    return Timestamp(sec, min(999_999_999, int(round((t - sec) * 1e9))))


def nanoseconds(t: float) -> int:
    return max(0, int(round(float(t) * 1e9)))


def yaw_quaternion(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def planar_pose(x: float, y: float, theta: float, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)), orientation=yaw_quaternion(float(theta)))


_IDENTITY = planar_pose(0.0, 0.0, 0.0)


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


_RING_GEOMETRY: dict[bytes, tuple[float, float] | None] = {}


def _even_ring(angles: np.ndarray) -> tuple[float, float] | None:
    """(start, step) of evenly spaced beam angles, None otherwise; rings repeat, so the answer is cached."""
    key = angles.tobytes()
    if key not in _RING_GEOMETRY:
        a = angles.astype(np.float64)
        even = a.size >= 2 and bool(np.allclose(np.diff(a), a[1] - a[0], atol=1e-4))
        _RING_GEOMETRY[key] = (float(a[0]), float(a[1] - a[0])) if even else None
    return _RING_GEOMETRY[key]


def laser_scan(msg: m.LaserScan | m.RangeScan, frame: str = LASER) -> LaserScan | None:
    """laser.scan (or an evenly spaced range ring) as a LaserScan; None for rings with uneven angles."""
    if isinstance(msg, m.LaserScan):
        start, step = float(msg.angle_min), float(msg.angle_increment)
    else:
        geom = _even_ring(np.asarray(msg.angles))
        if geom is None:
            return None
        start, step = geom
    r = msg.ranges.tolist()
    return LaserScan(timestamp=stamp(msg.t), frame_id=frame, pose=_IDENTITY, start_angle=start,
                     end_angle=start + step * max(0, len(r) - 1), ranges=r)


def odom_transform(msg: m.Odometry) -> FrameTransform:
    """odom → base_link from the base's dead reckoning."""
    return FrameTransform(timestamp=stamp(msg.t), parent_frame_id=ODOM, child_frame_id=BASE,
                          translation=Vector3(x=msg.x, y=msg.y, z=0.0), rotation=yaw_quaternion(msg.theta))


def static_transforms(t: float, laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> FrameTransforms:
    """base_link → laser (the merged scan's frame)."""
    x, y, th = laser_offset
    return FrameTransforms(transforms=[FrameTransform(
        timestamp=stamp(t), parent_frame_id=BASE, child_frame_id=LASER, translation=Vector3(x=x, y=y, z=0.3),
        rotation=yaw_quaternion(th))])


def map_to_odom(belief: m.Belief, odom: tuple[float, float, float]) -> FrameTransform:
    """map → odom such that map → odom → base_link puts the robot at the belief's most likely pose."""
    p = belief.pose
    mo = compose((p.x, p.y, p.theta), inverse(odom))
    return FrameTransform(timestamp=stamp(belief.t), parent_frame_id=MAP, child_frame_id=ODOM,
                          translation=Vector3(x=float(mo[0]), y=float(mo[1]), z=0.0),
                          rotation=yaw_quaternion(float(mo[2])))


def pose_in_frame(t: float, pose: m.Pose, frame: str) -> PoseInFrame:
    return PoseInFrame(timestamp=stamp(t), frame_id=frame, pose=planar_pose(pose.x, pose.y, pose.theta))


def hypotheses(belief: m.Belief) -> PosesInFrame:
    """The belief's hypotheses (x, y, theta, weight), heaviest first."""
    h = np.asarray(belief.hypotheses, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-h[:, 3]) if h.size else np.zeros(0, int)
    return PosesInFrame(timestamp=stamp(belief.t), frame_id=MAP,
                        poses=[planar_pose(h[i, 0], h[i, 1], h[i, 2]) for i in order])


def uncertainty_ellipse(belief: m.Belief, sigmas: float = 2.0) -> SceneUpdate:
    """The belief's x-y covariance as a flat ellipse (a scaled cylinder) at the mean, 2σ by default."""
    cov = np.asarray(belief.cov, dtype=np.float64)[:2, :2]
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 1e-6, None)
    angle = math.atan2(vecs[1, 1], vecs[0, 1])
    size = Vector3(x=2 * sigmas * math.sqrt(vals[1]), y=2 * sigmas * math.sqrt(vals[0]), z=0.02)
    ent = SceneEntity(timestamp=stamp(belief.t), frame_id=MAP, id="belief", cylinders=[CylinderPrimitive(
        pose=planar_pose(belief.mean.x, belief.mean.y, angle), size=size, bottom_scale=1.0, top_scale=1.0,
        color=_rgba(0.2, 0.5, 1.0, 0.35))])
    return SceneUpdate(entities=[ent])


def occupancy_grid(t: float, cells: np.ndarray, origin: tuple[float, float], resolution: float,
                   frame: str = MAP) -> Grid:
    """An occupancy map P(occupied) in [0, 1] (rows = y) as a one-field uint8 Grid, 0..100 like ROS maps."""
    data = np.clip(np.nan_to_num(cells, nan=0.5) * 100.0, 0, 100).astype(np.uint8)
    ny, nx = data.shape
    return Grid(timestamp=stamp(t), frame_id=frame, pose=planar_pose(origin[0], origin[1], 0.0),
                column_count=nx, cell_size=Vector2(x=resolution, y=resolution), row_stride=nx, cell_stride=1,
                fields=[PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Uint8)],
                data=np.ascontiguousarray(data).tobytes())


def path_line(msg: m.PlanPath) -> SceneUpdate:
    """plan.path as a line strip on the floor, the goal as a small cube."""
    pts = np.asarray(msg.points, dtype=np.float64).reshape(-1, 2)
    prims = [LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=planar_pose(0, 0, 0), thickness=0.05,
                           points=[Point3(x=float(x), y=float(y), z=0.02) for x, y in pts],
                           color=_rgba(0.16, 0.67, 1.0))] if len(pts) >= 2 else []
    cubes = [CubePrimitive(pose=planar_pose(msg.goal.x, msg.goal.y, msg.goal.theta, 0.1),
                           size=Vector3(x=0.2, y=0.2, z=0.2), color=_rgba(1.0, 0.82, 0.0))] if msg.goal else []
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(msg.t), frame_id=MAP, id="path", lines=prims,
                                             cubes=cubes)])


def people(t: float, xy: np.ndarray, ids: Iterable, entity: str, rgba: tuple[float, float, float, float],
           radius: float = 0.25) -> SceneUpdate:
    """People (detected or true) as upright cylinders, one entity holding them all."""
    cyl = [CylinderPrimitive(pose=planar_pose(x, y, 0.0, 0.85), size=Vector3(x=2 * radius, y=2 * radius, z=1.7),
                             bottom_scale=1.0, top_scale=1.0, color=_rgba(*rgba))
           for x, y in np.asarray(xy, dtype=np.float64).reshape(-1, 2)]
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(t), frame_id=MAP, id=entity, cylinders=cyl,
                                             metadata=[])])


def polygon_line(points: np.ndarray, rgba: tuple[float, float, float, float], z: float = 0.01,
                 closed: bool = True, thickness: float = 0.05) -> LinePrimitive:
    pts = [Point3(x=float(x), y=float(y), z=z) for x, y in np.asarray(points, dtype=np.float64).reshape(-1, 2)]
    kind = LinePrimitiveLineType.LineLoop if closed else LinePrimitiveLineType.LineStrip
    return LinePrimitive(type=kind, pose=planar_pose(0, 0, 0), thickness=thickness, points=pts, color=_rgba(*rgba))


def museum_scene(t: float, museum) -> SceneUpdate:
    """The museum file's walls, exhibits (with their names), glass cases, plates and the operational boundary."""
    ents = [SceneEntity(timestamp=stamp(t), frame_id=MAP, id="walls",
                        lines=[polygon_line(w, (0.15, 0.15, 0.15, 1.0), closed=False, thickness=museum.wall_thickness)
                               for w in museum.walls])]
    for e in museum.exhibits:
        lines = [polygon_line(e.footprint, (0.55, 0.35, 0.1, 1.0))] if len(e.footprint) >= 3 else []
        ents.append(SceneEntity(timestamp=stamp(t), frame_id=MAP, id=f"exhibit/{e.id}", lines=lines, texts=[
            TextPrimitive(pose=planar_pose(e.position[0], e.position[1], 0.0, 1.2), billboard=True, font_size=14,
                          scale_invariant=True, color=_rgba(0.1, 0.1, 0.1), text=f"{e.id}: {e.name}")]))
    ents.append(SceneEntity(timestamp=stamp(t), frame_id=MAP, id="glass",
                            lines=[polygon_line(g.polygon, (0.4, 0.8, 1.0, 0.8)) for g in museum.glass_cases]))
    ents.append(SceneEntity(timestamp=stamp(t), frame_id=MAP, id="plates",
                            lines=[polygon_line(p.polygon, (0.5, 0.5, 0.55, 0.8)) for p in museum.plates]))
    ents.append(boundary_entity(t, museum.boundary))
    return SceneUpdate(entities=ents)


def boundary_entity(t: float, polygon: np.ndarray) -> SceneEntity:
    return SceneEntity(timestamp=stamp(t), frame_id=MAP, id="boundary",
                       lines=[polygon_line(polygon, (0.9, 0.2, 0.2, 0.9), thickness=0.03)])


def boundary(msg: m.BoundaryUpdate) -> SceneUpdate:
    return SceneUpdate(entities=[boundary_entity(msg.t, msg.polygon)])


def mode_log(t: float, text: str, name: str, level: LogLevel = LogLevel.Info) -> Log:
    return Log(timestamp=stamp(t), level=level, message=text, name=name)


def compressed_image(t: float, jpeg: bytes, frame: str) -> CompressedImage:
    return CompressedImage(timestamp=stamp(t), frame_id=frame, data=bytes(jpeg), format="jpeg")
