"""The map node on an in-memory bus in simulated time: which pose a scan is mapped at, people labels,
uncertain beliefs, map.update rate, regions and full refreshes, decay of what is no longer seen."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import BeamLabels, Belief, DetectedPeople, LaserScan, MapUpdate, Odometry, Pose
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT

POSE = (5.3, 2.6, math.pi / 2)     # the default museum's home: free floor for several metres north
SPEC = DEFAULT_ROBOT.laser


def belief(t, pose=POSE, entropy=1.0, scan_seq=-1) -> Belief:
    x, y, th = pose
    return Belief(t=t, pose=Pose(x=x, y=y, theta=th), mean=Pose(x=x, y=y, theta=th), cov=np.eye(3) * 1e-4,
                  entropy=entropy, updated_cells=1, hypotheses=np.array([[x, y, th, 1.0]]), scan_seq=scan_seq)


def scan(t, ahead=2.0, odom=(0.0, 0.0, 0.0), others=SPEC.max_range) -> LaserScan:
    r = np.full(360, others, np.float32)
    r[89:91] = ahead                              # the two beams either side of straight ahead
    return LaserScan(t=t, ranges=r, angle_min=float(SPEC.angles()[0]), angle_increment=math.pi / 180,
                     range_min=SPEC.min_range, range_max=SPEC.max_range, odom=Pose(x=odom[0], y=odom[1],
                                                                                   theta=odom[2]))


class Script(Node):
    """Publishes (t, topic, message-maker) entries at their simulated times; records map.update."""

    name = "script"

    def __init__(self, bus, clock, entries) -> None:
        super().__init__(bus, clock)
        self.entries = sorted(entries, key=lambda e: e[0])
        self.updates: list[MapUpdate] = []
        self.scan_seq: dict[float, int] = {}

    @periodic(0.01)
    async def emit(self) -> None:
        now = self.clock.now()
        while self.entries and self.entries[0][0] <= now + 1e-9:
            _, topic, make = self.entries.pop(0)
            msg = make(self)
            await self.publish(topic, msg)
            if topic == "laser.scan":
                self.scan_seq[msg.t] = msg.seq

    @on("map.update")
    def record(self, msg: MapUpdate) -> None:
        self.updates.append(msg)


async def run(entries, seconds, **settings):
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = MapNode(bus, clock, MapSettings(use_sonar=False, **settings))
    script = Script(bus, clock, entries)
    ls = Lockstep([script, node], bus, clock)
    await ls.start()
    await ls.run_for(seconds)
    return node, script


def cell(node, x, y):
    ix, iy = node.grid.world_to_cell(x, y)
    return iy, ix


def ahead_of(pose, d):
    return pose[0] + d * math.cos(pose[2]), pose[1] + d * math.sin(pose[2])


async def test_scans_are_mapped_at_the_belief_moved_by_odometry():
    # the nearest belief is 0.2 s older than the scan (the next one, 0.25 s younger, is further away);
    # odometry says the robot moved 0.6 m forward meanwhile
    # (its odometry frame is rotated: heading 0 there is north in the world)
    entries = [(1.0, "odom", lambda s: Odometry(t=1.0, x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)),
               (1.0, "localize.belief", lambda s: belief(1.0)),
               (1.2, "laser.scan", lambda s: scan(1.2, ahead=2.0, odom=(0.6, 0.0, 0.0))),
               (1.45, "localize.belief", lambda s: belief(1.45, pose=(POSE[0], POSE[1] + 1.5, POSE[2])))]
    node, _ = await run(entries, 2.0)
    g = node.laser_grid
    assert node.integrated_scans["laser"] == 1
    gain = g.logodds - g.target                    # the evidence of the one scan (decayed a little since)
    hit = cell(node, *ahead_of(POSE, 2.6))         # 0.6 + 2.0 m north
    assert 2.1 < gain[hit] <= math.log(0.9 / 0.1) and gain.max() == gain[hit]
    assert gain[cell(node, *ahead_of(POSE, 2.0))] < 0


async def test_people_readings_are_capped_and_labels_are_waited_for():
    """Each scan's labels arrive 0.1 s after its belief; the beams straight ahead read a person."""
    entries = []
    for k in range(10):
        t = 1.0 + 0.125 * k
        entries.append((t, "laser.scan", lambda s, t=t: scan(t, ahead=3.0)))
        entries.append((t, "localize.belief", lambda s, t=t: belief(t, scan_seq=s.scan_seq[t])))

        def labels(s, t=t, person=True):
            r = scan(t, ahead=3.0).ranges
            lab = np.zeros(360, np.uint8)
            lab[89:91] = 2 if person else 0
            return BeamLabels(t=t, scan_seq=s.scan_seq[t], pose=Pose(x=POSE[0], y=POSE[1], theta=POSE[2]),
                              ranges=r, angles=SPEC.angles().astype(np.float32), labels=lab)
        entries.append((t + 0.1, "localize.beams", labels))
    node, _ = await run(entries, 2.4)          # the last scan is mapped at 2.225; no decay has run since
    p = node.laser_grid.probability()[cell(node, *ahead_of(POSE, 3.0))]
    # the first scan is mapped as soon as its belief is in: the node does not know yet that labels come
    assert node.integrated_scans["laser"] == 10 and node.people_beams == 2 * 9
    assert p == pytest.approx(MapSettings().people_cap, abs=1e-4)   # the people cap, though hit 10 times
    assert p < PlanSettings().occupied_threshold                   # people never close a way for the planner


