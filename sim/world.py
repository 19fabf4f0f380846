"""The simulated museum's physics: the robot's body and synchro drive, solids, stools, visitors (DESIGN §6).

One pymunk space holds the static museum (walls as thick segments, exhibit footprints, glass cases
and metal plates as polygons), the robot (a 150 kg disc with a torque-limited synchro drive: at
walking speed "turning or stopping on the spot is impossible", paper §1, §4.1), stools and the
visitors (`sim.visitors`). Hazard areas and the operational boundary are not solid: the first is
only recorded when the robot enters it, the second exists only in the robot's software (§4.1.2).

The world is the ground truth. It tells tests and statistics what really happened (pose, every
contact with its impact speed, every hazard entry); the robot's modules only ever see sensors and
the wheel encoders, whose counts carry a systematic and a random error (§3.1.3).

All randomness comes from one `numpy.random.Generator(PCG64(seed))`: same seed and same calls give
bit-identical states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import pymunk
import pymunk.batch as pb

from shared.museum import EXHIBIT, GLASS, PLATE, WALL, Museum, points_in_polygon, signed_area
from shared.robot import DEFAULT_ROBOT, RobotProfile
from sim.navfield import build_nav_grid
from sim.visitors import Action, Crowd, VisitorParams, build_exhibit_fields, counts_from_mix

# Obstacle classes of the dynamic circles (equal to sim.sensors' codes; a unit test checks it).
PERSON = 4
STOOL = 5
KIND_NAMES = {WALL: "wall", EXHIBIT: "exhibit", GLASS: "glass", PLATE: "plate", PERSON: "person",
              STOOL: "stool"}

# Wheel encoders' nominal calibration (the profile's: 1 tick = 0.1 mm, 1 tick = 0.0001 rad). The
# robot's drivers divide by these; they do not know the systematic error of OdometryError.
ENCODER_TICKS_PER_M = DEFAULT_ROBOT.encoders.ticks_per_m
ENCODER_TICKS_PER_RAD = DEFAULT_ROBOT.encoders.ticks_per_rad

STOOL_MASS = 5.0            # kg
STOOL_FRICTION_ACC = 5.0    # m/s^2: floor friction on a stool (mu ~ 0.5), so it only moves when pushed
LATERAL_GRIP = 6.0          # lateral wheel grip as a multiple of acc_trans (~4 m/s^2, mu ~ 0.4)
DRIVE_HEADROOM = 1.5        # the motors' force/torque bound relative to the acceleration profile they follow
DRIVE_SLACK = 0.05          # m/s (rad/s): how far the drive's velocity may run ahead of a held-up body
COLLISION_SLOP = 0.005      # m of overlap pymunk tolerates (its default 0.1 is for pixels, not metres)
TOUCH_DISTANCE = 0.01       # m: a contact point this close counts as touching for the bumpers

_CT_ROBOT = 1
_CT = {WALL: 10, EXHIBIT: 11, GLASS: 12, PLATE: 13, PERSON: 14, STOOL: 15}
_CAT_STATIC, _CAT_ROBOT, _CAT_PERSON, _CAT_STOOL = 1, 2, 4, 8
_STATIC_ONLY = pymunk.ShapeFilter(mask=_CAT_STATIC)
_NO_COLLISION = pymunk.ShapeFilter(categories=0, mask=0)
_STATE_FIELDS = (pb.BodyFields.ANGLE | pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
                 | pb.BodyFields.ANGULAR_VELOCITY)
_FORCE_FIELDS = pb.BodyFields.FORCE | pb.BodyFields.TORQUE
_S = 6   # state record: angle, x, y, vx, vy, w
_F = 3   # force record: fx, fy, torque


@dataclass(frozen=True)
class OdometryError:
    """How the wheel encoders' counts differ from the truth (§3.1.3's motion model has to cover this).

    trans_scale / rot_scale: systematic factors (wheel diameter, gear ratio); drift_per_m: heading the
    rotation encoder gains per metre driven (misaligned wheels); the noise terms are per-step Gaussian
    standard deviations relative to the step (and, for rotation, per metre driven).
    """

    trans_scale: float = 1.004
    rot_scale: float = 0.994
    drift_per_m: float = 0.002      # rad/m
    trans_noise: float = 0.01
    rot_noise: float = 0.01
    rot_noise_per_m: float = 0.001  # rad/m

    def __post_init__(self) -> None:
        for name in ("trans_scale", "rot_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.5 < v < 1.5):
                raise ValueError(f"OdometryError.{name}: expected a factor in (0.5, 1.5), got {v!r}")
        for name in ("drift_per_m", "trans_noise", "rot_noise", "rot_noise_per_m"):
            v = getattr(self, name)
            if not math.isfinite(v) or (name != "drift_per_m" and v < 0):
                raise ValueError(f"OdometryError.{name}: expected a finite number (>= 0 for noise), "
                                 f"got {v!r}")


class World:
    """The simulated museum with the robot, stools and visitors; advance it with `step()` (DESIGN §6)."""

    def __init__(self, museum: Museum, robot: RobotProfile = DEFAULT_ROBOT, seed: int = 0, visitors: int = 0,
                 mix: dict[str, float] | None = None, odometry_error: OdometryError | None = None,
                 dt: float = 0.02, substeps: int = 2, visitor_params: VisitorParams | None = None) -> None:
        if not (isinstance(dt, int | float) and math.isfinite(dt) and 0 < dt <= 0.1):
            raise ValueError(f"dt: expected a step in (0, 0.1] s, got {dt!r}")
        if not (isinstance(substeps, int) and 1 <= substeps <= 20):
            raise ValueError(f"substeps: expected an int in [1, 20], got {substeps!r}")
        counts_from_mix(visitors, mix)    # validate before building anything
        self.museum = museum
        self.profile = robot
        self.dt = float(dt)
        self.substeps = substeps
        self.odometry_error = odometry_error or OdometryError()
        self.visitor_params = visitor_params or VisitorParams()
        root = np.random.Generator(np.random.PCG64(seed))
        self._odo_rng, self._crowd_seed_rng = root.spawn(2)
        self.t = 0.0
        self._t_contact = 0.0
        self._touching = 0                  # the robot's arbiters: begun and not yet separated (bumpers)
        self.contacts: list[dict[str, Any]] = []
        self.all_contacts: list[dict[str, Any]] = []
        self.hazards: list[dict[str, Any]] = []
        self.all_hazards: list[dict[str, Any]] = []
        self._v_set = 0.0
        self._w_set = 0.0
        self._drive = np.zeros(2)          # the drive's actual (v, w), ramped toward the set-points
        self._hash = 0
        self._labels: dict[pymunk.Shape, tuple[int, str]] = {}
        self._space = pymunk.Space()
        self._space.collision_slop = COLLISION_SLOP
        self._space.iterations = 10
        self._build_static()
        self._build_robot()
        self._build_stools()
        self._nav = build_nav_grid(museum)
        self._fields = build_exhibit_fields(museum, self._nav, self.visitor_params.exhibit_reach)
        self._hazard_boxes = []
        for h in museum.hazards:
            poly = np.asarray(h.polygon, dtype=np.float64)
            (x0, y0), (x1, y1) = poly.min(axis=0), poly.max(axis=0)
            self._hazard_boxes.append((h.id, poly, (float(x0), float(y0), float(x1), float(y1))))
        self._in_hazard = [False] * len(self._hazard_boxes)
        for k in range(len(self._hazard_boxes)):
            self._in_hazard[k] = self._inside_hazard(k, *museum.home[:2])
        # Odometry: cumulative encoder counts (floats, rounded on reading) and the true odometer.
        self._trans_acc = 0.0
        self._rot_acc = 0.0
        self._odometer = 0.0
        self._noise = np.zeros(0)
        self._noise_k = 0
        self._vis_bodies: list[pymunk.Body] = []
        self._vis_shapes: list[pymunk.Circle] = []
        self._pending_drops: list[Action] = []
        self.stool_log: list[dict[str, Any]] = []     # every pick-up and put-down, for tests and stats
        self._state = np.zeros((0, _S))
        self.crowd: Crowd
        self.set_visitors(visitors, mix)
        self._prev_pose = self._robot_pose_raw()

    # ---------------------------------------------------------------------------------------------
    # Construction
    # ---------------------------------------------------------------------------------------------
    def _add_shape(self, shape: pymunk.Shape, kind: int, ident: str) -> None:
        # Chipmunk seeds shape hashes from a process-wide counter, and hashes order the broad phase;
        # numbering shapes per world makes two worlds of one seed bit-identical in one process.
        self._hash += 1
        shape._hashid = self._hash
        shape.collision_type = _CT[kind]
        self._labels[shape] = (kind, ident)

    def _build_static(self) -> None:
        """Walls as their segments thickened by thickness/2 with flat ends (boxes) and discs at the joints, the
        shape the sensors and the CAD map have (shared.museum.solids: a rounded segment would reach half the
        thickness beyond every free wall end, where nothing sees it); footprints, glass cases and plates as
        convex polygons."""
        m, sb = self.museum, self._space.static_body
        shapes = []
        half = m.wall_thickness / 2.0
        for k, wall in enumerate(m.walls):
            pts = np.asarray(wall, dtype=np.float64)
            closed = len(pts) > 3 and np.allclose(pts[0], pts[-1])
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                d = b - a
                n = np.array([-d[1], d[0]]) * (half / max(float(np.hypot(*d)), 1e-12))
                s = pymunk.Poly(sb, [tuple(a + n), tuple(b + n), tuple(b - n), tuple(a - n)])
                self._add_shape(s, WALL, str(k))
                shapes.append(s)
            for j in range(len(pts) - 1 if closed else len(pts)):
                if closed or 0 < j < len(pts) - 1:             # a joint: the disc fills the corner's wedge
                    s = pymunk.Circle(sb, half, tuple(pts[j]))
                    self._add_shape(s, WALL, str(k))
                    shapes.append(s)
        regions = [(EXHIBIT, e.id, e.footprint) for e in m.exhibits if len(e.footprint)]
        regions += [(GLASS, g.id, g.polygon) for g in m.glass_cases]
        regions += [(PLATE, p.id, p.polygon) for p in m.plates]
        for kind, ident, poly in regions:
            for part in _convex_parts(np.asarray(poly, dtype=np.float64)):
                s = pymunk.Poly(sb, [tuple(v) for v in part])
                self._add_shape(s, kind, ident)
                shapes.append(s)
        for s in shapes:
            s.friction = 0.6
            s.elasticity = 0.0
            s.filter = pymunk.ShapeFilter(categories=_CAT_STATIC)
        self._space.add(*shapes)

    def _build_robot(self) -> None:
        p = self.profile
        body = pymunk.Body(p.mass, pymunk.moment_for_circle(p.mass, 0.0, p.radius))
        body.position = self.museum.home[:2]
        body.angle = self.museum.home[2]
        shape = pymunk.Circle(body, p.radius)
        shape.friction = 0.3     # a smooth shell: people's hands slide off it rather than spin it
        shape.elasticity = 0.0
        shape.filter = pymunk.ShapeFilter(categories=_CAT_ROBOT)
        self._hash += 1
        shape._hashid = self._hash
        shape.collision_type = _CT_ROBOT
        self._space.add(body, shape)
        self._robot, self._robot_shape = body, shape
        self._moment = body.moment
        for kind, ct in _CT.items():
            self._space.on_collision(_CT_ROBOT, ct, begin=self._on_robot_contact, separate=self._on_robot_separate,
                                     data=kind)

    def _build_stools(self) -> None:
        self._stool_bodies: list[pymunk.Body] = []
        self._stool_shapes: list[pymunk.Circle] = []
        self.stool_ids = tuple(s.id for s in self.museum.stools)
        self._stool_radius = np.array([s.radius for s in self.museum.stools], dtype=np.float64)
        self._stool_rmax = float(self._stool_radius.max()) if len(self._stool_radius) else 0.2
        for s in self.museum.stools:
            body = pymunk.Body(STOOL_MASS, math.inf)
            body.position = s.position
            shape = pymunk.Circle(body, s.radius)
            shape.friction = 0.5
            shape.elasticity = 0.0
            shape.filter = pymunk.ShapeFilter(categories=_CAT_STOOL)
            self._add_shape(shape, STOOL, s.id)
            self._space.add(body, shape)
            self._stool_bodies.append(body)
            self._stool_shapes.append(shape)
        self._carrier = np.full(len(self._stool_bodies), -1, dtype=np.int64)
        self._n_carried = 0                # stools with a carrier (_carrier >= 0), counted where it changes

    def _index_bodies(self) -> None:
        """Map our bodies to pymunk's native iteration order, used by the batch get/set calls."""
        buf = pb.Buffer()
        pb.get_space_bodies(self._space, pb.BodyFields.BODY_ID, buf)
        ids = list(memoryview(buf.int_buf()).cast("P"))
        where = {bid: k for k, bid in enumerate(ids)}
        self._n_bodies = len(ids)
        self._i_robot = where[self._robot.id]
        self._i_stools = np.array([where[b.id] for b in self._stool_bodies], dtype=np.int64)
        self._i_vis = np.array([where[b.id] for b in self._vis_bodies], dtype=np.int64)
        self._force = np.zeros(self._n_bodies * _F)
        self._force_buf = pb.Buffer()
        self._force_buf.set_float_buf(self._force)
        # The state records are written straight into self._state: its storage is the buffer's array, with a
        # spare record so that the buffer never needs to grow (it must not: numpy owns the memory).
        self._state_store = np.zeros((self._n_bodies + 1, _S))
        self._state = self._state_store[:self._n_bodies]
        self._state_buf = pb.Buffer()
        self._state_buf.set_float_buf(self._state_store.reshape(-1))
        self._get_state = _BatchCall(self._space, _STATE_FIELDS, self._state_buf, "pmSpaceBodyGetIteratorFuncBatched")
        self._set_force = _BatchCall(self._space, _FORCE_FIELDS, self._force_buf, "pmSpaceBodySetIteratorFuncBatched")
        self._read_state()
        n, s = len(self._vis_bodies), len(self._stool_bodies)
        self._circles = np.zeros((n + s, 3))
        self._circles[:n, 2] = self.crowd.radius
        self._circles[n:, 2] = self._stool_radius
        self._circle_cls = np.concatenate([np.full(n, PERSON), np.full(s, STOOL)]).astype(np.int32)
        self._circle_ids = np.concatenate([np.arange(n), np.arange(s)]).astype(np.int32)

    def _read_state(self) -> None:
        """Every body's record into self._state (pymunk.batch.get_space_bodies, in place)."""
        self._get_state.get()

    # ---------------------------------------------------------------------------------------------
    # Commands
    # ---------------------------------------------------------------------------------------------
    def set_motor(self, v: float, w: float) -> None:
        """Translational (m/s) and rotational (rad/s) set-points, clamped to the profile's v_max / w_max."""
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"set_motor: expected finite v and w, got v={v!r}, w={w!r}")
        p = self.profile
        self._v_set = min(max(float(v), -p.v_max), p.v_max)
        self._w_set = min(max(float(w), -p.w_max), p.w_max)

    def step(self, dt: float | None = None) -> None:
        """Advance the world by dt: visitors' minds, robot drive, physics (substeps), odometry, hazards."""
        dt = self.dt if dt is None else dt
        if not (math.isfinite(dt) and 0 < dt <= 0.1):
            raise ValueError(f"step: expected dt in (0, 0.1] s, got {dt!r}")
        st = self._state
        crowd = self.crowd
        if crowd.n:
            r = st[self._i_robot]
            stools = st[self._i_stools, 1:3] if len(self._i_stools) else None
            actions = crowd.steer(self.t, st[self._i_vis, 1:3], (r[1], r[2], r[0], r[3], r[4]),
                                  self.profile.radius, stools, self._carrier,
                                  self._stool_rmax)
            if actions or self._pending_drops:
                self._apply_actions(actions)
        p, vp = self.profile, self.visitor_params
        h = dt / self.substeps
        for k in range(self.substeps):
            self._t_contact = self.t + (k + 1) * h
            _forces(self._state, self._i_robot, self._drive, self._v_set, self._w_set, p.mass, self._moment,
                    p.acc_trans, p.acc_rot, LATERAL_GRIP * p.acc_trans, h, self._i_vis, crowd.v_des,
                    crowd.mass, vp.max_acc, vp.tau, self._i_stools, STOOL_MASS, STOOL_FRICTION_ACC,
                    self._carrier, self._force)
            self._set_force.set()
            self._space.step(h)
            self._read_state()
        if self._n_carried:
            self._carry_stools()
        self.t += dt
        self._update_odometry()
        self._update_hazards()

    def hear_horn(self) -> int:
        """The robot's horn sounds (§5.3): the visitors in its way may make room (sim.visitors); how many do."""
        if not self.crowd.n:
            return 0
        r = self._state[self._i_robot]
        return self.crowd.hear_horn(self.t, self._state[self._i_vis, 1:3], (r[1], r[2], r[0]), self.profile.radius)

    def _carry_stools(self) -> None:
        """Carried stools travel in their carrier's hands (teleport-style; they collide with nothing)."""
        for s in np.flatnonzero(self._carrier >= 0):
            v = self._vis_bodies[self._carrier[s]]
            self._stool_bodies[s].position = v.position
            self._stool_bodies[s].velocity = (0.0, 0.0)
        self._read_state()

    # ---------------------------------------------------------------------------------------------
    # Odometry and hazards
    # ---------------------------------------------------------------------------------------------
    def _robot_pose_raw(self) -> tuple[float, float, float]:
        r = self._state[self._i_robot]
        return float(r[1]), float(r[2]), float(r[0])

    def _normals(self) -> tuple[float, float, float]:
        if self._noise_k + 3 > len(self._noise):
            self._noise = self._odo_rng.standard_normal(3 * 4096)
            self._noise_k = 0
        k = self._noise_k
        self._noise_k += 3
        return float(self._noise[k]), float(self._noise[k + 1]), float(self._noise[k + 2])

    def _update_odometry(self) -> None:
        """Encoders count the true wheel travel along the heading and the true rotation, distorted."""
        x0, y0, a0 = self._prev_pose
        x1, y1, a1 = pose = self._robot_pose_raw()
        self._prev_pose = pose
        da = a1 - a0
        mid = a0 + 0.5 * da
        dx, dy = x1 - x0, y1 - y0
        ds = dx * math.cos(mid) + dy * math.sin(mid)
        self._odometer += math.hypot(dx, dy)
        e = self.odometry_error
        n1, n2, n3 = self._normals()
        counted_s = ds * e.trans_scale + e.trans_noise * abs(ds) * n1
        counted_a = (da * e.rot_scale + e.drift_per_m * ds + e.rot_noise * abs(da) * n2
                     + e.rot_noise_per_m * abs(ds) * n3)
        self._trans_acc += counted_s * self.profile.encoders.ticks_per_m
        self._rot_acc += counted_a * self.profile.encoders.ticks_per_rad

    def encoder_ticks(self) -> tuple[int, int]:
        """Cumulative (translation, rotation) encoder counts; divide by the profile's ticks per m / rad."""
        return int(round(self._trans_acc)), int(round(self._rot_acc))

    def _inside_hazard(self, k: int, x: float, y: float) -> bool:
        _, poly, (x0, y0, x1, y1) = self._hazard_boxes[k]
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return False    # the cheap test first: this runs every step
        return bool(points_in_polygon(np.array([[x, y]]), poly)[0])

    def _update_hazards(self) -> None:
        if not self._hazard_boxes:
            return
        r = self._state[self._i_robot]
        x, y = float(r[1]), float(r[2])
        for k, (hid, _, _) in enumerate(self._hazard_boxes):
            inside = self._inside_hazard(k, x, y)
            if inside and not self._in_hazard[k]:
                entry = {"t": self.t, "id": hid, "x": x, "y": y}
                self.hazards.append(entry)
                self.all_hazards.append(entry)
            self._in_hazard[k] = inside

    def pop_hazards(self) -> list[dict[str, Any]]:
        """Hazard entries since the last call: {"t", "id", "x", "y"}."""
        out, self.hazards = self.hazards, []
        return out

    # ---------------------------------------------------------------------------------------------
    # Contacts and bumpers
    # ---------------------------------------------------------------------------------------------
    def _on_robot_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        """pymunk separate callback: one contact of the robot fewer (see bumpers)."""
        self._touching -= 1

    def _on_robot_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        """pymunk begin callback: record the robot's new contact once, with its impact speed."""
        self._touching += 1
        a, b = arbiter.shapes
        robot_shape, other = (a, b) if a is self._robot_shape else (b, a)
        kind, ident = self._labels.get(other, (int(data), "?"))
        n = arbiter.normal
        va, vb = robot_shape.body.velocity, other.body.velocity
        speed = abs((va.x - vb.x) * n.x + (va.y - vb.y) * n.y)
        pts = arbiter.contact_point_set.points
        if pts:
            c = pts[0].point_a if a is self._robot_shape else pts[0].point_b
            cx, cy = float(c.x), float(c.y)
        else:
            cx, cy = float(self._robot.position.x), float(self._robot.position.y)
        # Who moved into whom: each body's velocity toward the other along the line from the robot's centre
        # to the contact point, at the instant before the impact is resolved (ground truth for bench/colli).
        rx, ry = float(robot_shape.body.position.x), float(robot_shape.body.position.y)
        ux, uy = cx - rx, cy - ry
        un = math.hypot(ux, uy)
        ux, uy = (ux / un, uy / un) if un > 1e-9 else (float(n.x), float(n.y))
        robot_toward = float(va.x * ux + va.y * uy)
        th = float(robot_shape.body.angle)
        robot_v = float(va.x * math.cos(th) + va.y * math.sin(th))       # forward speed (< 0: pushed back)
        other_toward = float(-(vb.x * ux + vb.y * uy))
        contact = {"t": self._t_contact, "what": KIND_NAMES[kind], "id": ident, "speed": float(speed),
                   "x": cx, "y": cy, "robot_toward": robot_toward, "other_toward": other_toward, "robot_v": robot_v}
        self.contacts.append(contact)
        self.all_contacts.append(contact)

    def pop_contacts(self) -> list[dict[str, Any]]:
        """The robot's new contacts since the last call: {"t", "what", "id", "speed", "x", "y", "robot_toward",
        "other_toward", "robot_v"} (each body's speed toward the other at the impact and the robot's forward
        speed, m/s)."""
        out, self.contacts = self.contacts, []
        return out

    def bumpers(self) -> np.ndarray:
        """Which tactile segments touch something now (segment k centred at k * 360° / count, robot frame)."""
        count = self.profile.bumpers.count
        out = np.zeros(count, dtype=bool)
        if self._touching <= 0:      # no arbiter began without separating: the robot's list is empty
            return out
        body = self._robot
        r = self._state[self._i_robot]          # the body's position and angle as the last step left them
        x, y, th = float(r[1]), float(r[2]), float(r[0])
        width = 2.0 * math.pi / count

        def visit(arbiter: pymunk.Arbiter) -> None:
            mine = arbiter.shapes[0] is self._robot_shape
            for cp in arbiter.contact_point_set.points:
                if cp.distance > TOUCH_DISTANCE:
                    continue
                q = cp.point_a if mine else cp.point_b
                ang = math.atan2(q.y - y, q.x - x) - th
                out[int(round(ang / width)) % count] = True

        body.each_arbiter(visit)
        return out

    # ---------------------------------------------------------------------------------------------
    # Truth and sensor geometry
    # ---------------------------------------------------------------------------------------------
    def pose(self) -> tuple[float, float, float]:
        """truth()["pose"] alone (the sensors' pose each scan, without the rest of the truth)."""
        r = self._state[self._i_robot]
        return float(r[1]), float(r[2]), float((r[0] + math.pi) % (2 * math.pi) - math.pi)

    def truth(self) -> dict[str, Any]:
        """Ground truth for tests and statistics only: pose, actual v and w, people, stools, odometer, t."""
        r = self._state[self._i_robot]
        x, y, th = self.pose()
        c, s = math.cos(r[0]), math.sin(r[0])
        return {
            "t": self.t,
            "pose": (x, y, th), "x": x, "y": y, "theta": th,
            "v": float(r[3] * c + r[4] * s), "w": float(r[5]),
            "visitors": self._state[self._i_vis, 1:3].copy() if len(self._i_vis) else np.zeros((0, 2)),
            "behaviours": self.crowd.behaviour_names(),
            "stools": self._state[self._i_stools, 1:3].copy() if len(self._i_stools) else np.zeros((0, 2)),
            "stool_ids": list(self.stool_ids),
            "odometer": self._odometer,
        }

    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Dynamic circles for the sensors: (circles (K, 3) cx cy r, classes (K,) PERSON/STOOL, ids (K,)).

        ids index the visitors for PERSON and `stool_ids` for STOOL. The arrays are reused and
        updated in place on every call: copy them to keep a snapshot.
        """
        n = len(self._i_vis)
        if n:
            self._circles[:n, 0:2] = self._state[self._i_vis, 1:3]
        if len(self._i_stools):
            self._circles[n:, 0:2] = self._state[self._i_stools, 1:3]
        return self._circles, self._circle_cls, self._circle_ids

    # ---------------------------------------------------------------------------------------------
    # Interventions: kidnap, visitors, stools
    # ---------------------------------------------------------------------------------------------
    def _static_overlap(self, x: float, y: float, radius: float) -> str | None:
        """Name of a static solid a disc at (x, y) would overlap, or None."""
        probe = pymunk.Circle(pymunk.Body(body_type=pymunk.Body.KINEMATIC), radius)
        probe.body.position = (x, y)
        probe.filter = _STATIC_ONLY
        probe.cache_bb()
        for hit in self._space.shape_query(probe):
            label = self._labels.get(hit.shape)
            if label is not None and label[0] in (WALL, EXHIBIT, GLASS, PLATE):
                return f"{KIND_NAMES[label[0]]} {label[1]!r}"
        return None

    def _any_overlap(self, x: float, y: float, radius: float) -> bool:
        probe = pymunk.Circle(pymunk.Body(body_type=pymunk.Body.KINEMATIC), radius)
        probe.body.position = (x, y)
        probe.cache_bb()
        return bool(self._space.shape_query(probe))

    def _check_inside(self, what: str, x: float, y: float) -> None:
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"{what}: expected finite coordinates, got ({x!r}, {y!r})")
        x0, y0, x1, y1 = self.museum.bounds
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise ValueError(f"{what}: expected a position inside the museum's bounds "
                             f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}], got ({x:.2f}, {y:.2f})")

    def kidnap(self, x: float, y: float, theta: float) -> None:
        """Teleport the robot (velocities zero, encoders do not count it); refuses a pose inside a solid."""
        self._check_inside("kidnap", x, y)
        if not math.isfinite(theta):
            raise ValueError(f"kidnap: expected a finite theta, got {theta!r}")
        hit = self._static_overlap(x, y, self.profile.radius)
        if hit is not None:
            raise ValueError(f"kidnap: the robot (radius {self.profile.radius:g} m) at ({x:.2f}, {y:.2f}) "
                             f"would overlap {hit}; choose a free pose")
        body = self._robot
        body.position = (x, y)
        body.angle = float(theta)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self._space.reindex_shapes_for_body(body)
        self._v_set = self._w_set = 0.0
        self._drive[:] = 0.0
        self._make_room(x, y)
        self._read_state()
        self._prev_pose = self._robot_pose_raw()

    def _make_room(self, x: float, y: float) -> None:
        """Move visitors and stools out from under a teleported robot, to a free spot just beside it."""
        movers = [(b, float(self.crowd.radius[i])) for i, b in enumerate(self._vis_bodies)]
        movers += [(b, float(self._stool_radius[s])) for s, b in enumerate(self._stool_bodies)
                   if self._carrier[s] < 0]
        rr = self.profile.radius
        for body, rad in movers:
            dx, dy = body.position.x - x, body.position.y - y
            d = math.hypot(dx, dy)
            if d >= rr + rad:
                continue
            ux, uy = (dx / d, dy / d) if d > 1e-9 else (1.0, 0.0)
            for k in range(16):
                a = math.atan2(uy, ux) + (k + 1) // 2 * (1 if k % 2 else -1) * math.pi / 8
                px, py = x + math.cos(a) * (rr + rad + 0.05), y + math.sin(a) * (rr + rad + 0.05)
                if self._static_overlap(px, py, rad) is None:
                    body.position = (px, py)
                    body.velocity = (0.0, 0.0)
                    self._space.reindex_shapes_for_body(body)
                    break

    def set_visitors(self, count: int, mix: dict[str, float] | None = None) -> None:
        """Replace the crowd: `count` visitors by behaviour fractions `mix`, spawned on free floor."""
        counts_from_mix(count, mix)
        for s in np.flatnonzero(self._carrier >= 0):
            self._put_down(int(s), *self._vis_bodies[self._carrier[s]].position)
        self._pending_drops = []
        if self._vis_bodies:
            self._space.remove(*self._vis_bodies, *self._vis_shapes)
            for sh in self._vis_shapes:
                self._labels.pop(sh, None)
        rng = self._crowd_seed_rng.spawn(1)[0]
        crowd = Crowd(self.museum, self._nav, self._fields, count, mix, rng, self.visitor_params, self.t)
        robot_xy = (self._robot.position.x, self._robot.position.y)
        stools = np.array([b.position for b in self._stool_bodies], dtype=np.float64).reshape(-1, 2)
        pos = crowd.spawn_points(stools, self._stool_radius, robot_xy)
        self._vis_bodies, self._vis_shapes = [], []
        for i in range(crowd.n):
            body = pymunk.Body(float(crowd.mass[i]), math.inf)
            body.position = (float(pos[i, 0]), float(pos[i, 1]))
            shape = pymunk.Circle(body, float(crowd.radius[i]))
            shape.friction = 0.4
            shape.elasticity = 0.0
            shape.filter = pymunk.ShapeFilter(categories=_CAT_PERSON)
            self._add_shape(shape, PERSON, str(i))
            self._vis_bodies.append(body)
            self._vis_shapes.append(shape)
        if crowd.n:
            self._space.add(*self._vis_bodies, *self._vis_shapes)
        self.crowd = crowd
        self._index_bodies()

    def move_visitor(self, i: int, x: float, y: float) -> None:
        """Teleport visitor i (tests: a scripted walker starts here); refuses unknown indices and solid spots."""
        if not (isinstance(i, int | np.integer) and 0 <= i < len(self._vis_bodies)):
            raise ValueError(f"move_visitor: expected a visitor index in [0, {len(self._vis_bodies)}), got {i!r}")
        self._check_inside("move_visitor", x, y)
        body = self._vis_bodies[i]
        hit = self._static_overlap(x, y, float(self._vis_shapes[i].radius))
        if hit is not None:
            raise ValueError(f"move_visitor: visitor {i} at ({x:.2f}, {y:.2f}) would overlap {hit}")
        body.position = (float(x), float(y))
        body.velocity = (0.0, 0.0)
        self._space.reindex_shapes_for_body(body)
        self._read_state()

    def move_stool(self, stool_id: str, x: float, y: float) -> None:
        """Teleport a stool (a carried one is taken from its carrier); refuses unknown ids and solid spots."""
        if stool_id not in self.stool_ids:
            raise ValueError(f"move_stool: expected one of the stools {list(self.stool_ids)}, "
                             f"got {stool_id!r}")
        self._check_inside("move_stool", x, y)
        s = self.stool_ids.index(stool_id)
        hit = self._static_overlap(x, y, float(self._stool_radius[s]))
        if hit is not None:
            raise ValueError(f"move_stool: stool {stool_id!r} at ({x:.2f}, {y:.2f}) would overlap {hit}")
        self._put_down(s, x, y)
        self._pending_drops = [a for a in self._pending_drops if a.stool != s]
        self._read_state()

    def _put_down(self, s: int, x: float, y: float) -> None:
        c = int(self._carrier[s])
        if c >= 0:
            self.crowd.carry[c] = -1
            self._n_carried -= 1
        self._carrier[s] = -1
        body = self._stool_bodies[s]
        body.position = (float(x), float(y))
        body.velocity = (0.0, 0.0)
        self._stool_shapes[s].filter = pymunk.ShapeFilter(categories=_CAT_STOOL)
        self._space.reindex_shapes_for_body(body)

    def _apply_actions(self, actions: list[Action]) -> None:
        """Stools picked up by wanderers and put down within reach of the exhibit they walked to."""
        for a in actions:
            if a.kind == "pick" and self._carrier[a.stool] < 0 and self.crowd.carry[a.visitor] < 0:
                self._carrier[a.stool] = a.visitor
                self._n_carried += 1
                self.crowd.carry[a.visitor] = a.stool
                self._stool_shapes[a.stool].filter = _NO_COLLISION
                pos = self._vis_bodies[a.visitor].position
                self.stool_log.append({"t": self.t, "action": "pick", "stool": self.stool_ids[a.stool],
                                       "visitor": a.visitor, "x": pos.x, "y": pos.y, "exhibit": None})
            elif a.kind == "drop":
                self._pending_drops.append(a)
        still = []
        for a in self._pending_drops:
            if self._carrier[a.stool] != a.visitor:
                continue
            if not self._drop_near(a):
                still.append(a)
        self._pending_drops = still
        self._read_state()

    def _drop_near(self, a: Action) -> bool:
        """Put a carried stool down beside its carrier, on the side nearest the exhibit, if there is room."""
        v = self._vis_bodies[a.visitor].position
        rad = float(self._stool_radius[a.stool])
        reach = float(self.crowd.radius[a.visitor]) + rad + 0.05
        cands = [(v.x + reach * math.cos(k * math.pi / 4), v.y + reach * math.sin(k * math.pi / 4))
                 for k in range(8)]
        if a.exhibit >= 0:
            cands.sort(key=lambda c: self.crowd.exhibit_distance(np.array(c), a.exhibit))
        for cx, cy in cands:
            if self._any_overlap(cx, cy, rad):
                continue
            if self._space.segment_query_first((v.x, v.y), (cx, cy), rad, _STATIC_ONLY) is not None:
                continue  # never through a wall
            self._put_down(a.stool, cx, cy)
            self.stool_log.append({
                "t": self.t, "action": "drop", "stool": self.stool_ids[a.stool], "visitor": a.visitor,
                "x": cx, "y": cy, "exhibit": self.crowd.fields.ids[a.exhibit] if a.exhibit >= 0 else None})
            return True
        return False


class _BatchCall:
    """pymunk.batch.get_space_bodies / set_space_bodies for one space, fields and buffer, prepared once: each
    call of those allocates its C arguments anew, which cost as much as the physics of a substep. The same
    C iterator runs over the same records (pymunk.batch's own, of the pinned pymunk version)."""

    def __init__(self, space: pymunk.Space, fields: pb.BodyFields, buffer: pb.Buffer, iterator: str) -> None:
        from pymunk._chipmunk import ffi, lib

        self._lib, self._space, self._buffer = lib, space._space, buffer
        self._data = ffi.new("pmBatchedData *")
        self._data.fields = fields.value
        self._data.floatArray = buffer._float_arr
        self._data.intArray = buffer._int_arr
        self._iterator = ffi.addressof(lib, iterator)

    def get(self) -> None:
        """Append every body's record to the buffer, from its start (the buffer is cleared first)."""
        self._buffer._float_arr.num = 0
        self._buffer._int_arr.num = 0
        self._lib.cpSpaceEachBody(self._space, self._iterator, self._data)

    def set(self) -> None:
        """Apply the buffer's records to the bodies (native order)."""
        arr = self._buffer._float_arr
        num = arr.num
        arr.num = 0
        self._lib.cpSpaceEachBody(self._space, self._iterator, self._data)
        arr.num = num


# --------------------------------------------------------------------------------------------------
# Geometry helpers and the force kernel
# --------------------------------------------------------------------------------------------------

def _convex_parts(poly: np.ndarray) -> list[np.ndarray]:
    """A polygon as convex pieces for pymunk (itself if convex, else an ear-clipping triangulation)."""
    p = poly if signed_area(poly) > 0 else poly[::-1]
    d = np.roll(p, -1, axis=0) - p
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    if (cross >= -1e-12).all():
        return [p]
    idx = list(range(len(p)))
    tris = []
    while len(idx) > 3:
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = p[i0], p[i1], p[i2]
            if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) <= 1e-12:
                continue
            others = [p[j] for j in idx if j not in (i0, i1, i2)]
            if others and points_in_polygon(np.array(others), np.array([a, b, c])).any():
                continue
            tris.append(np.array([a, b, c]))
            del idx[k]
            break
        else:
            break  # degenerate remainder: give up on it
    if len(idx) == 3:
        tris.append(p[idx])
    return tris


