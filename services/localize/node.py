"""localize node: laser.scan (and optionally sonar) in; localize.belief and localize.beams out (§3.1).

Each scan's odometry pose (laser.scan carries the pose at scan time) gives the action since the last
processed scan (§3.1.3); the scan itself is the observation (§3.1.2). Resource flexibility (§2): the
handler takes only the newest scan when several wait, and uses every n-th beam while it lags behind.
"""

from __future__ import annotations

import math
import time
from collections import deque
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator

from services.localize.assets import GridParams, build_localizer, default_model_path, load_model
from services.localize.core import BeliefSummary, Correction, LocalizerConfig, odometry_delta, validate_scan
from services.localize.errors import InvalidScan, LocalizeError, OdometryJump
from services.localize.motion import MotionModel
from services.localize.people import PeopleGate, solid_clearance_grid
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.messages import BeamLabels, Belief, DetectedPeople, LaserScan, Pose, RangeScan
from shared.museum import load_museum, museum_path
from shared.node import Node, on
from shared.robot import DEFAULT_ROBOT


class LocalizeSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_LOCALIZE_"
    side: Literal["onboard", "offboard"] = "offboard"
    resolution: float = Field(0.15, ge=0.05, le=1.0, description="spatial cell size of the state grid, m")
    angular_resolution_deg: float = Field(2.0, ge=0.5, le=45.0, description="heading cell size, degrees")
    raytrace_resolution: float = Field(0.025, ge=0.01, le=0.5, description="CAD raster dist(ξ) is traced in, m")
    min_clearance: float = Field(0.13, ge=0.0, le=1.0, description="free cells' centres keep this far from solids")
    filter: Literal["none", "entropy", "distance"] = Field("distance", description="§3.1.6 reading filter")
    entropy_random_fraction: float = Field(0.1, ge=0.0, le=1.0,
                                           description="readings the entropy filter always incorporates")
    entropy_relative: float = Field(0.01, ge=0.0, le=1.0,
                                    description="entropy filter: keep if ΔH < -this * H (a real decrease)")
    distance_threshold: float = Field(0.6, ge=0.05, lt=1.0, description="distance filter: drop if P_short > this")
    short_margin: float = Field(0.15, ge=0.0, le=2.0, description="a reading is short if this much below the map's")
    long_margin: float = Field(0.3, ge=0.0, le=2.0, description="a reading is long if this much beyond the map's")
    margin_per_m: float = Field(0.05, ge=0.0, le=1.0, description="both margins grow by this per metre of range")
    unexpected_gamma: float = Field(1e-5, ge=0.0, le=10.0,
                                    description="a short beam with entropy gain above this is an unexpected obstacle")
    selective_threshold: float = Field(0.001, gt=0.0, lt=1.0,
                                       description="states below this fraction of the prior are not updated")
    beam_weight: float = Field(0.2, gt=0.0, le=1.0,
                               description="exponent on each beam's likelihood (neighbouring beams are correlated)")
    global_beams: int = Field(60, ge=4, le=3600, description="beams a global (every-state) update uses")
    global_states: int = Field(200_000, ge=1000, description="more listed states than this: a global update")
    global_sample: int = Field(8000, ge=0, le=10_000_000,
                               description="> 0: a global start searches this many cells per scan (bounded "
                                           "updates); 0: one update of every state")
    global_sample_scans: int = Field(20, ge=1, le=1000, description="... for this many scans")
    hypotheses: int = Field(500, ge=1, le=20_000,
                            description="at most this many weighted pose hypotheses in localize.belief")
    hypothesis_mass: float = Field(0.99, gt=0.0, le=1.0,
                                   description="localize.belief's hypotheses hold this much of the mass (if K allows)")
    relocalize: bool = Field(True, description="re-inject probability when the scans contradict the belief")
    inject_mass: float = Field(0.01, ge=0.001, le=1.0, description="mass spread uniformly when re-localizing")
    inject_states: int = Field(30_000, ge=100, description="states a re-localization lists per scan (a random sample)")
    inject_repeat: int = Field(20, ge=1, le=1000, description="scans a re-localization keeps sampling")
    motion_states: int = Field(30_000, ge=100, description="at most this many states' mass moves per motion update")
    explore_states: int = Field(2000, ge=0, description="random states listed every scan at a trace of mass")
    monitor_fraction: float = Field(0.3, gt=0.0, lt=1.0,
                                    description="re-localize when more used readings than this see too far ...")
    # 3 scans (0.4 s) fired on a correct belief while the robot drove through a dense crowd (and the injected
    # mass then won a wrong place); 6 did not, and a kidnapping still shows within a second
    monitor_scans: int = Field(6, ge=1, le=100, description="... in this many scans in a row")
    motion_trans_per_m: float = Field(0.03, ge=0.0, le=1.0)
    motion_rot_per_rad: float = Field(0.03, ge=0.0, le=1.0)
    motion_rot_per_m: float = Field(0.01, ge=0.0, le=1.0)
    motion_jitter_xy: float = Field(0.03, ge=0.0, le=1.0, description="unseen motion (pushes), m per sqrt(s)")
    motion_jitter_theta: float = Field(0.01, ge=0.0, le=1.0, description="unseen rotation, rad per sqrt(s)")
    laser_model: str = Field("", description="laser model file (default services/localize/models/laser.json)")
    sonar_model: str = Field("", description="sonar model file (default services/localize/models/sonar.json)")
    use_sonar: bool = Field(False, description="also incorporate the sonar ring")
    initial_pose: list[float] | None = Field(None, description="[x, y, theta] to start from; default: global")
    expected_beams: int = Field(360, ge=1, le=10_000, description="laser readings per scan")
    max_lag_s: float = Field(0.25, gt=0.0, le=10.0, description="behind by more than this: use fewer beams")
    max_stride: int = Field(8, ge=1, le=64)
    people: bool = Field(True, description="readings ending on a tracked person are not incorporated (§3.1.6)")
    people_radius: float = Field(0.6, ge=0.1, le=2.0, description="a reading ending this close to a person is one")
    people_short_min: float = Field(0.1, ge=0.0, le=1.0,
                                    description="... and is left out if shorter than the map under more mass than this")

    @field_validator("angular_resolution_deg")
    @classmethod
    def _divides_circle(cls, v: float) -> float:
        n = 360.0 / v
        if abs(n - round(n)) > 1e-6:
            raise ValueError("a divisor of 360 degrees")
        return v

    @field_validator("initial_pose")
    @classmethod
    def _pose(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and (len(v) != 3 or not all(math.isfinite(x) for x in v)):
            raise ValueError("[x, y, theta] (3 finite numbers)")
        return v

    def config(self) -> LocalizerConfig:
        return LocalizerConfig(filter=self.filter, entropy_random_fraction=self.entropy_random_fraction,
                               entropy_relative=self.entropy_relative,
                               distance_threshold=self.distance_threshold, unexpected_gamma=self.unexpected_gamma,
                               short_margin=self.short_margin, long_margin=self.long_margin,
                               margin_per_m=self.margin_per_m,
                               selective_threshold=self.selective_threshold, global_states=self.global_states,
                               global_beams=self.global_beams, hypotheses=self.hypotheses,
                               hypothesis_mass=self.hypothesis_mass,
                               relocalize=self.relocalize, inject_mass=self.inject_mass,
                               inject_states=self.inject_states, inject_repeat=self.inject_repeat,
                               motion_states=self.motion_states, explore_states=self.explore_states,
                               monitor_fraction=self.monitor_fraction, monitor_scans=self.monitor_scans,
                               people_radius=self.people_radius, people_short_min=self.people_short_min,
                               global_sample=self.global_sample,
                               global_sample_scans=self.global_sample_scans)

    def motion(self) -> MotionModel:
        return MotionModel(self.motion_trans_per_m, self.motion_rot_per_rad, self.motion_rot_per_m,
                           self.motion_jitter_xy, self.motion_jitter_theta)

    def grid_params(self) -> GridParams:
        return GridParams(self.resolution, self.angular_resolution_deg, self.raytrace_resolution, self.min_clearance)


SETTINGS = LocalizeSettings


def _pose(v: np.ndarray) -> Pose:
    return Pose(x=float(v[0]), y=float(v[1]), theta=float(v[2]))


class LocalizeNode(Node):
    name = "localize"

    def __init__(self, bus: Bus, clock: Clock, settings: LocalizeSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or LocalizeSettings()
        self.museum = load_museum(museum_path(s.museum))
        models = {"laser": load_model(s.laser_model or default_model_path("laser"), "laser")}
        if s.use_sonar:
            models["sonar"] = load_model(s.sonar_model or default_model_path("sonar"), "sonar")
        rng = np.random.default_rng(np.random.SeedSequence([s.seed, 0x10CA]))
        t0 = time.perf_counter()
        self.assembly = build_localizer(self.museum, models, s.grid_params(), s.config(), s.motion(), rng,
                                        s.beam_weight, Path(s.var_dir) / "cache")
        self.loc = self.assembly.localizer
        self.log.info("state grid %d x %d cells x %d headings, %d free states, ready in %.1f s",
                      self.loc.grid.grid.nx, self.loc.grid.grid.ny, self.loc.grid.n_theta, self.loc.grid.n_states,
                      time.perf_counter() - t0)
        if s.use_sonar:
            self.subscribe("sonar", self.on_sonar, latest_only=True)
        self._odom: tuple[float, float, float] | None = None
        self._odom_t: float | None = None
        self.stride = 1
        self.latest: Belief | None = None
        self.latest_beams: BeamLabels | None = None
        self.summary: BeliefSummary | None = None
        self.counts = {"scans": 0, "rejected_scans": 0, "odometry_jumps": 0, "relocalizations": 0,
                       "reinitializations": 0, "global_updates": 0, "resumed": 0}
        self.update_ms: deque[float] = deque(maxlen=2000)
        self.last_correction: Correction | None = None
        fine = self.assembly.layers.fine
        self.people = PeopleGate(fine.grid, solid_clearance_grid(fine.solid, fine.grid.resolution))
        self.counts["people_readings"] = 0
        if s.initial_pose is not None:
            self.loc.reset_pose(*s.initial_pose)

    async def setup(self) -> None:
        """Resume after a restart (kill -9): from this service's own newest localize.belief, at the odometry
        of the scan it incorporated, so the next scan's motion update covers what the robot drove meanwhile."""
        env = await self.bus.latest("localize.belief")
        if env is None or env.msg.status == "global":
            return
        b = env.msg
        try:
            self.loc.reset_pose(b.pose.x, b.pose.y, b.pose.theta)
        except LocalizeError as e:
            self.log.warning("the newest belief cannot be resumed (%s); starting as configured", e)
            return
        self.summary = self.loc.summary()
        self.latest = b
        topic = "sonar" if b.sensor == "sonar" else "laser.scan"
        for rid, fields in await self.bus.tail_raw(topic, 400):
            scan = self.bus._decode(topic, rid, fields)
            if scan is not None and scan.msg.seq == b.scan_seq and scan.msg.odom is not None:
                o = scan.msg.odom
                self._odom, self._odom_t = (o.x, o.y, o.theta), scan.msg.t
                break
        self.counts["resumed"] = 1
        self.log.info("resumed from the newest belief at (%.2f, %.2f, %.2f), scan %d (%s)", b.pose.x, b.pose.y,
                      b.pose.theta, b.scan_seq, "with its odometry" if self._odom else "without odometry")

    # --- commands (used by the app and by tests) --------------------------------------------------
    def reset(self, mode: Literal["global", "pose"], pose: tuple[float, float, float] | None = None) -> BeliefSummary:
        """Global localization (uniform) or a known pose (Dirac); OutsideMap if the pose is not free."""
        if mode == "pose":
            if pose is None:
                raise ValueError("a pose is needed for mode 'pose'")
            self.loc.reset_pose(*pose)
        elif mode == "global":
            self.loc.reset_global()
        else:
            raise ValueError(f"mode: expected global or pose, got {mode!r}")
        self.summary = self.loc.summary()
        return self.summary

    async def reset_and_publish(self, mode: Literal["global", "pose"],
                                pose: tuple[float, float, float] | None = None) -> Belief:
        summary = self.reset(mode, pose)
        msg = self._belief(summary, self.clock.now(), -1, "reset", False, "")
        self.latest = msg
        await self.publish("localize.belief", msg)
        return msg

    # --- handlers ---------------------------------------------------------------------------------
    @on("laser.scan", latest_only=True)
    async def on_scan(self, msg: LaserScan) -> None:
        angles = msg.angle_min + np.arange(len(msg.ranges)) * msg.angle_increment
        await self._process("laser", msg, msg.ranges, angles, msg.range_max, msg.odom, self.settings.expected_beams)

    @on("detection.people", latest_only=True)
    def on_people(self, msg: DetectedPeople) -> None:
        """detection's people tracks: their readings are kept out of the next scans' corrections."""
        try:
            self.people.external(msg.t, msg.tracks)
        except ValueError as e:
            self.counts["rejected_people"] = self.counts.get("rejected_people", 0) + 1
            self.log.warning("detection.people %d skipped: %s", msg.scan_seq, e)

    async def on_sonar(self, msg: RangeScan) -> None:
        if msg.odom is None:
            self.counts["rejected_scans"] += 1
            self.log.warning("sonar scan %d without odometry pose rejected", msg.seq)
            return
        await self._process("sonar", msg, msg.ranges, msg.angles, msg.range_max, msg.odom, None)

    async def _process(self, sensor: str, msg: LaserScan | RangeScan, ranges: np.ndarray, angles: np.ndarray,
                       range_max: float, odom: Pose, expected: int | None) -> None:
        t0 = time.perf_counter()
        try:
            validate_scan(ranges, angles, range_max, expected)
        except InvalidScan as e:
            self.counts["rejected_scans"] += 1
            self.log.warning("%s scan %d rejected: %s", sensor, msg.seq, e)
            return
        pose = (odom.x, odom.y, odom.theta)
        reinit = False
        if self._odom is not None:
            dt = msg.t - self._odom_t
            if dt < 0:
                self.counts["rejected_scans"] += 1
                self.log.warning("%s scan %d rejected: stamped %.3f s before the previous one", sensor, msg.seq, -dt)
                return
            try:
                delta = odometry_delta(self._odom, pose, dt, DEFAULT_ROBOT.v_max, DEFAULT_ROBOT.w_max)
            except OdometryJump as e:
                self.counts["odometry_jumps"] += 1
                self.counts["rejected_scans"] += 1
                self.log.warning("%s scan %d rejected: %s; odometry re-synchronised", sensor, msg.seq, e)
                self._odom, self._odom_t = pose, msg.t
                return
            reinit = not self.loc.predict(delta, dt)
        self._odom, self._odom_t = pose, msg.t
        self._adapt_stride(msg.t)
        people = self.people.at(msg.t) if self.settings.people and sensor == "laser" else None
        corr = self.loc.correct(sensor, ranges, angles, range_max, self.stride, people)
        reinit = reinit or corr.reinitialized
        self.last_correction = corr
        self.counts["scans"] += 1
        self.counts["relocalizations"] += corr.relocalize
        self.counts["reinitializations"] += reinit
        self.counts["global_updates"] += corr.mode == "global"
        self.counts["people_readings"] += corr.on_people
        if reinit:
            self.log.warning("every state vanished: belief re-initialised uniformly (scan %d)", msg.seq)
        if corr.relocalize:
            self.log.warning("scans contradict the belief: re-localizing globally (scan %d)", msg.seq)
        self.summary = self.loc.summary()
        if reinit or corr.relocalize or self.loc.searching:
            # own tracks seen from a pose now known to be wrong would be walls taken for people
            self.people.forget_own()
        elif self.settings.people and sensor == "laser" and not self.loc.lost:
            self.people.observe(msg.t, self.summary.pose, ranges, angles, corr.stats.p_short, range_max)
        status = "reinitialized" if reinit else ("relocalizing" if corr.relocalize else corr.mode)
        belief = self._belief(self.summary, msg.t, msg.seq, status, reinit, sensor)
        beams = BeamLabels(t=msg.t, scan_seq=msg.seq, pose=belief.pose, ranges=np.asarray(ranges, np.float32),
                           angles=np.asarray(angles, np.float32), labels=corr.labels, used=corr.used,
                           entropy_gain=corr.stats.entropy_gain.astype(np.float32),
                           p_short=corr.stats.p_short.astype(np.float32), sensor=sensor)
        self.update_ms.append((time.perf_counter() - t0) * 1000.0)
        self.latest, self.latest_beams = belief, beams
        await self.publish("localize.belief", belief)
        await self.publish("localize.beams", beams)

    def _adapt_stride(self, t: float) -> None:
        """Resource flexibility (§2): double the beam stride while behind, halve it once caught up."""
        lag = self.clock.now() - t
        if lag > self.settings.max_lag_s:
            self.stride = min(self.stride * 2, self.settings.max_stride)
        elif lag < 0.25 * self.settings.max_lag_s and self.stride > 1:
            self.stride //= 2

    def _belief(self, s: BeliefSummary, t: float, scan_seq: int, status: str, reinit: bool, sensor: str) -> Belief:
        return Belief(t=t, pose=_pose(s.pose), mean=_pose(s.mean), cov=s.cov, entropy=s.entropy,
                      updated_cells=s.updated_states, hypotheses=s.hypotheses, scan_seq=scan_seq,
                      reinitialized=reinit, filter=self.settings.filter, status=status, residual=s.residual,
                      active_cells=s.active_states, sensor=sensor)

    # --- status -----------------------------------------------------------------------------------
    def figures(self) -> dict:
        ms = sorted(self.update_ms)
        g = self.loc.grid
        return {"filter": self.settings.filter, "states": g.n_states, "active_states": len(self.loc.states),
                "entropy": self.summary.entropy if self.summary else None, "stride": self.stride,
                "update_ms_p50": ms[len(ms) // 2] if ms else None, "update_ms_max": ms[-1] if ms else None,
                "last_scan_seq": self.latest.scan_seq if self.latest else None,
                "global_search_scans": self.loc.searching, "people_tracked": self.people.count, **self.counts}

    def report(self) -> dict:
        r = super().report()
        r.update(self.counts)
        if self.summary is not None:
            r["final_pose"] = [round(float(v), 4) for v in self.summary.pose]
        return r


def make_node(bus: Bus, clock: Clock, settings: LocalizeSettings | None = None) -> LocalizeNode:
    return LocalizeNode(bus, clock, settings)
