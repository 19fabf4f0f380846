"""Reaction to people (paper §5.3), as far as collision avoidance takes part in it.

Readings the CAD map does not explain are "most likely a person". Behaviour (1), "slowing the robot down
so as to avoid a collision": unexpected laser points are grouped into people, each followed from cycle to
cycle in the odometry frame (smooth and local, unlike the map pose), which gives its velocity; the robot
drives no faster than lets it stop short of every person ahead even if they keep walking toward it (speed
and separation monitoring). A visitor who backs off before the robot as fast as it drives costs nothing
beyond the DWA's own stopping rule; one hurrying toward it stops it early.
People who press on the robot are braced against: a synchro drive is pushed easily along its wheels and
hardly across them, so pushed toward the operational boundary (visitors who try to push it toward the
staircase), it turns its wheels across the push and holds that heading. Pushed anywhere else it is in
someone's way: standing still with people pressing on it, it makes way (drives away from them a while).
Pure: arrays in, decisions out; the watch keeps last cycle's people and the brace it holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from services.colli import core, kernels
from services.colli.core import DwaParams, KnownSolids, Obstacles, VirtualReadings
from shared.geometry import angle_diff, normalize_angle, transform_points
from shared.people import PeopleParams, cluster_endpoints, match_nearest, split_labels


def press_bearing(obstacles: Obstacles, params: DwaParams) -> float | None:
    """The bearing (robot frame) people press the robot from: real readings within params.press of the
    rim, averaged on the circle; None if nothing presses on it."""
    real = obstacles.kind <= core.TACTILE
    xy = obstacles.xy[real]
    pressing = np.hypot(xy[:, 0], xy[:, 1]) <= params.radius + params.press
    if not pressing.any():
        return None
    a = np.arctan2(xy[pressing, 1], xy[pressing, 0])
    return math.atan2(float(np.sin(a).sum()), float(np.cos(a).sum()))


def brace_heading(push_from: float, readings: VirtualReadings | None, params: DwaParams) -> float:
    """The heading (robot frame) that turns the wheels across a push from `push_from` (§5.3).

    A synchro drive is pushed easily along its wheels and hardly across them. Of the two headings across
    the push, the one leading away from a nearby operational boundary, else the one needing less turn.
    """
    options = (push_from + math.pi / 2, push_from - math.pi / 2)
    if readings is not None:
        near = readings.boundary < min(params.brace, readings.max_range)
        if near.any():
            b = readings.angles[near]
            toward = math.atan2(float(np.sin(b).sum()), float(np.cos(b).sum()))
            return float(normalize_angle(min(options, key=lambda h: math.cos(h - toward))))
    return float(normalize_angle(max(options, key=lambda h: math.cos(h))))


def boundary_near(readings: VirtualReadings | None, params: DwaParams) -> bool:
    """Whether the operational boundary is within params.brace of the robot."""
    return readings is not None and bool((readings.boundary < min(params.brace, readings.max_range)).any())


def stop_short_speed(nearest: np.ndarray, velocity: np.ndarray, params: DwaParams) -> float:
    """The highest speed from which the robot still stops short of every person ahead, should each keep
    walking toward it (speed and separation monitoring; §5.3 behaviour 1: slow down to avoid a collision).

    nearest (M, 2): each person's point nearest the robot; velocity (M, 2): their velocities; robot frame.
    Driving at v, the robot covers d(v) = v T + v^2 / 2a straight ahead before it stands (reaction T, braking
    at brake_factor of the torque limit) while a person closing on its centre at c (>= 0) walks c (T + v / a).
    The robot's own travel brings a person at (x, y) no nearer than |y| (the point beside its line it passes):
    the distance left, min over s in [0, d(v)] of |(x - s, y)|, less what the person walks, must keep
    people_margin beyond the rim. So a person beside the robot's way limits it only by walking toward it, and
    one straight ahead as before: (v T + v^2 / 2a) + c (T + v / a) <= g - margin. A person already within the
    margin stops the robot, unless its line passes them no more than touch_tolerance nearer than now (as
    effective_radius lets the safety check): driving on past someone standing close beside stays possible.
    Whoever stands or walks away ahead may stop and come back: each closes at people_turn cos^2(bearing) at
    least, so a robot that follows a walker closely stops short should they turn round, one passing close
    to a person ahead slows, and nobody straight beside it is held by this.
    Only people within people_cone of straight ahead and people_slow of the rim count: the robot does not
    drive into the others.
    """
    p = np.asarray(nearest, dtype=np.float64).reshape(-1, 2)
    u = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
    if not len(p):
        return math.inf
    rho = np.maximum(np.hypot(p[:, 0], p[:, 1]), 1e-9)
    cos_b = p[:, 0] / rho
    gap = rho - params.radius
    ahead = (cos_b >= math.cos(params.people_cone)) & (gap < params.people_slow)
    if not ahead.any():
        return math.inf
    x, y, rho, gap = p[ahead, 0], np.abs(p[ahead, 1]), rho[ahead], gap[ahead]
    closing = np.maximum(0.0, -(u[ahead, 0] * p[ahead, 0] + u[ahead, 1] * p[ahead, 1]) / rho)
    a, t = params.brake_factor * params.acc_trans, params.reaction
    # the nearest the centre may come: the margin beyond the rim; for a person already within it, a little
    # nearer than now if the robot's line passes them (never nearer than that), else nowhere nearer
    inside = gap < params.people_margin
    passing = y >= rho - params.touch_tolerance
    keep = np.where(inside, rho - params.touch_tolerance, params.radius + params.people_margin)

    # Whoever stands or walks away ahead may turn round: they close at people_turn at least, the more the
    # straighter ahead they are (cos^2 of the bearing: half of it at 45 degrees, none beside).
    closing = np.maximum(closing, params.people_turn * cos_b[ahead] ** 2)

    # left() falls with v: bisection per person between 0 and a speed beyond any the robot drives (48 steps;
    # kernels.stop_short_speeds)
    return float(kernels.stop_short_speeds(np.ascontiguousarray(x), np.ascontiguousarray(y), closing, keep,
                                           inside & ~passing, t, a, 4.0 * params.v_max, 48))


def nearest_person(points: np.ndarray, params: DwaParams) -> float:
    """Distance from the robot's rim to the nearest person ahead (x > 0, within params.people_corridor of
    the line ahead: in the way or about to step into it), inf if none."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ahead = p[(p[:, 0] > 0) & (np.abs(p[:, 1]) <= params.people_corridor)]
    if not len(ahead):
        return math.inf
    return float(max(np.hypot(ahead[:, 0], ahead[:, 1]).min() - params.radius, 0.0))