@numba.njit(cache=True)
def _forces(state, ir, drive, v_set, w_set, mass, moment, acc_t, acc_r, grip, h, iv, v_des, vmass, vacc, tau,
            istool, smass, sfric, carrier, out):
    """Force and torque on every body for one substep of length h (records in pymunk's native order).

    Robot: the drive's velocities (v, w) ramp toward the set-points by at most acc * h (the torque
    limit, §4.1) and may not run ahead of a held-up body by more than DRIVE_SLACK; the body follows
    them with forces bounded by DRIVE_HEADROOM * mass * acc, and the wheels' grip kills sideways
    slip up to `grip`. Visitors: a bounded force toward their desired velocity. Stools: floor friction.
    """
    out[:] = 0.0
    th, vx, vy, w = state[ir, 0], state[ir, 3], state[ir, 4], state[ir, 5]
    c, s = math.cos(th), math.sin(th)
    v_along = vx * c + vy * s
    v_lat = -vx * s + vy * c
    vd = min(max(drive[0], v_along - DRIVE_SLACK), v_along + DRIVE_SLACK)
    wd = min(max(drive[1], w - DRIVE_SLACK), w + DRIVE_SLACK)
    vd += min(max(v_set - vd, -acc_t * h), acc_t * h)
    wd += min(max(w_set - wd, -acc_r * h), acc_r * h)
    drive[0], drive[1] = vd, wd
    f_max, t_max = DRIVE_HEADROOM * mass * acc_t, DRIVE_HEADROOM * moment * acc_r
    f_along = min(max(mass * (vd - v_along) / h, -f_max), f_max)
    f_lat = min(max(-mass * v_lat / h, -mass * grip), mass * grip)
    out[ir * 3] = f_along * c - f_lat * s
    out[ir * 3 + 1] = f_along * s + f_lat * c
    out[ir * 3 + 2] = min(max(moment * (wd - w) / h, -t_max), t_max)
    for i in range(iv.shape[0]):
        k = iv[i]
        fx = vmass[i] * (v_des[i, 0] - state[k, 3]) / tau
        fy = vmass[i] * (v_des[i, 1] - state[k, 4]) / tau
        fn = math.hypot(fx, fy)
        fmax = vmass[i] * vacc
        if fn > fmax:
            fx, fy = fx * fmax / fn, fy * fmax / fn
        out[k * 3] = fx
        out[k * 3 + 1] = fy
    for j in range(istool.shape[0]):
        if carrier[j] >= 0:
            continue
        k = istool[j]
        fx = -smass * state[k, 3] / h
        fy = -smass * state[k, 4] / h
        fn = math.hypot(fx, fy)
        fmax = smass * sfric
        if fn > fmax:
            fx, fy = fx * fmax / fn, fy * fmax / fn
        out[k * 3] = fx
        out[k * 3 + 1] = fy
