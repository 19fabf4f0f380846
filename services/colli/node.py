"""colli node: every 0.25 s, µDWA's velocity command on base.cmd and its evaluation on colli.state (§4.1).

In: laser.scan, sonar, ir, tactile, odom (current v, w and the odometry that carries older readings
and the belief to now), base.state, localize.belief (pose hypotheses for the virtual sensors),
localize.beams (readings labelled as people, §5.3) and plan.path (the target). Out: base.cmd every
cycle (except in manual mode, where the operator drives through the base) and colli.state.
Safety without the link (DESIGN §5): a stale pose, plan, laser or odometry brings the robot to a
controlled stop at the torque limits; it resumes by itself when the data return.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from services.colli import core
from services.colli.core import (
    INFRARED,
    SONAR,
    CadVirtualSensors,
    Decision,
    DwaParams,
    NoVirtualSensors,
    Obstacles,
    VirtualReadings,
    VirtualSensors,
)
from services.colli.people import PeopleView, PeopleWatch
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.geometry import angle_diff, compose, relative, transform_points
from shared.history import PoseEstimate, PoseHistory
from shared.messages import (
    BaseState,
    BeamLabels,
    Belief,
    BoundaryUpdate,
    ColliModeRequest,
    ColliState,
    LaserScan,
    Odometry,
    PlanPath,
    Pose,
    RangeScan,
    Tactile,
    TurnRequest,
    VelocityCommand,
)
from shared.museum import cad_map, load_museum, museum_path, outside_boundary
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT

Mode = Literal["guide", "web", "stop", "manual"]
MODES: tuple[str, ...] = ("guide", "web", "stop", "manual")
WEB_V_RANGE = (0.3, 0.5)          # §5.2: web users drive the robot slower than tours do
PERSON_LABEL = 2                  # localize.beams: "unexpected obstacle" (§3.1.7)


class ColliSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_COLLI_"
    side: Literal["onboard", "offboard"] = "onboard"
    period: float = Field(0.25, gt=0, le=2, description="s between decisions (§4.1.1: 0.25 s)")
    mode: Mode = "guide"
    guide_v_max: float = Field(0.8, gt=0, le=DEFAULT_ROBOT.v_max, description="m/s while guiding visitors")
    web_v_max: float = Field(0.4, ge=WEB_V_RANGE[0], le=WEB_V_RANGE[1], description="m/s under web control")
    virtual_sensors: bool = Field(True, description="µDWA; False: the purely sensor-based DWA (baseline)")
    boundary: bool = Field(True, description="the operational boundary as a virtual obstacle")
    virtual_visible: bool = Field(False, description="virtual sensors also for walls and exhibits")
    virtual_beams: int = Field(180, ge=8, le=720)
    confidence: float = Field(0.99, gt=0.5, lt=1.0, description="eq. 24: P(true distance > reading)")
    map_resolution: float = Field(0.05, ge=0.01, le=0.2, description="m per cell of the CAD map ray-traced")
    use_sonar: bool = True
    use_infrared: bool = True
    lookahead: float = Field(1.2, gt=0.2, le=5, description="m along the path to the target point")
    margin: float = Field(0.06, ge=0, le=0.5, description="m added to the robot's radius")
    boundary_clearance: float = Field(0.2, ge=0, le=1, description="m the centre keeps from the boundary")
    pose_slack: float = Field(0.075, ge=0, le=0.5, description="m: half the belief's cell (localize: 15 cm)")
    clearance_cap: float = Field(2.5, gt=0.5, le=6)
    heading_weight: float = Field(1.0, ge=0)
    clearance_weight: float = Field(0.1, ge=0)
    velocity_weight: float = Field(0.5, ge=0)
    belief_stale_s: float = Field(1.0, gt=0, description="older pose: controlled stop")
    plan_stale_s: float = Field(2.0, gt=0)
    laser_stale_s: float = Field(0.5, gt=0)
    odom_stale_s: float = Field(0.5, gt=0)
    beams_stale_s: float = Field(1.0, gt=0, description="older people labels are not used")
    brace_pushes: bool = Field(True, description="turn the wheels across people who push the robot (§5.3)")
    unexpected_m: float = Field(0.3, gt=0, le=2, description="laser points this far from any known solid: people")
    hold_path_s: float = Field(300.0, ge=0, le=3600, description="s to follow the last path when unreachable")
    route_switch_s: float = Field(3.0, ge=0, le=60, description="s a different route must be planned before it "
                                  "replaces the one followed (§5.3: a global detour after a few seconds)")
    route_tolerance: float = Field(1.0, gt=0, le=10, description="m: paths this close over route_length are one route")
    route_length: float = Field(3.0, gt=0, le=20, description="m of the followed path compared with a new one")
    people_slow: float = Field(3.5, gt=0, le=10, description="m from the rim: people ahead closer than this slow it")
    people_margin: float = Field(0.05, ge=0, le=1, description="m kept from a person beyond the stopping distance")
    people_cone: float = Field(88.0, gt=0, le=90, description="degrees either side of ahead people slow it")
    people_corridor: float = Field(0.8, gt=0, le=5, description="m either side of the way: the nearest person ahead")
    people_turn: float = Field(0.0, ge=0, le=2, description="m/s a person ahead may turn back toward the robot at")
    predict_people: bool = Field(True, description="walking people's positions over the stopping time are "
                                 "obstacles too (§5.3); False: only where they are now")
    passage_wait: bool = Field(True, description="when the planner finds no way and the route is blocked ahead, "
                               "wait before the blockage (and say why) instead of following the last path into it")
    people_space: float = Field(0.0, ge=0, le=1, description="m of personal space round people at a standstill")
    people_space_gain: float = Field(0.25, ge=0, le=2, description="m more personal space per m/s of speed")
    people_space_side: float = Field(0.5, ge=0, le=1, description="share of the speed's personal space kept "
                                                                  "beside the robot (none straight behind)")


SETTINGS = ColliSettings


class ModeError(core.ColliError):
    """A mode request that cannot be applied (unknown mode, speed out of the mode's range)."""

    code = "invalid_mode"


def _xyt(p: PoseEstimate | None) -> tuple[float, float, float] | None:
    return None if p is None else (p.x, p.y, p.theta)


class ColliNode(Node):
    name = "colli"

    def __init__(self, bus: Bus, clock: Clock, settings: ColliSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or ColliSettings()
        self.period = s.period
        self.robot = DEFAULT_ROBOT
        self.params = DwaParams(margin=s.margin, boundary_clearance=s.boundary_clearance, pose_slack=s.pose_slack,
                                dt=s.period,
                                reaction=s.period, clearance_cap=s.clearance_cap,
                                heading_weight=s.heading_weight, clearance_weight=s.clearance_weight,
                                velocity_weight=s.velocity_weight, people_slow=s.people_slow,
                                people_margin=s.people_margin, people_cone=math.radians(s.people_cone),
                                people_corridor=s.people_corridor, people_turn=s.people_turn,
                                people_space=s.people_space,
                                people_space_gain=s.people_space_gain, people_space_side=s.people_space_side)
        self.museum = load_museum(museum_path(s.museum))
        reach = self.params.clearance_cap + self.params.obstacle_radius
        cad = cad_map(self.museum, s.map_resolution)
        self.map_sensors = CadVirtualSensors.from_cad(cad, boundary=s.boundary, include_visible=s.virtual_visible,
                                                      beams=s.virtual_beams, max_range=reach,
                                                      confidence=s.confidence)
        self.cad_grid = cad.grid
        self.boundary_source = "museum file"       # or "drawn": the operator's, from map.boundary
        self.mode: str = s.mode
        self.v_max = {"guide": s.guide_v_max, "web": s.web_v_max}
        self.virtual_sensors = s.virtual_sensors
        self.odom = PoseHistory(horizon=5.0)      # the last seconds of odometry, to carry readings to now
        self.odom_msg: Odometry | None = None
        self.scan: LaserScan | None = None
        self.sonar: RangeScan | None = None
        self.ir: RangeScan | None = None
        self.tactile: Tactile | None = None
        self.base_state: BaseState | None = None
        self.belief: Belief | None = None
        self.beams: BeamLabels | None = None
        self.plan: PlanPath | None = None
        self.route = core.RouteCommitment(switch_s=s.route_switch_s, tolerance=s.route_tolerance,
                                          length=s.route_length, hold_s=s.hold_path_s)
        self.passage = core.PassageWait()
        self.cmd = (0.0, 0.0)
        self.decision: Decision | None = None
        self.inputs: dict | None = None          # what the last decision saw (for GET /velocity-space)
        self.state: ColliState | None = None
        self.cycle_ms: deque[float] = deque(maxlen=2000)
        self.cycles = 0
        self.stops: dict[str, int] = {}
        self.rejected = 0
        self.laser_far = np.zeros((0, 2))           # this cycle's laser points out to the people range
        self.path_target: np.ndarray | None = None  # the last target on the path (robot frame)
        self.people = PeopleWatch(core.KnownSolids.from_cad(cad), self.params, unexpected_m=s.unexpected_m,
                                  brace_enabled=s.brace_pushes, predict=s.predict_people)
        self.turn: TurnRequest | None = None       # colli.turn: the heading to face once arrived
        self._own_modes: set[int] = set()          # seq of colli.mode messages published here, not yet read
        self._angles_key: tuple | None = None       # the laser's beam angles, for _beam_angles
        self._angles = np.zeros(0)

    # --- modes -----------------------------------------------------------------------------------
    @property
    def sensors(self) -> VirtualSensors:
        return self.map_sensors if self.virtual_sensors else NoVirtualSensors()

    def set_mode(self, mode: str, v_max: float | None = None, virtual_sensors: bool | None = None) -> dict:
        """Switch mode (guide / web / stop / manual), optionally its speed limit and the virtual sensors."""
        if mode not in MODES:
            raise ModeError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if v_max is not None:
            if mode not in self.v_max:
                raise ModeError(f"v_max applies to the guide and web modes only, not to {mode!r}")
            lo, hi = WEB_V_RANGE if mode == "web" else (0.05, self.robot.v_max)
            if not (math.isfinite(v_max) and lo <= v_max <= hi):
                raise ModeError(f"v_max for {mode} must lie in [{lo}, {hi}] m/s, got {v_max}")
            self.v_max[mode] = float(v_max)
        self.mode = mode
        if virtual_sensors is not None:
            self.virtual_sensors = bool(virtual_sensors)
        self.log.info("mode %s (v_max %s, virtual sensors %s)", mode, self.v_max.get(mode),
                      self.virtual_sensors)
        return self.mode_info()

    async def record_mode(self) -> None:
        """A mode set over HTTP goes on colli.mode too, so a restarted colli (kill -9) takes it up again."""
        msg = ColliModeRequest(t=self.clock.now(), mode=self.mode, v_max=self.v_max.get(self.mode))
        await self.publish("colli.mode", msg)
        self._own_modes.add(msg.seq)

    def mode_info(self) -> dict:
        return {"mode": self.mode, "v_max": self.v_max.get(self.mode, 0.0), "limits": dict(self.v_max),
                "virtual_sensors": self.virtual_sensors}

    # --- inputs ----------------------------------------------------------------------------------
    @on("odom")
    def on_odom(self, msg: Odometry) -> None:
        if not all(math.isfinite(x) for x in (msg.x, msg.y, msg.theta, msg.v, msg.w)):
            self._reject("odometry with non-finite values")
            return
        self.odom.add(PoseEstimate(msg.t, msg.x, msg.y, msg.theta))
        self.odom_msg = msg

    @on("laser.scan", latest_only=True)
    def on_scan(self, msg: LaserScan) -> None:
        if msg.ranges.ndim != 1 or msg.ranges.size == 0 or not math.isfinite(msg.angle_increment):
            self._reject(f"laser scan with {msg.ranges.shape} ranges")
            return
        self.scan = msg

    @on("sonar", latest_only=True)
    def on_sonar(self, msg: RangeScan) -> None:
        if self._ring_ok(msg, "sonar"):
            self.sonar = msg

    @on("ir", latest_only=True)
    def on_ir(self, msg: RangeScan) -> None:
        if self._ring_ok(msg, "infrared"):
            self.ir = msg

    @on("tactile", latest_only=True)
    def on_tactile(self, msg: Tactile) -> None:
        if msg.pressed.shape != msg.angles.shape:
            self._reject(f"tactile with {msg.pressed.shape} segments and {msg.angles.shape} angles")
            return
        self.tactile = msg

    @on("base.state", latest_only=True)
    def on_base_state(self, msg: BaseState) -> None:
        self.base_state = msg

    @on("localize.belief", latest_only=True)
    def on_belief(self, msg: Belief) -> None:
        try:
            core.check_hypotheses(msg.hypotheses)
        except core.InvalidReading as e:
            self._reject(f"belief: {e}")
            return
        if not all(math.isfinite(x) for x in (msg.pose.x, msg.pose.y, msg.pose.theta)):
            self._reject("belief with a non-finite pose")
            return
        self.belief = msg

    @on("localize.beams", latest_only=True)
    def on_beams(self, msg: BeamLabels) -> None:
        if not (msg.ranges.shape == msg.angles.shape == msg.labels.shape):
            self._reject("beam labels whose ranges, angles and labels differ in length")
            return
        self.beams = msg

    @on("map.boundary", latest_only=True)
    def on_boundary(self, msg: BoundaryUpdate) -> None:
        """The operator drew a boundary (or cleared it): the virtual boundary sensor follows (§4.1.2)."""
        poly = msg.polygon
        if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2 or not np.isfinite(poly).all():
            self._reject(f"boundary polygon of shape {poly.shape}")
            return
        if not self.settings.boundary:
            return
        self.map_sensors = self.map_sensors.with_boundary(outside_boundary(self.cad_grid, poly))
        self.boundary_source = "museum file" if msg.museum_default else "drawn"
        self.log.info("operational boundary now the %s one (%d corners)", self.boundary_source, poly.shape[0])

    @on("colli.mode")
    def on_mode(self, msg: ColliModeRequest) -> None:
        """tasks sets the speed mode: guide 0.8 m/s on-board tours, web 0.3-0.5 m/s (§5.2)."""
        if msg.source == self.name and msg.seq in self._own_modes:
            self._own_modes.discard(msg.seq)       # set over HTTP, already in force
            return
        try:
            self.set_mode(msg.mode, msg.v_max)
        except ModeError as e:
            self._reject(f"colli.mode: {e}")

    @on("colli.turn")
    def on_turn(self, msg: TurnRequest) -> None:
        """Once plan.path says arrived, turn on the spot to face msg.theta (GOLEX, Table 5)."""
        if not (math.isfinite(msg.theta) and math.isfinite(msg.tolerance)):
            self._reject("colli.turn with a non-finite heading")
            return
        self.turn = msg

    def _turning(self, now: float, cmd: tuple[float, float]) -> tuple[float, float] | None:
        """The turn's command in place of the stop at the goal, while a turn is wanted and not done."""
        t = self.turn
        if t is None or self.plan is None or self.plan.state != "arrived" or self.mode in ("stop", "manual"):
            return None
        pose, _ = self._pose_now(_xyt(self.odom.latest()))
        if pose is None or now - t.t > 60.0 or (t.id and self.plan.label != t.id):
            self.turn = None
            return None
        err = float(angle_diff(t.theta, pose[2]))
        v, w = self._velocity(now)
        nxt = core.turn_on_spot(v, w, err, t.tolerance, self.params)
        if abs(err) <= 0.5 * t.tolerance and abs(nxt[1]) < 1e-6:
            self.turn = None                  # faced it: done
        return nxt

    @on("plan.path", latest_only=True)
    def on_plan(self, msg: PlanPath) -> None:
        pts = msg.points
        if pts.size and (pts.ndim != 2 or pts.shape[1] != 2 or not np.isfinite(pts).all()):
            self._reject(f"plan path with points of shape {pts.shape}")
            return
        self.plan = msg
        self.route.offer(msg)

    def _ring_ok(self, msg: RangeScan, what: str) -> bool:
        if msg.ranges.shape != msg.angles.shape or not np.isfinite(msg.angles).all():
            self._reject(f"{what} scan with {msg.ranges.shape} ranges and {msg.angles.shape} angles")
            return False
        return True

    def _reject(self, why: str) -> None:
        self.rejected += 1
        self.log.warning("rejected: %s", why)

    async def setup(self) -> None:
        # Load every kernel from numba's cache now, not in the first cycle.
        core.decide(0.1, 0.0, core.Obstacles(np.array([[1.0, 0.0]]), np.array([0.3]), np.zeros(1, np.uint8)),
                    np.array([1.0, 1.0]), 0.5, self.params)
        self.map_sensors.readings(np.array([[0.0, 0.0, 0.0, 1.0]]))
        core.thin(np.zeros((4, 2)), 0.1)

    # --- the cycle -------------------------------------------------------------------------------
    @periodic("period")
    async def cycle(self) -> None:
        """One µDWA decision (§4.1.1): base.cmd and colli.state."""
        t0 = time.perf_counter()
        now = self.clock.now()
        try:
            state, cmd = self.decide(now)
        except core.ColliError as e:
            # Inputs the core cannot use: stop under control rather than not at all.
            self.log.warning("cycle at t=%.3f: %s", now, e)
            state, cmd = self._emergency_stop(now, f"{e.code}: {e}")
        # Only where µDWA stops at the goal: with stale data or anything else in the way, no turn.
        turn = self._turning(now, cmd) if cmd is not None and state.reason == "arrived" else None
        if turn is not None:
            cmd = turn
            state.v, state.w, state.reason = turn[0], turn[1], "turning to face the exhibit"
        self.cycle_ms.append((time.perf_counter() - t0) * 1000.0)
        self.cycles += 1
        if cmd is not None:
            self.cmd = cmd
            await self.publish("base.cmd", VelocityCommand(t=now, v=cmd[0], w=cmd[1]))
        self.state = state
        await self.publish("colli.state", state)

    def _velocity(self, now: float) -> tuple[float, float]:
        """The current velocity: measured by odometry, or the last command when odometry is stale."""
        o = self.odom_msg
        if o is not None and now - o.t <= self.settings.odom_stale_s:
            return o.v, o.w
        return self.cmd

    def _stale(self, now: float) -> str:
        """Why the data do not allow motion ('' if they do)."""
        s = self.settings
        checks = (("odometry", self.odom_msg, s.odom_stale_s), ("laser", self.scan, s.laser_stale_s),
                  ("pose", self.belief, s.belief_stale_s), ("plan", self.plan, s.plan_stale_s))
        for what, msg, limit in checks:
            if msg is None:
                return f"no {what} yet"
            if now - msg.t > limit:
                return f"stale {what} ({now - msg.t:.1f} s old)"
        return ""

    def decide(self, now: float) -> tuple[ColliState, tuple[float, float] | None]:
        """The decision for `now` from the latest inputs: the state to publish and the command (None: manual)."""
        p = self.params
        odom_now = _xyt(self.odom.latest())
        obstacles = self._real_obstacles(odom_now)
        pose_now, hyps = self._pose_now(odom_now)
        readings = self.sensors.readings(hyps) if hyps is not None else None
        if readings is not None:
            obstacles = core.merge([obstacles, readings.obstacles(p)], math.inf)
        reason = self._stale(now)
        if not reason and self.mode in ("stop", "manual"):
            reason = f"mode {self.mode}"
        target, goal_dist, steer = None, math.inf, False
        v_now, w_now = self._velocity(now)
        room = None
        # Braced against pushes toward the boundary only where a hazard lies beyond it (the staircase, §5.3):
        # elsewhere the boundary is the walls' offset, and bracing in a corridor would hold the robot fast.
        if readings is not None and pose_now is not None and self.settings.boundary and self.museum.hazards:
            def room(bearing: float) -> float:
                return self.map_sensors.boundary_along(pose_now, bearing, p.brace_range)
        # Last cycle's path target says where making way should rather lead (this cycle's needs the people).
        view = self.people.update(now, obstacles, pose_now, odom_now, v_now, readings,
                                  self._labelled_people(odom_now), room, self.laser_far, self.path_target)
        # People keep a personal space that grows with the speed toward them, and walkers are where they are
        # heading.
        obstacles, is_person = core.with_people(obstacles, view.is_person, view.predicted,
                                                p.personal_space_at(obstacles.xy, v_now))
        if not reason:
            # People move: what hides the path is the map's solids, not a visitor in front (§5.3, 4.2).
            solid = ~is_person
            static = Obstacles(obstacles.xy[solid], obstacles.radius[solid], obstacles.kind[solid])
            target, goal_dist, reason, steer = self._target(pose_now, static, now, view)
            self.path_target = target
            if view.brace_target is not None:     # even at the goal: people must not push it about (§5.3)
                target, goal_dist, steer, reason = view.brace_target, math.inf, True, "bracing against a push"
            elif view.make_way is not None and steer:     # not at the goal: there, people may crowd it
                target, goal_dist, steer, reason = view.make_way, math.inf, True, "making way for people"
        people = view.people_dist
        v_limit = core.speed_limit(self.v_max.get(self.mode, 0.0), p, view.people_v, goal_dist,
                                   target if steer else None, making_way=reason == "making way for people")
        if not reason and steer:
            reason = core.people_hold(view.people_v, people, v_now, p)
        decision = core.decide(v_now, w_now, obstacles, target if steer else None, v_limit, p)
        if decision.reason.startswith("no admissible") or not reason:
            reason = decision.reason
        if reason and decision.reason == "no target":
            self.stops[reason.split(" (")[0]] = self.stops.get(reason.split(" (")[0], 0) + 1
        self.decision = decision
        self.inputs = {"v": v_now, "w": w_now, "obstacles": obstacles, "target": target, "v_limit": v_limit}
        state = self._state_message(now, decision, reason, obstacles, readings, target, v_limit, people)
        return state, (None if self.mode == "manual" else (decision.v, decision.w))

    def _emergency_stop(self, now: float, reason: str) -> tuple[ColliState, tuple[float, float] | None]:
        v_now, w_now = self._velocity(now)
        d = core.decide(v_now, w_now, Obstacles.empty(), None, 0.0, self.params)
        self.decision = d
        self.stops[reason.split(":")[0]] = self.stops.get(reason.split(":")[0], 0) + 1
        state = self._state_message(now, d, reason, Obstacles.empty(), None, None, 0.0, math.inf)
        return state, (None if self.mode == "manual" else (d.v, d.w))

    def velocity_space(self, n_v: int, n_w: int) -> core.Evaluation | None:
        """The whole velocity space of the last decision's inputs on an n_v x n_w grid (Fig. 17)."""
        if self.inputs is None:
            return None
        p = self.params
        vs, ws = np.linspace(0.0, p.v_max, n_v), np.linspace(-p.w_max, p.w_max, n_w)
        return core.evaluate(vs, ws, self.inputs["obstacles"], self.inputs["target"], p)

    def _pose_now(self, odom_now) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The most likely pose and the hypotheses, carried by odometry from the belief's time to now."""
        b = self.belief
        if b is None:
            return None, None
        motion = np.zeros(3)
        then = _xyt(self.odom.interpolate(b.t))
        if odom_now is not None and then is not None:
            motion = relative(then, odom_now)     # the robot's motion since the belief, in its frame then
        pose = compose((b.pose.x, b.pose.y, b.pose.theta), motion)
        h = core.check_hypotheses(b.hypotheses)
        if h is None:
            h = np.array([[b.pose.x, b.pose.y, b.pose.theta, 1.0]])
        return pose, core.move_hypotheses(h, motion)

    def _target(self, pose_now: np.ndarray, obstacles: Obstacles, now: float, view: PeopleView
                ) -> tuple[np.ndarray | None, float, str, bool]:
        """The target point on the route followed (robot frame), the distance to the goal, what to say and
        whether to steer at all (core.RouteCommitment chooses the route; while the planner finds no way
        and the route is blocked ahead, core.PassageWait says where to wait)."""
        route, held, why = self.route.route_for(self.plan, now)
        if route is None:
            self.passage.update(now, False, np.zeros((0, 2)), pose_now, np.zeros((0, 2)))
            return None, math.inf, why, False
        seen = (view.unexpected, view.moved, view.explained)
        wait = self.passage.update(now, held, route.points, pose_now, *seen) if self.settings.passage_wait else None
        note = "plan unreachable: following the last path" if held else ""
        if not held and abs(self._velocity(now)[0]) < self.params.pushed_speed:
            note = self.passage.explain(now, route.points, pose_now, *seen)
        if wait is not None:
            spot, reason = wait
            if spot is None:
                return None, math.inf, reason, False
            return spot, float(math.hypot(*spot)), reason, True
        goal = np.array([route.goal.x, route.goal.y]) if route.goal is not None else None
        target, goal_dist = core.route_target(route.points, goal, pose_now, obstacles, self.settings.lookahead)
        return target, goal_dist, note, True

    def _real_obstacles(self, odom_now) -> Obstacles:
        """Laser, sonar, infrared and tactile points, moved from each reading's time into the frame of now."""
        p, s = self.params, self.settings
        reach = p.clearance_cap
        parts: list[Obstacles] = []
        self.laser_far = np.zeros((0, 2))
        if self.scan is not None:
            sc = self.scan
            angles = self._beam_angles(sc.angle_min, sc.angle_increment, sc.ranges.size)
            # Farther than any obstacle matters to the evaluation: people are watched from further off.
            far = core.laser_points(sc.ranges, angles, sc.range_max, p, self._motion(odom_now, sc.odom, sc.t),
                                    reach=max(p.clearance_cap, p.people_slow) + p.obstacle_radius)
            self.laser_far = far.xy
            parts.append(far)
        for msg, kind, on_ in ((self.sonar, SONAR, s.use_sonar), (self.ir, INFRARED, s.use_infrared)):
            if msg is not None and on_:
                parts.append(core.ring_points(msg.ranges, msg.angles, msg.range_max, p, kind, cone=msg.cone,
                                              motion=self._motion(odom_now, msg.odom, msg.t)))
        if self.tactile is not None:
            parts.append(core.tactile_points(self.tactile.pressed, self.tactile.angles, p))
        return core.merge(parts, reach)

    def _beam_angles(self, angle_min: float, increment: float, n: int) -> np.ndarray:
        """The scan's beam angles (read-only, kept while the scan's geometry stays the same)."""
        key = (angle_min, increment, n)
        if self._angles_key != key:
            self._angles = angle_min + increment * np.arange(n)
            self._angles.setflags(write=False)
            self._angles_key = key
        return self._angles

    def _motion(self, odom_now, odom_then: Pose | None, t: float) -> np.ndarray | None:
        if odom_now is None:
            return None
        then = (odom_then.x, odom_then.y, odom_then.theta) if odom_then is not None else _xyt(self.odom.interpolate(t))
        return core.motion_between(then, odom_now) if then is not None else None

    def _labelled_people(self, odom_now) -> np.ndarray | None:
        """Readings localize labelled as unexpected obstacles (§3.1.7), moved into the frame of now."""
        b = self.beams
        if b is None or self.clock.now() - b.t > self.settings.beams_stale_s:
            return None
        people = (b.labels == PERSON_LABEL) & np.isfinite(b.ranges)
        r, a = b.ranges[people].astype(np.float64), b.angles[people].astype(np.float64)
        xy = np.column_stack([r * np.cos(a), r * np.sin(a)])
        m = self._motion(odom_now, None, b.t)
        return transform_points(m, xy) if m is not None and len(xy) else xy

    def _state_message(self, now: float, d: Decision, reason: str, obstacles: Obstacles,
                       readings: VirtualReadings | None, target: np.ndarray | None, v_limit: float,
                       people: float) -> ColliState:
        sp = d.space
        empty = np.zeros(0, np.float32)
        return ColliState(
            t=now, v=d.v, w=d.w, mode=self.mode, window=d.window.as_array(),
            v_grid=sp.vs if sp is not None else np.zeros(0), w_grid=sp.ws if sp is not None else np.zeros(0),
            score=(sp.score if sp is not None else np.zeros((0, 0))).astype(np.float32), reason=reason,
            target=(Pose(x=float(target[0]), y=float(target[1]), theta=math.atan2(target[1], target[0]))
                    if target is not None else None),
            window_v=d.local.vs, window_w=d.local.ws, window_score=d.local.score.astype(np.float32),
            obstacles=obstacles.xy.astype(np.float32), obstacle_kind=obstacles.kind,
            virtual_angles=readings.angles.astype(np.float32) if readings is not None else empty,
            virtual_ranges=readings.solid.astype(np.float32) if readings is not None else empty,
            virtual_boundary=readings.boundary.astype(np.float32) if readings is not None else empty,
            virtual_sensors=self.virtual_sensors, v_limit=v_limit, clearance=d.clearance,
            people_dist=people if math.isfinite(people) else None)

    # --- figures ---------------------------------------------------------------------------------
    def cycle_percentiles(self) -> dict:
        if not self.cycle_ms:
            return {"p50": None, "p99": None}
        a = np.fromiter(self.cycle_ms, float)
        return {"p50": round(float(np.percentile(a, 50)), 4), "p99": round(float(np.percentile(a, 99)), 4)}

    def figures(self) -> dict:
        st = self.state
        return {"mode": self.mode_info(), "cycles": self.cycles, "cycle_ms": self.cycle_percentiles(),
                "command": {"v": self.cmd[0], "w": self.cmd[1]}, "reason": st.reason if st else "",
                "stops": dict(self.stops), "rejected_messages": self.rejected, "braces": self.people.braces,
                "virtual_sensors": self.sensors.name, "boundary": self.boundary_source,
                "route_switches": self.route.switches, "passage_waits": self.passage.waits}

    def report(self) -> dict:
        r = super().report()
        r.update({"cycles": self.cycles, "stops": dict(sorted(self.stops.items())), "mode": self.mode,
                  "rejected_messages": self.rejected, "braces": self.people.braces})
        return r


def make_node(bus: Bus, clock: Clock, settings: ColliSettings | None = None) -> ColliNode:
    return ColliNode(bus, clock, settings)