@pytest.mark.parametrize("cap_unexplained", [True, False])
async def test_unlabelled_obstacles_and_uncertain_beliefs(cap_unexplained):
    """An unlabelled echo in open floor (no CAD solid explains it) is capped like a person unless
    cap_unexplained is off, when it reaches full confidence; scans at uncertain beliefs are not mapped."""
    entries = []
    for k in range(10):
        t = 1.0 + 0.125 * k
        entries.append((t, "localize.belief", lambda s, t=t: belief(t, entropy=1.0 if t < 1.6 else 20.0)))
        entries.append((t, "laser.scan", lambda s, t=t: scan(t, ahead=3.0)))
    node, _ = await run(entries, 3.0, decay_tau_s=3600.0, cap_unexplained=cap_unexplained)
    assert node.integrated_scans["laser"] == 5 and node.skipped["uncertain"] == 5
    p = node.laser_grid.probability()[cell(node, *ahead_of(POSE, 3.0))]
    assert p == pytest.approx(MapSettings().people_cap if cap_unexplained else 0.98, abs=1e-3)
    assert node.unexplained["laser"] == (5 * 2 if cap_unexplained else 0)    # 2 echoes in each mapped scan


async def test_map_update_rate_regions_and_full_refresh():
    entries = [(2.0 + 0.125 * k, "localize.belief", lambda s, k=k: belief(2.0 + 0.125 * k)) for k in range(8)]
    # only the two beams straight ahead are valid readings
    entries += [(2.0 + 0.125 * k, "laser.scan", lambda s, k=k: scan(2.0 + 0.125 * k, others=np.nan))
                for k in range(8)]
    node, script = await run(entries, 25.0, full_every_s=10.0, cap_unexplained=False)
    ups = script.updates
    assert ups[0].full and ups[0].cells.shape == (node.grid.ny, node.grid.nx)
    ts = [u.t for u in ups]
    assert min(np.diff(ts)) >= 0.5 - 1e-9                         # <= 2 Hz
    fulls = [u.t for u in ups if u.full]
    assert fulls == pytest.approx([0.0, 10.0, 20.0])
    oy, ox = cell(node, *ahead_of(POSE, 2.0))
    partial = [u for u in ups if not u.full and u.ix0 <= ox < u.ix1 and u.iy0 <= oy < u.iy1]
    assert partial and partial[0].t <= 3.0
    u = partial[0]
    assert u.cells[oy - u.iy0, ox - u.ix0] >= 0.5              # one hit from the free prior 0.1: exactly 0.5
    assert partial[1].cells[oy - partial[1].iy0, ox - partial[1].ix0] > 0.9
    # the region is the bounding box of what changed: the beam's cells from the robot to the hit
    rx, ry = node.grid.world_to_cell(*POSE[:2])
    assert u.ix0 <= rx < u.ix1 and u.iy0 <= ry < u.iy1 and u.iy1 - u.iy0 == oy - ry + 1 and u.ix1 - u.ix0 <= 2
    assert [x.version for x in ups] == list(range(1, len(ups) + 1))


