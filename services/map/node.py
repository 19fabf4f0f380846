"""map node: laser and sonar scans at the localizer's most likely pose into occupancy grids, `map.update` out.

In: `laser.scan`, `sonar` (readings with their odometry pose), `localize.belief` (the most likely pose,
eq. 14, and the entropy that says whether to trust it), `localize.beams` (which laser readings are
people, §3.1.7), `odom` (to move a belief to a scan's instant). Out: `map.update` at most every
`update_period` (2 Hz): the bounding box of the integrated map's cells that changed and their values,
the whole map on the first message and every `full_every_s`, so that a late subscriber catches up and
the planner can reset selectively (§4.2 step 4).

A scan waits (at most `scan_wait_s`) until a belief at or after its time has arrived, and for a laser
scan also its beam labels; it is mapped at the belief nearest in time, moved there by odometry, and
skipped when that belief is too far away in time or too uncertain (entropy over `max_entropy`).
Sonar scans are mapped at most one every `sonar_period_s` (every 2nd of the ring's 8 a second).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from services.map.core import (
    GridParams,
    InvalidScan,
    LaserMapper,
    LaserRayModel,
    MapError,
    Movers,
    OccupancyGrid,
    Persistence,
    PoseEstimate,
    PoseHistory,
    RingMapper,
    UnknownLayer,
    arcs_on_laser,
    changed_region,
    dilate,
    integrate_maps,
    logit,
    scan_pose,
    unexplained_readings,
)
from services.map.interpretation import (
    InterpretationError,
    InterpretationNetwork,
    RingGeometry,
    default_ring,
    hand_model,
    ring_from_angles,
    weights_path,
)
from services.map.obstacles import InvalidPolygon, ObstacleServer, TooManyObstacles, UnknownObstacle, VirtualObstacle
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.messages import (
    BeamLabels,
    Belief,
    BoundaryUpdate,
    DetectedPeople,
    LaserScan,
    MapUpdate,
    ObstacleCommand,
    ObstacleState,
    Odometry,
    RangeScan,
    VirtualObstacles,
    VirtualObstacleSpec,
)
from shared.museum import cad_map, load_museum, museum_path
from shared.node import Node, on, periodic

LAYERS = ("cad", "laser", "sonar", "virtual", "integrated")


class MapSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_MAP_"
    side: Literal["onboard", "offboard"] = "offboard"
    resolution: float = Field(0.15, ge=0.02, le=1.0, description="grid cell size, m (the CAD map's grid)")
    update_period: float = Field(0.5, ge=0.5, le=10.0, description="s between map.update messages (<= 2 Hz)")
    full_every_s: float = Field(10.0, gt=0, le=600, description="s between full-map messages")
    change_eps: float = Field(0.02, gt=0, lt=0.5, description="a cell changed when its P moved more than this")
    integrate_period: float = Field(0.05, gt=0, le=1.0, description="s between passes over waiting scans")
    decay_tau_s: float = Field(30.0, gt=0, le=3600, description="time constant of the decay toward the prior")
    free_prior: float = Field(0.1, gt=0, lt=0.5, description="prior P where the CAD map is free")
    p_min: float = Field(0.02, gt=0, lt=0.5)
    p_max: float = Field(0.98, gt=0.5, lt=1)
    # Below plan's occupied threshold (0.6): people make a way dearer but never close it; colli keeps clear of
    # them from its live readings. At 0.8, two followers at the robot's side enclosed it in the lobby passage.
    people_cap: float = Field(0.55, gt=0.5, lt=1, description="max P a reading classified as a person gives")
    # Readings of things the CAD map does not explain count as people too (the localizer labels as people only
    # readings of high entropy gain, and no sonar ones): escorts mapped at full confidence enclosed the robot.
    cap_unexplained: bool = Field(True, description="readings no CAD obstacle explains are capped like people")
    # ... unless they stay put: a stool or a crowd standing for good closes a way (§3.2, Fig. 13).
    persist_s: float = Field(4.0, gt=0, le=600, description="s a laser echo must stay in its cell, seen "
                             "consistently, before it counts at full confidence (0.55 cap lifted)")
    persist_gap_s: float = Field(1.0, gt=0, le=60, description="s without a hit that end a cell's persistence")
    track_radius: float = Field(0.45, ge=0, le=2, description="m round a moving tracked person "
                                "(detection.people) whose cells never become persistent")
    # A mover is a track that got somewhere, not one whose filtered speed (detection's still_s) jumped: two
    # visitors closing a door side by side are seen as one cluster, then two, then one again as the robot's
    # view changes; every jump of a track's centre made still_s 0, their cells were forgotten again and again
    # and the door never closed in the map (bench/detection's door trial seed 2101: no detour in 60 s).
    mover_window_s: float = Field(1.0, gt=0, le=60, description="s over which a tracked person's displacement "
                                  "is measured")
    mover_dist_m: float = Field(0.4, ge=0, le=10, description="m a tracked person must have moved within "
                                "mover_window_s to count as a mover (a walk; a standing one's cells may persist "
                                "like a stool's)")
    # Only what was seen moves: a track coasting unseen on the velocity of a jump of its centre slid from
    # one of the door's closers through the other (0.5 m in a second) and made both be forgotten.
    mover_confidence: float = Field(0.9, ge=0, le=1, description="a track's position counts toward its "
                                    "displacement only at this confidence (seen in this scan, a few times before)")
    explain_margin: float = Field(0.3, ge=0, le=2, description="m round the CAD solids that explains an echo")
    # The max rule (eq. 19) lets the sonar's wide cones close a 1.6 m passage the laser sees through; a sonar
    # echo the laser sees too does not spread occupancy over cells the laser sees free.
    laser_veto: bool = Field(True, description="laser free space vetoes the arcs of sonar echoes the laser "
                             "explains")
    laser_veto_free_p: float = Field(0.05, gt=0, lt=0.5, description="laser P below this: seen free")
    laser_veto_occ_p: float = Field(0.6, gt=0.5, lt=1, description="laser P above this explains a sonar echo")
    laser_p_occ: float = Field(0.9, gt=0.5, lt=1)
    laser_p_free: float = Field(0.3, gt=0, lt=0.5)
    laser_range: float = Field(10.0, gt=0, le=50, description="m; laser beams are mapped this far")
    hidden_margin: float = Field(0.5, ge=0, le=100, description="m; ring models do not update cells this far "
                                 "behind both closest readings (hidden behind the echo)")
    # The learned sonar model puts occupancy far behind a visitor's echo and beside it (core.RingMapper).
    sonar_echo_depth: float = Field(0.3, ge=0, le=5, description="m; sonar evidence of occupancy only this close "
                                    "to an echo of a cell's two closest readings (0: the model's output as is)")
    laser_model: Literal["handmade", "network"] = "handmade"
    sonar_model: Literal["network", "handmade"] = "network"
    use_laser: bool = True
    use_sonar: bool = True
    weights_dir: str = Field("", description="directory of <sensor>.npz weights (default: the shipped ones)")
    max_entropy: float = Field(4.0, gt=0, description="nats; scans at a belief of higher entropy are not mapped")
    max_pose_dt: float = Field(0.5, gt=0, le=5, description="s; a scan needs a belief this close in time")
    scan_wait_s: float = Field(0.3, ge=0, le=5, description="s a scan waits for its belief and beam labels")
    max_pending: int = Field(64, ge=4, le=10000, description="scans waiting at most; older ones are dropped")
    # Resource flexibility (§2): the ring's 8 scans/s overlap by far (cones of 15° or more, the robot moves a few
    # cm between two), and the map goes out at 2 Hz; mapping every 2nd halves the sonar's cost.
    sonar_period_s: float = Field(0.2, ge=0, le=5, description="s at least between two sonar scans mapped (0: "
                                  "every scan; 0.2 at 8 scans/s: every 2nd)")

    @model_validator(mode="after")
    def _limits(self) -> MapSettings:
        if not (self.p_min < self.free_prior and self.people_cap <= self.p_max):
            raise ValueError("p_min < free_prior and people_cap <= p_max")
        return self


SETTINGS = MapSettings


@dataclass
class _Pending:
    sensor: str           # "laser" | "sonar"
    t: float
    msg: LaserScan | RangeScan
    odom: tuple[float, float, float] | None   # odometry pose at the scan


class MapNode(Node):
    name = "map"

    def __init__(self, bus: Bus, clock: Clock, settings: MapSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or MapSettings()
        self.update_period = s.update_period
        self.integrate_period = s.integrate_period
        self.museum = load_museum(museum_path(s.museum))
        self.cad = cad_map(self.museum, s.resolution)
        self.grid = self.cad.grid
        params = GridParams(s.p_min, s.p_max, s.people_cap, s.decay_tau_s)
        # The prior of the learned maps: free where the CAD map knows the floor is free (§3.2: decay
        # "toward free"), 0.5 where it has a solid or lies beyond the boundary (the max covers those).
        prior = np.where(self.cad.solid | self.cad.outside, 0.5, s.free_prior).astype(np.float32)
        self.laser_grid = OccupancyGrid(self.grid, params, prior)
        self.persistence = Persistence(self.grid.shape, s.persist_s, s.persist_gap_s)
        self.sonar_grid = OccupancyGrid(self.grid, params, prior)
        self.laser_mapper = self._laser_mapper()
        self.sonar_mapper = RingMapper(self.sonar_grid, self._model("sonar", s.sonar_model), s.hidden_margin,
                                       s.sonar_echo_depth if s.sonar_echo_depth > 0 else None)
        self.obstacles = ObstacleServer(self.cad, self.museum.boundary)
        self.cad_layer = self.cad.occupancy()
        self.explains = dilate(self.cad.solid, int(math.ceil(s.explain_margin / self.grid.resolution)))
        self.unexplained = {"laser": 0, "sonar": 0}
        self.beliefs = PoseHistory(horizon=10.0)
        self.odom = PoseHistory(horizon=10.0)
        self.labels: OrderedDict[int, BeamLabels] = OrderedDict()
        self.pending: deque[_Pending] = deque()
        self.sent_map: np.ndarray | None = None
        self.version = 0
        self.last_full_t = -np.inf
        self.last_decay_t: float | None = None
        self.last_update: MapUpdate | None = None
        self.integrated_scans = {"laser": 0, "sonar": 0}
        self.skipped = {"uncertain": 0, "no_pose": 0, "invalid": 0, "dropped": 0, "sonar_rate": 0}
        self.last_sonar_t = -math.inf          # the newest sonar scan mapped
        self.people_beams = 0
        self.tracked_people = 0
        self.movers = Movers(s.mover_window_s, s.mover_dist_m, s.mover_confidence)
        self.laser_vetoed = 0
        self.label_mismatch = 0
        self.beams_seen = 0
        self.ms = {"laser": 0.0, "sonar": 0.0, "update": 0.0}
        self._rings: dict[bytes, RingGeometry] = {}

    # --- construction --------------------------------------------------------------------------
    def _model(self, sensor: str, kind: str):
        ring = default_ring(sensor)
        if kind == "handmade":
            return hand_model(ring)
        path = weights_path(sensor, self.settings.weights_dir or None)
        net = InterpretationNetwork.load(path)
        if net.ring.sensor != sensor or not net.ring.compatible(ring):
            raise InterpretationError(f"{path}: trained for a {net.ring.sensor} ring of {net.ring.count} readings, "
                                      f"but the robot's {sensor} has {ring.count}")
        return net

    def _laser_mapper(self) -> LaserMapper | RingMapper:
        s = self.settings
        if s.laser_model == "network":
            return RingMapper(self.laser_grid, self._model("laser", "network"), s.hidden_margin)
        return LaserMapper(self.laser_grid, LaserRayModel(s.laser_p_occ, s.laser_p_free, s.laser_range),
                           self.persistence)

    # --- inputs --------------------------------------------------------------------------------
    @on("odom")
    def on_odom(self, msg: Odometry) -> None:
        self.odom.add(PoseEstimate(msg.t, msg.x, msg.y, msg.theta))

    @on("localize.belief")
    def on_belief(self, msg: Belief) -> None:
        p = msg.pose
        if not all(np.isfinite([p.x, p.y, p.theta, msg.t])):
            self.log.warning("belief with a non-finite pose skipped")
            return
        e = msg.entropy if np.isfinite(msg.entropy) else np.inf
        # scan_seq numbers the scans of the sensor the update incorporated; only laser ones pair with labels
        seq = msg.scan_seq if getattr(msg, "sensor", "") in ("", "laser") else -1
        self.beliefs.add(_Belief(msg.t, p.x, p.y, p.theta, e, seq))

    @on("localize.beams")
    def on_beams(self, msg: BeamLabels) -> None:
        n = msg.labels.shape[0]
        if msg.angles.shape[0] != n or msg.ranges.shape[0] != n:
            self.log.warning("beam labels with %d labels, %d angles, %d ranges skipped", n, msg.angles.shape[0],
                             msg.ranges.shape[0])
            return
        if getattr(msg, "sensor", "laser") not in ("", "laser"):
            return                    # sonar labels: the sonar map has no use for them
        self.beams_seen += 1
        self.labels[msg.scan_seq] = msg
        while len(self.labels) > 64:
            self.labels.popitem(last=False)

    @on("detection.people", latest_only=True)
    def on_people(self, msg: DetectedPeople) -> None:
        """Tracked people who moved mover_dist_m within mover_window_s never become obstacles that stay put
        (§3.2, §5.3)."""
        tr = np.asarray(msg.tracks, dtype=np.float64)
        ids = np.asarray(msg.ids).reshape(-1)
        if tr.size and (tr.ndim != 2 or tr.shape[1] != 6 or len(ids) != len(tr)):
            self.log.warning("detection.people with tracks of shape %s and %d ids skipped (expected (N, 6), N ids)",
                             tr.shape, len(ids))
            return
        tr = tr.reshape(-1, 6)
        moving = tr[self.movers.update(msg.t, tr[:, :2], tr[:, 5], ids)]
        if len(moving):      # the cells within track_radius (+ half a cell) of each mover forget their runs
            self.persistence.forget_near(moving[:, :2], self.settings.track_radius, self.grid)
        self.tracked_people = len(moving)

    @on("laser.scan")
    def on_laser(self, msg: LaserScan) -> None:
        if self.settings.use_laser:
            self._enqueue(_Pending("laser", msg.t, msg, (msg.odom.x, msg.odom.y, msg.odom.theta)))

    @on("sonar")
    def on_sonar(self, msg: RangeScan) -> None:
        if self.settings.use_sonar:
            o = msg.odom
            self._enqueue(_Pending("sonar", msg.t, msg, (o.x, o.y, o.theta) if o is not None else None))

    def _enqueue(self, p: _Pending) -> None:
        if not np.isfinite(p.t) or (p.odom is not None and not np.all(np.isfinite(p.odom))):
            self.skipped["invalid"] += 1
            self.log.warning("%s scan with a non-finite time or odometry skipped", p.sensor)
            return
        if p.odom is not None:
            self.odom.add(PoseEstimate(p.t, *p.odom))
        self.pending.append(p)
        while len(self.pending) > self.settings.max_pending:
            self.pending.popleft()
            self.skipped["dropped"] += 1

    # --- mapping -------------------------------------------------------------------------------
    @periodic("integrate_period")
    def integrate_pending(self) -> None:
        """Map every waiting scan whose belief (and labels) are in, or that waited long enough (§3.2.1)."""
        now = self.clock.now()
        latest: _Belief | None = self.beliefs.latest()   # type: ignore[assignment]
        due: list[_Pending] = []
        keep: deque[_Pending] = deque()
        for p in sorted(self.pending, key=lambda q: q.t):
            waited = now - p.t >= self.settings.scan_wait_s
            (due if waited or self._ready(p, latest) else keep).append(p)
        self.pending = keep            # before mapping: a scan that fails is never retried
        for p in due:
            if p.sensor == "sonar" and p.t - self.last_sonar_t < self.settings.sonar_period_s - 1e-6:
                self.skipped["sonar_rate"] += 1
                continue
            try:
                self._integrate(p)
            except (InvalidScan, InterpretationError) as e:
                self.skipped["invalid"] += 1
                self.log.warning("%s scan at t=%.3f not mapped: %s", p.sensor, p.t, e)

    def _ready(self, p: _Pending, latest: _Belief | None) -> bool:
        if latest is None or latest.t < p.t - 1e-9:
            return False
        if p.sensor != "laser" or self.beams_seen == 0:
            return True
        return p.msg.seq in self.labels or latest.scan_seq > p.msg.seq

    def _integrate(self, p: _Pending) -> None:
        b = self.beliefs.nearest(p.t)
        if b is None or abs(b.t - p.t) > self.settings.max_pose_dt:
            self.skipped["no_pose"] += 1
            return
        if not b.entropy <= self.settings.max_entropy:
            self.skipped["uncertain"] += 1
            return
        odom_b = self.odom.interpolate(b.t)
        odom_s = p.odom if p.odom is not None else _xyt(self.odom.interpolate(p.t))
        pose = scan_pose(b, _xyt(odom_b), odom_s)
        t0 = time.perf_counter()
        if p.sensor == "laser":
            self._integrate_laser(p.msg, pose)
        else:
            self._integrate_sonar(p.msg, pose)
            self.last_sonar_t = p.t
        ms = (time.perf_counter() - t0) * 1000.0
        n = self.integrated_scans[p.sensor] = self.integrated_scans[p.sensor] + 1
        self.ms[p.sensor] += (ms - self.ms[p.sensor]) / min(n, 20)

    def _integrate_laser(self, msg: LaserScan, pose: tuple[float, float, float]) -> None:
        people = self._people(msg)
        angles = msg.angle_min + msg.angle_increment * np.arange(msg.ranges.shape[0])
        if self.settings.cap_unexplained:
            odd = unexplained_readings(self.explains, self.grid, pose, angles, msg.ranges, msg.range_max)
            self.unexplained["laser"] += int(odd.sum())
            people = odd if people is None else (people | odd)
        if isinstance(self.laser_mapper, LaserMapper):
            self.laser_mapper.integrate(pose, msg.ranges, msg.angle_min, msg.angle_increment, msg.range_min,
                                        msg.range_max, people, msg.t)
        else:
            self._check_ring(self.laser_mapper, angles, msg.range_max)
            self.laser_mapper.integrate(pose, np.nan_to_num(msg.ranges, nan=msg.range_max), people)

    def _integrate_sonar(self, msg: RangeScan, pose: tuple[float, float, float]) -> None:
        """A sonar scan, judged against what the laser sees (§3.2.3: the two see different obstacles): an echo
        whose arc lies on a laser obstacle spreads no occupancy over cells the laser sees free (the wide cone
        does not close a passage the laser sees through); an echo of something the laser sees only as a
        person (capped, not yet persistent) is capped too; echoes only the sonar sees (glass) count fully."""
        s = self.settings
        self._check_ring(self.sonar_mapper, msg.angles, msg.range_max)
        ring = self.sonar_mapper.ring
        half = 0.5 * (ring.cone if ring.cone > 0 else ring.spacing)

        def on_arc(mask: np.ndarray) -> np.ndarray:
            return ~unexplained_readings(mask, self.grid, pose, msg.angles, msg.ranges, msg.range_max, half, 5,
                                         ring.rim_radius)

        echo = np.isfinite(msg.ranges) & (msg.ranges < msg.range_max - 1e-6)
        people = None
        if s.cap_unexplained:
            people = echo & ~on_arc(self.explains)
            self.unexplained["sonar"] += int(people.sum())
        explained = seen_free = None
        if s.laser_veto and s.use_laser:
            lo = self.laser_grid.logodds
            l_occ = logit(s.laser_veto_occ_p)
            # on_arc(dilate(lo > l_occ, 1)) and on_arc(dilate((lo > 0) & (lo <= l_occ), 1)) in one pass
            on_occ, on_person = arcs_on_laser(lo, lo.dtype.type(l_occ), self.grid, pose, msg.angles, msg.ranges,
                                              msg.range_max, half, 5, ring.rim_radius)
            by_laser = echo & on_occ
            by_person = echo & on_person   # may be a person: capped
            if s.cap_unexplained:
                people = people | by_person
            explained = by_laser | by_person
            seen_free = lo < logit(s.laser_veto_free_p)
            self.laser_vetoed += int(explained.sum())
        self.sonar_mapper.integrate(pose, msg.ranges, people, explained, seen_free)

    def _check_ring(self, mapper: RingMapper, angles: np.ndarray, range_max: float) -> None:
        key = np.asarray(angles, np.float32).tobytes() + np.float32(range_max).tobytes()
        ring = self._rings.get(key)
        if ring is None:
            ring = ring_from_angles(mapper.ring.sensor, angles, range_max, mapper.ring.perceptual_range)
            if len(self._rings) > 16:
                self._rings.clear()
            self._rings[key] = ring
        if not mapper.ring.compatible(ring):
            raise InvalidScan(f"the {mapper.ring.sensor} model reads {mapper.ring.count} readings at "
                              f"{np.degrees(mapper.ring.spacing):.2f}° up to {mapper.ring.range_max} m; "
                              f"the scan has {ring.count} up to {ring.range_max} m")

    def _people(self, msg: LaserScan) -> np.ndarray | None:
        """Beams of this scan the localizer classified as unexpected obstacles (label 2, §3.1.7)."""
        lab = self.labels.get(msg.seq)
        if lab is None:
            return None
        n = msg.ranges.shape[0]
        idx = np.rint((lab.angles - msg.angle_min) / msg.angle_increment).astype(np.int64) % n
        # The labels must belong to this very scan (sonar labels share the seq numbers' range).
        if not np.allclose(lab.ranges, msg.ranges[idx], atol=0.02, equal_nan=True):
            self.label_mismatch += 1
            return None
        people = np.zeros(n, dtype=bool)
        people[idx[lab.labels == 2]] = True
        self.people_beams += int(people.sum())
        return people

    # --- the integrated map and map.update -----------------------------------------------------
    def integrated(self) -> np.ndarray:
        """Eq. (19) over CAD, the obstacle-server's layer, and the learned laser and sonar maps."""
        layers = [self.cad_layer, self.obstacles.layer()]
        if self.settings.use_laser:
            layers.append(self.laser_grid.probability())
        if self.settings.use_sonar:
            layers.append(self.sonar_grid.probability())
        return integrate_maps(*layers)

    def layer(self, name: str) -> np.ndarray:
        if name == "cad":
            return self.cad_layer
        if name == "laser":
            return self.laser_grid.probability()
        if name == "sonar":
            return self.sonar_grid.probability()
        if name == "virtual":
            return self.obstacles.layer()
        if name == "integrated":
            return self.integrated()
        raise UnknownLayer(f"no map layer {name!r}; layers: {', '.join(LAYERS)}")

    @periodic("update_period")
    async def publish_update(self) -> None:
        """Decay (changing environments), integrate (eq. 19), publish what changed (<= 2 Hz)."""
        t0 = time.perf_counter()
        now = self.clock.now()
        if self.last_decay_t is not None:
            self.laser_grid.decay(now - self.last_decay_t)
            self.sonar_grid.decay(now - self.last_decay_t)
        self.last_decay_t = now
        cur = self.integrated()
        full = self.sent_map is None or now - self.last_full_t >= self.settings.full_every_s - 1e-9
        g = self.grid
        if full:
            region = (0, 0, g.nx, g.ny)
            changed = g.nx * g.ny if self.sent_map is None else int(
                (np.abs(cur - self.sent_map) > self.settings.change_eps).sum())
            self.sent_map = cur.copy()
            self.last_full_t = now
        else:
            region = changed_region(cur, self.sent_map, self.settings.change_eps)
            if region is None:
                return
            ix0, iy0, ix1, iy1 = region
            changed = int((np.abs(cur[iy0:iy1, ix0:ix1] - self.sent_map[iy0:iy1, ix0:ix1])
                           > self.settings.change_eps).sum())
            self.sent_map[iy0:iy1, ix0:ix1] = cur[iy0:iy1, ix0:ix1]
        ix0, iy0, ix1, iy1 = region
        self.version += 1
        msg = MapUpdate(t=now, ix0=ix0, iy0=iy0, ix1=ix1, iy1=iy1, cells=self.sent_map[iy0:iy1, ix0:ix1].copy(),
                        resolution=g.resolution, origin_x=g.origin_x, origin_y=g.origin_y, nx=g.nx, ny=g.ny,
                        full=full, version=self.version, changed_cells=changed)
        self.last_update = msg
        await self.publish("map.update", msg)
        self.ms["update"] = (time.perf_counter() - t0) * 1000.0

    # --- the obstacle-server -------------------------------------------------------------------
    def add_virtual_obstacle(self, polygon: object, label: str = "") -> VirtualObstacle:
        """Add a virtual obstacle (validated; see obstacles.validate_polygon); it is in the next map.update."""
        ob = self.obstacles.add(polygon, label)
        self.log.info("virtual obstacle %s (%s) added: %d cells", ob.id, ob.label or "no label", int(ob.cells.sum()))
        return ob

    async def record_obstacles(self) -> None:
        """Every virtual obstacle on map.obstacles after a change: the bus holds them, so a restarted map
        service (kill -9) takes them up again."""
        obs = [VirtualObstacleSpec(id=o.id, label=o.label, polygon=[tuple(v) for v in o.polygon.tolist()])
               for o in self.obstacles.obstacles.values()]
        await self.publish("map.obstacles", VirtualObstacles(t=self.clock.now(), obstacles=obs,
                                                             next_id=self.obstacles._next))

    async def setup(self) -> None:
        """Resume after a restart: the newest drawn boundary (map.boundary) and virtual obstacles (map.obstacles)."""
        env = await self.bus.latest("map.boundary")
        if env is not None and not env.msg.museum_default:
            try:
                self.obstacles.set_boundary(env.msg.polygon)
                self.log.info("resumed the drawn operational boundary (%d vertices)", len(env.msg.polygon))
            except InvalidPolygon as e:
                self.log.warning("the newest map.boundary cannot be restored: %s", e)
        env = await self.bus.latest("map.obstacles")
        if env is not None:
            for o in env.msg.obstacles:
                try:
                    self.obstacles.add(o.polygon, o.label, obstacle_id=o.id)
                except MapError as e:
                    self.log.warning("virtual obstacle %s cannot be restored: %s", o.id, e)
            self.obstacles._next = max(self.obstacles._next, env.msg.next_id)
            self.log.info("resumed %d virtual obstacles", len(self.obstacles.obstacles))

    def remove_virtual_obstacle(self, obstacle_id: str) -> VirtualObstacle:
        ob = self.obstacles.remove(obstacle_id)
        self.log.info("virtual obstacle %s removed", obstacle_id)
        return ob

    async def set_boundary(self, polygon: object | None) -> np.ndarray:
        """Redraw the operational boundary (None: the museum file's); the robot must stay inside it. It is in
        the next map.update, and on map.boundary for colli's virtual boundary sensor (§4.1.2)."""
        old = self.obstacles.boundary
        b = self.obstacles.set_boundary(polygon)
        latest = self.beliefs.latest()
        if latest is not None and not self.obstacles.inside(latest.x, latest.y):
            self.obstacles.set_boundary(None if old is self.obstacles.museum_boundary else old)
            raise InvalidPolygon(f"the robot at ({latest.x:.2f}, {latest.y:.2f}) would be outside the boundary",
                                 "robot_outside")
        self.log.info("operational boundary %s: %d vertices", "reset to the museum's" if polygon is None else "drawn",
                      len(b))
        await self.publish("map.boundary", BoundaryUpdate(t=self.clock.now(), polygon=b,
                                                          museum_default=polygon is None))
        return b

    @on("map.obstacles.cmd")
    async def on_obstacle_command(self, msg: ObstacleCommand) -> None:
        """The operator's obstacle-server commands over the bus (web_position, §4.1.2); answered on
        map.obstacles.reply."""
        out = {"ok": True, "error": "", "reason": "", "detail": "", "added": ""}
        try:
            if msg.action == "add_obstacle":
                out["added"] = self.add_virtual_obstacle(msg.polygon, msg.label).id
            elif msg.action == "remove_obstacle":
                self.remove_virtual_obstacle(msg.obstacle_id)
            elif msg.action == "set_boundary":
                await self.set_boundary(msg.polygon)
            elif msg.action == "reset_boundary":
                await self.set_boundary(None)
        except InvalidPolygon as e:
            out.update(ok=False, error="invalid_input", reason=e.reason, detail=str(e))
        except UnknownObstacle as e:
            out.update(ok=False, error="not_found", detail=str(e))
        except TooManyObstacles as e:
            out.update(ok=False, error="conflict", detail=str(e))
        b = self.obstacles.boundary
        await self.publish("map.obstacles.reply", ObstacleState(
            t=self.clock.now(), command_id=msg.id, **out,
            obstacles=[ob.as_dict() for ob in self.obstacles.obstacles.values()],
            boundary=[] if b is None else b.tolist(), museum_default=b is self.obstacles.museum_boundary),
            maxlen=200)

    # --- status --------------------------------------------------------------------------------
    def figures(self) -> dict:
        u = self.last_update
        return {
            "grid": {"nx": self.grid.nx, "ny": self.grid.ny, "resolution": self.grid.resolution,
                     "origin": [self.grid.origin_x, self.grid.origin_y]},
            "models": {"laser": getattr(self.laser_mapper, "model", None).__class__.__name__,
                       "sonar": self.sonar_mapper.model.__class__.__name__},
            "scans_integrated": dict(self.integrated_scans),
            "scans_skipped": dict(self.skipped),
            "pending_scans": len(self.pending),
            "people_beams": self.people_beams,
            "unexplained_readings": dict(self.unexplained),
            "persistent_cells": int(self.persistence.persistent(self.clock.now()).sum()),
            "tracked_moving_people": self.tracked_people,
            "sonar_readings_explained_by_laser": self.laser_vetoed,
            "label_mismatches": self.label_mismatch,
            "virtual_obstacles": len(self.obstacles.obstacles),
            "version": self.version,
            "last_update": None if u is None else {"t": u.t, "region": [u.ix0, u.iy0, u.ix1, u.iy1],
                                                   "full": u.full, "changed_cells": u.changed_cells},
            "ms_per_scan": {k: round(v, 3) for k, v in self.ms.items()},
        }

    def report(self) -> dict:
        return super().report() | {"scans_integrated": dict(self.integrated_scans),
                                   "scans_skipped": dict(self.skipped), "version": self.version}


@dataclass(frozen=True)
class _Belief(PoseEstimate):
    scan_seq: int = -1


def _xyt(p: PoseEstimate | None) -> tuple[float, float, float] | None:
    return None if p is None else (p.x, p.y, p.theta)


def make_node(bus: Bus, clock: Clock, settings: MapSettings | None = None) -> MapNode:
    return MapNode(bus, clock, settings)