def way_to_target_blocked(people_xy: np.ndarray, target: np.ndarray, params: DwaParams) -> bool:
    """Whether people stand in the straight way toward `target` (robot frame): a person point (N, 2, robot
    frame) ahead of the centre along that way, within its first params.yield_clear metres (and the room),
    and nearer the line than the robot's radius and people_margin (driving along it the robot would come
    within the margin of them; stop_short_speed's rule). People behind or beside do not block it. §5.3: it
    makes way while they block it, and goes on as soon as they step aside (at its horn, say)."""
    q = np.asarray(people_xy, dtype=np.float64).reshape(-1, 2)
    t = np.asarray(target, dtype=np.float64).ravel()
    n = math.hypot(float(t[0]), float(t[1]))
    if not len(q) or n < 1e-9:
        return False
    d = t / n
    room = params.radius + params.people_margin
    along = q[:, 0] * d[0] + q[:, 1] * d[1]
    perp = np.abs(q[:, 1] * d[0] - q[:, 0] * d[1])
    return bool(((along > 0.0) & (along <= params.yield_clear + room) & (perp < room)).any())


def swept_people(xy: np.ndarray, labels: np.ndarray, velocity: np.ndarray, horizon: float, v_robot: float,
                 params: DwaParams) -> Obstacles:
    """Where walking people will be over the next `horizon` seconds (§5.3: predict, do not only react):
    each person's points (xy (N, 2) robot frame, labels (N,) into velocity (M, 2) robot frame) moved along
    their velocity every params.predict_step up to the horizon (the robot's stopping time), as obstacle
    points of kind PREDICTED with the personal space kept at v_robot (DwaParams.personal_space_at). People
    slower than params.predict_noise stand (their points are there already), motion in the robot's direction of
    travel is left out (escorts walk along with it) and speeds are capped at params.predict_speed. Whether a
    person walks is told by their whole speed: a walker pacing beside the robot and drifting in toward it
    drifts slower than the noise, but is swept along that drift.
    Positions within half the robot's radius of its centre are left out: they would rule out every
    motion, escape included."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    u = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
    lab = np.asarray(labels, dtype=np.int64).ravel()
    if not len(xy) or not len(u) or horizon <= 0:
        return Obstacles.empty()
    # The robot drives forward: what people walk in its direction (ahead of it: away; beside or behind it:
    # along with it, as escorts do) brings nobody into its way. Their motion toward it and across stays.
    walks = np.hypot(u[:, 0], u[:, 1]) >= params.predict_noise
    u = np.column_stack([np.minimum(u[:, 0], 0.0), u[:, 1]])
    speed = np.hypot(u[:, 0], u[:, 1])
    u = u * (np.minimum(speed, params.predict_speed) / np.maximum(speed, 1e-9))[:, None]
    walks &= speed > 0.0            # walking only in the robot's direction of travel: never in its way
    # Each person's outline by three points (its ends and the point nearest the robot; they are a person's
    # width apart at most, and swept along they cover the way the person takes): fewer points to check.
    order = np.lexsort((np.hypot(xy[:, 0], xy[:, 1]), lab))
    keep = np.zeros(len(xy), dtype=bool)
    keep[np.unique(lab, return_index=True)[1]] = True                           # first in scan order
    keep[len(lab) - 1 - np.unique(lab[::-1], return_index=True)[1]] = True       # last
    keep[order[np.concatenate(([True], np.diff(lab[order]) != 0))]] = True                   # nearest the robot
    xy, lab = xy[keep], lab[keep]
    walking = walks[lab]
    if not walking.any():
        return Obstacles.empty()
    taus = np.arange(1, int(math.floor(horizon / params.predict_step + 1e-9)) + 1) * params.predict_step
    if taus.size == 0 or taus[-1] < horizon - 1e-9:
        taus = np.append(taus, horizon)
    base, vel = xy[walking], u[lab[walking]]
    pts = (base[None, :, :] + taus[:, None, None] * vel[None, :, :]).reshape(-1, 2)
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.5 * params.radius]
    r = params.obstacle_radius + params.personal_space_at(pts, v_robot)
    return Obstacles(np.ascontiguousarray(pts), r, np.full(len(pts), core.PREDICTED, np.uint8))


@dataclass
class PeopleView:
    """What the watch makes of one cycle: which obstacle points are people, the nearest person ahead (rim
    distance), the speed that stops short of every person (stop_short_speed), a brace target against a push
    toward the boundary and a target that makes way for people pressing on a stationary robot (or None)."""

    is_person: np.ndarray
    people_dist: float
    people_v: float
    brace_target: np.ndarray | None
    make_way: np.ndarray | None = None
    predicted: Obstacles = field(default_factory=Obstacles.empty)   # swept_people: where walkers will be
    unexpected: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # laser points no solid explains
    moved: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # per point: of a person who moved
    explained: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # laser points a solid explains


@dataclass
class PeopleWatch:
    """Unexpected readings, the people they make and how they move, and the brace against pushes (§5.3)."""

    known: KnownSolids
    params: DwaParams
    unexpected_m: float = 0.3           # a reading this far from every known solid is unexpected
    group_gap: float = 0.2              # m between consecutive laser points of two different people
    person_width: float = PeopleParams.person_width   # m: a wider group is people side by side (split)
    max_speed: float = 2.0              # m/s: a faster "person" is a new one (two people merged or parted)
    smoothing: float = 0.5              # share of the last velocity estimate kept each cycle
    brace_enabled: bool = True
    predict: bool = True                # sweep walking people over the stopping time (swept_people)
    brace: float | None = None          # the odometry-frame heading held against a push
    brace_until: float = -math.inf
    braces: int = 0
    still_since: float = 0.0            # since when the robot has stood still with people pressing on it
    yield_heading: float | None = None  # the odometry-frame heading it makes way along
    yield_until: float = -math.inf
    yields: int = 0
    moved_speed: float = 0.4            # m/s: a track once this fast is a person, never an obstacle that stays put
    # last cycle's people: time, centroids and velocities in the odometry frame, whether each has moved, and
    # whether each has a velocity yet (seen twice)
    _prev: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] = field(
        default=(-math.inf, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)),
        repr=False)
    moved: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)   # per person now

    def unexpected_mask(self, obstacles: Obstacles, pose: np.ndarray | None) -> np.ndarray:
        """Which obstacle points are real readings no solid of the CAD map explains, given the map pose."""
        mask = np.zeros(len(obstacles), dtype=bool)
        real = np.flatnonzero(obstacles.kind <= core.TACTILE)
        if pose is None or not len(real):
            return mask
        mask[real] = self.known.unexpected_from(pose, obstacles.xy[real], self.unexpected_m)
        return mask

    def unexpected(self, obstacles: Obstacles, pose: np.ndarray | None) -> Obstacles:
        """The real readings (robot frame) that no solid of the CAD map explains, given the pose."""
        m = self.unexpected_mask(obstacles, pose)
        return Obstacles(obstacles.xy[m], obstacles.radius[m], obstacles.kind[m])

    def track(self, now: float, laser_xy: np.ndarray, odom: tuple | None) -> tuple[np.ndarray, np.ndarray]:
        """People from unexpected laser points (robot frame, scan order): each one's point nearest the
        robot and velocity (M, 2 each, robot frame), followed from last cycle in the odometry frame."""
        nearest, vel, _ = self.track_labelled(now, laser_xy, odom)
        return nearest, vel

    def track_labelled(self, now: float, laser_xy: np.ndarray, odom: tuple | None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """track(), and which person (N,) each point belongs to."""
        xy = np.asarray(laser_xy, dtype=np.float64).reshape(-1, 2)
        # shared.people: one grouping of endpoints, groups wider than a person split into people
        labels = split_labels(xy, cluster_endpoints(xy, self.group_gap), self.person_width)
        m = int(labels.max()) + 1 if len(labels) else 0
        count = np.bincount(labels, minlength=m)
        centroid = np.column_stack([np.bincount(labels, xy[:, 0], m), np.bincount(labels, xy[:, 1], m)]
                                   ).astype(np.float64).reshape(m, 2)
        centroid /= np.maximum(count, 1)[:, None]
        # each person's point nearest the robot: the first of each label, ordered by label then distance
        order = np.lexsort((np.hypot(xy[:, 0], xy[:, 1]), labels))
        first = (np.flatnonzero(np.concatenate(([True], np.diff(labels[order]) != 0))) if m
                 else np.zeros(0, dtype=np.int64))
        nearest = xy[order[first]]
        vel = np.zeros((m, 2))
        moved = np.zeros(m, dtype=bool)
        timed = np.zeros(m, dtype=bool)
        if odom is None:
            self._prev = (-math.inf, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=bool),
                          np.zeros(0, dtype=bool))
            self.moved = moved
            return nearest, vel, labels
        world = transform_points(odom, centroid)
        prev_t, prev_c, prev_v, prev_moved, prev_timed = self._prev
        dt = now - prev_t
        if 0.0 < dt <= 1.0 and len(prev_c):
            # Each person is looked for where their track says they are now (constant velocity), not where
            # they were: a walker beside a fast robot moves 0.2 m a cycle.
            pred = prev_c + prev_v * dt
            gate = self.max_speed * dt
            j = match_nearest(pred, world, gate)
            ok = j >= 0
            measured = (world[ok] - prev_c[j[ok]]) / dt
            # A track's first velocity is its first measurement: smoothed with the 0 it started from, a walker
            # would be half as fast as they are for a cycle and three quarters for the next (two cycles late).
            keep = np.where(prev_timed[j[ok]], self.smoothing, 0.0)[:, None]
            vel[ok] = keep * prev_v[j[ok]] + (1.0 - keep) * measured
            moved[ok] = prev_moved[j[ok]]
            timed[ok] = True
            # A group that parts (two people who walked as one cluster), or a person the nearest-first
            # matching gave away to a neighbour, is no new person standing still: they walk on as the
            # track nearest their position did.
            lost = np.flatnonzero(~ok)
            if len(lost):
                d = np.hypot(world[lost, None, 0] - pred[None, :, 0], world[lost, None, 1] - pred[None, :, 1])
                k = np.argmin(d, axis=1)
                near = d[np.arange(len(lost)), k] <= gate
                vel[lost[near]] = prev_v[k[near]]
                moved[lost[near]] = prev_moved[k[near]]
                timed[lost[near]] = prev_timed[k[near]]
        moved |= np.hypot(vel[:, 0], vel[:, 1]) >= self.moved_speed
        self.moved = moved
        self._prev = (now, world, vel.copy(), moved.copy(), timed)
        c, s = math.cos(odom[2]), math.sin(odom[2])
        return nearest, np.column_stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1]]), labels

    def update(self, now: float, obstacles: Obstacles, pose: np.ndarray | None, odom: tuple | None,
               v_odom: float, readings: VirtualReadings | None,
               labelled: np.ndarray | None = None, room: Callable[[float], float] | None = None,
               laser_far: np.ndarray | None = None, target: np.ndarray | None = None) -> PeopleView:
        """One cycle. obstacles: every point, robot frame; pose: the robot's map pose now; odom: its odometry
        pose now; v_odom: its measured speed; labelled: points (robot frame) the
        localizer labelled as unexpected obstacles; room: how far the operational boundary lies along a
        robot-frame bearing (None: no boundary known, never braced); laser_far: the laser points (robot frame,
        scan order) out to the range people are watched at (None: the laser points among the obstacles);
        target: the point it steers for (robot frame), where making way would rather lead."""
        p = self.params
        mask = self.unexpected_mask(obstacles, pose)
        laser = obstacles.xy[mask & (obstacles.kind == core.LASER)]
        explained = np.zeros((0, 2))
        if laser_far is not None and pose is not None:
            far = np.asarray(laser_far, dtype=np.float64).reshape(-1, 2)
            if len(far):
                odd = self.known.unexpected_from(pose, far, self.unexpected_m)
                far, explained = far[odd], far[~odd]
        else:
            far = laser
        nearest, vel, labels = self.track_labelled(now, far, odom)
        shown = laser if labelled is None else np.vstack([laser, np.asarray(labelled, np.float64).reshape(-1, 2)])
        people = Obstacles(obstacles.xy[mask], obstacles.radius[mask], obstacles.kind[mask])
        brace = self._brace(now, people, odom, v_odom, readings, room)
        way = None if brace is not None else self._make_way(now, people, v_odom, target, room, odom)
        predicted = swept_people(far, labels, vel, p.stopping_time(v_odom), v_odom, p) if self.predict \
            else Obstacles.empty()
        return PeopleView(mask, nearest_person(shown, p), stop_short_speed(nearest, vel, p), brace, way, predicted,
                          far, self.moved[labels] if len(labels) else np.zeros(0, dtype=bool), explained)

    def _brace(self, now: float, people: Obstacles, odom: tuple | None, v_odom: float,
               readings: VirtualReadings | None, room: Callable[[float], float] | None) -> np.ndarray | None:
        """The brace target (robot frame) while visitors push the robot toward the operational boundary within
        params.brace_range along the push (room: that distance along a robot-frame bearing), driving it
        backwards or within params.brace of the boundary."""
        p = self.params
        if not self.brace_enabled or odom is None:
            return None
        push_from = press_bearing(people, p)
        # Pushed toward the boundary (the staircase beyond it): braced when it is driven back by the push or
        # already near the boundary; pushed anywhere else it may yield.
        ahead = room(push_from + math.pi) if push_from is not None and room is not None else math.inf
        if ahead < p.brace_range and (v_odom < -p.push_speed or ahead < p.brace):
            if self.brace is not None:
                # Follow the push as it turns, on the side chosen when the brace began.
                across = (push_from + math.pi / 2, push_from - math.pi / 2)
                rel = float(angle_diff(self.brace, odom[2]))
                self.brace = float(normalize_angle(odom[2] + min(across, key=lambda h: -math.cos(h - rel))))
            else:
                self.brace = float(normalize_angle(odom[2] + brace_heading(push_from, readings, p)))
                self.braces += 1
            self.brace_until = now + p.brace_hold
        if self.brace is None:
            return None
        if now > self.brace_until:
            self.brace = None
            return None
        rel = float(angle_diff(self.brace, odom[2]))
        return 3.0 * np.array([math.cos(rel), math.sin(rel)])

    def _make_way(self, now: float, people: Obstacles, v_odom: float, target: np.ndarray | None,
                  room: Callable[[float], float] | None = None, odom: tuple | None = None) -> np.ndarray | None:
        """A target (robot frame) away from people who press on a robot that has stood still for
        params.yield_after seconds while they stand in its way to the target: walkers whose way it blocks
        cannot pass until it moves aside (§5.3's local detour when the way stays blocked); held for
        params.yield_hold seconds, or until nobody stands in the way to the target (way_to_target_blocked).
        target: where it wants to go (robot frame), or None (held for yield_hold). room: how far the
        operational boundary lies along a bearing
        (a hazard beyond it): it never makes way toward a boundary nearer than params.brace_range, which
        is where visitors who push it toward the staircase would have it go. odom: the odometry pose now; the
        way away is held in its frame (a target fixed to the turning robot would lead it round in circles)."""
        p = self.params
        if odom is None:
            self.yield_heading = None
            return None
        # Making way while nobody stands in its way to the target wastes the gap (a visitor who stepped aside
        # at the horn comes back); with no target it holds the way away for yield_hold.
        open_way = target is not None and not way_to_target_blocked(people.xy, target, p)
        if now <= self.yield_until and self.yield_heading is not None:
            if not open_way:
                rel = float(angle_diff(self.yield_heading, odom[2]))
                return 3.0 * np.array([math.cos(rel), math.sin(rel)])
            self.yield_until, self.still_since = -math.inf, now       # the way opened: on toward the target
        self.yield_heading = None
        push_from = press_bearing(people, p)
        if abs(v_odom) > p.pushed_speed or push_from is None or open_way:
            self.still_since = now
            return None
        if now - self.still_since < p.yield_after:
            return None
        # Away from the press or across it, whichever leads nearer the way it wants to go: a sidestep makes
        # way and progress at once.
        options = [h for h in (push_from + math.pi, push_from + math.pi / 2, push_from - math.pi / 2)
                   if room is None or room(h) >= p.brace_range]
        if not options:
            self.still_since = now
            return None
        tb = math.atan2(float(target[1]), float(target[0])) if target is not None else push_from + math.pi
        away = max(options, key=lambda h: math.cos(h - tb))
        self.yield_heading = float(normalize_angle(odom[2] + away))
        self.yield_until = now + p.yield_hold
        self.still_since = now + p.yield_hold
        self.yields += 1
        return 3.0 * np.array([math.cos(away), math.sin(away)])