async def test_an_obstacle_no_longer_observed_decays_back_to_free():
    entries = [(1.0 + 0.125 * k, "localize.belief", lambda s, k=k: belief(1.0 + 0.125 * k)) for k in range(8)]
    entries += [(1.0 + 0.125 * k, "laser.scan", lambda s, k=k: scan(1.0 + 0.125 * k)) for k in range(8)]
    node, script = await run(entries, 3.0, decay_tau_s=20.0, cap_unexplained=False)
    iy, ix = cell(node, *ahead_of(POSE, 2.0))
    assert node.integrated()[iy, ix] > 0.9
    clock = node.clock
    ls = Lockstep([script, node], node.bus, clock)
    await ls.run_for(40.0)
    # log-odds relax toward logit(0.1) with tau = 20 s: from logit(0.98), 40 s later P < 0.5
    assert node.integrated()[iy, ix] < 0.5
    view = np.zeros((node.grid.ny, node.grid.nx), np.float32)
    for u in script.updates:
        view[u.iy0:u.iy1, u.ix0:u.ix1] = u.cells
    assert view[iy, ix] < 0.5                                      # and the subscribers were told


def people(t, x, y, track_id, conf=0.95) -> DetectedPeople:
    """detection.people with one track standing (still_s 0: as the tracker says after a jump of its centre)."""
    return DetectedPeople(t=t, tracks=np.array([[x, y, 0.0, 0.0, 0.0, conf]]), ids=np.array([track_id]))


@pytest.mark.parametrize("track", ["jittering", "walking", "coasting"])
async def test_a_standing_persons_cells_persist_though_their_track_jitters_a_walkers_do_not(track):
    """§3.2, §5.3: an echo that stays put for persist_s reaches full confidence even if detection's track of it
    jumps (two visitors closing a door are seen as one cluster, then two: a new id and centre, still_s 0 every
    time) or a track coasts unseen through it (confidence 0.85); a track seen walking through it (0.6 m/s, to
    and fro) makes its cells be forgotten: capped."""
    echo = ahead_of(POSE, 3.0)
    entries = []
    for k in range(56):                                    # 7 s of scans at 8 Hz
        t = 1.0 + 0.125 * k
        entries.append((t, "localize.belief", lambda s, t=t: belief(t)))
        entries.append((t, "laser.scan", lambda s, t=t: scan(t, ahead=3.0)))
        if track == "jittering":                           # +-0.15 m every 0.5 s, a new id every second
            dx, tid = 0.15 if int(t / 0.5) % 2 else -0.15, int(t)
        else:                                              # a triangle wave of 0.6 m amplitude at 0.6 m/s
            ph = ((t - 1.0) * 0.6) % 2.4
            dx, tid = (ph - 0.6 if ph < 1.2 else 1.8 - ph), 7
        conf = 0.85 if track == "coasting" else 0.95
        entries.append((t + 0.05, "detection.people",
                        lambda s, t=t, dx=dx, tid=tid, c=conf: people(t + 0.05, echo[0] + dx, echo[1] + 0.2, tid, c)))
    node, _ = await run(entries, 8.2, decay_tau_s=3600.0)
    p = node.laser_grid.probability()[cell(node, *echo)]
    if track == "walking":
        assert p == pytest.approx(MapSettings().people_cap, abs=1e-3) and node.tracked_people == 1
    else:
        assert p > 0.9 and node.tracked_people == 0        # persistent: at full confidence, a way closed


def test_settings_are_validated():
    with pytest.raises(ValueError):
        MapSettings(update_period=0.2)                             # faster than 2 Hz
    with pytest.raises(ValueError):
        MapSettings(free_prior=0.01, p_min=0.02)
