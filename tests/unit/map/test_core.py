"""Occupancy grids (§3.2): the odds update of Table 3, clamping, people cap, decay, integration (eq. 19)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.map.core import (
    VETO_P,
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
    changed_region,
    integrate_maps,
    logit,
    odds_update,
    scan_pose,
    union,
)
from services.map.interpretation import RingGeometry
from shared.geometry import GridSpec

WIDE = GridParams(p_min=1e-4, p_max=1 - 1e-4, people_cap=0.8, decay_tau=10.0)


def small_grid(nx=6, ny=4, res=1.0, params=WIDE, prior=None) -> OccupancyGrid:
    return OccupancyGrid(GridSpec(0.0, 0.0, res, nx, ny), params, prior)


# --- Table 3 -------------------------------------------------------------------------------------

def test_odds_update_hand_computed():
    assert odds_update(0.5, 0.8) == pytest.approx(0.8)               # the prior 0.5 drops out
    assert odds_update(0.8, 0.8) == pytest.approx(16 / 17)           # odds 4 * 4 = 16
    assert odds_update(0.6, 0.3) == pytest.approx(9 / 23)            # odds 1.5 * 3/7 = 9/14
    assert odds_update(0.2, 0.5) == pytest.approx(0.2)               # an uninformative reading
    assert odds_update(0.8, 0.2) == pytest.approx(0.5)               # equal and opposite evidence


def test_grid_update_equals_table3_step_by_step():
    g = small_grid()
    seq = [0.8, 0.8, 0.3, 0.9, 0.45]
    p = 0.5
    for obs in seq:
        g.update_cells(np.array([1]), np.array([2]), np.array([obs]))
        p = odds_update(p, obs)
        assert g.probability()[1, 2] == pytest.approx(p, abs=1e-6)
    assert g.probability()[0, 0] == 0.5        # untouched cells keep the prior


def test_clamp_lets_fresh_evidence_overturn_old_within_a_few_scans():
    g = small_grid(params=GridParams(p_min=0.02, p_max=0.98, people_cap=0.8, decay_tau=10.0))
    for _ in range(50):
        g.update_cells(np.array([0]), np.array([0]), np.array([0.9]))
    assert g.probability()[0, 0] == pytest.approx(0.98)
    # l_max = logit(0.98) = 3.892; free evidence logit(0.3) = -0.847: still > 0 after 4, < 0 after 5
    for _ in range(4):
        g.update_cells(np.array([0]), np.array([0]), np.array([0.3]))
    assert g.probability()[0, 0] == pytest.approx(1 / (1 + math.exp(-(logit(0.98) + 4 * logit(0.3)))), abs=1e-6)
    assert g.probability()[0, 0] > 0.5
    g.update_cells(np.array([0]), np.array([0]), np.array([0.3]))
    assert g.probability()[0, 0] < 0.5


def test_people_readings_lift_a_cell_only_to_the_cap():
    g = small_grid()
    iy, ix = np.array([0, 1]), np.array([0, 0])
    for _ in range(10):
        g.update_cells(iy, ix, np.array([0.95, 0.95]), people=np.array([True, False]))
    p = g.probability()
    assert p[0, 0] == pytest.approx(0.8, abs=1e-6) and p[1, 0] > 0.999
    # a cell already above the cap keeps its value under a person's reading, and free evidence still works
    g.update_cells(np.array([1]), np.array([0]), np.array([0.95]), people=np.array([True]))
    assert g.probability()[1, 0] > 0.999
    g.update_cells(np.array([0]), np.array([0]), np.array([0.2]), people=np.array([True]))
    assert g.probability()[0, 0] == pytest.approx(odds_update(0.8, 0.2), abs=1e-6)


def test_update_returns_the_changed_region():
    g = small_grid()
    box = g.update_cells(np.array([1, 3]), np.array([4, 2]), np.array([0.7, 0.2]))
    assert box == (2, 1, 5, 4)
    assert g.update_cells(np.array([0]), np.array([0]), np.array([0.5])) is None


# --- decay (changing environments) ---------------------------------------------------------------

def test_decay_toward_the_prior_hand_computed():
    prior = np.full((4, 6), 0.5, np.float32)
    prior[0, :] = 0.1                        # cells the CAD map knows are free decay toward free
    g = small_grid(prior=prior)
    g.update_cells(np.array([0, 2]), np.array([1, 1]), np.array([0.9, 0.9]))
    g.decay(0.0)                             # clears "observed since the last decay"
    l0 = g.logodds.copy()
    g.decay(5.0)                             # tau = 10 s
    f = math.exp(-0.5)
    assert g.logodds[0, 1] == pytest.approx(logit(0.1) + (l0[0, 1] - logit(0.1)) * f, abs=1e-5)
    assert g.logodds[2, 1] == pytest.approx(l0[2, 1] * f, abs=1e-5)
    assert g.logodds[3, 3] == 0.0 and g.logodds[0, 4] == pytest.approx(logit(0.1), abs=1e-6)
    for _ in range(40):
        g.decay(5.0)
    assert g.probability()[2, 1] == pytest.approx(0.5, abs=1e-4)
    assert g.probability()[0, 1] == pytest.approx(0.1, abs=1e-4)


def test_observed_cells_do_not_decay():
    g = small_grid()
    g.update_cells(np.array([0, 1]), np.array([0, 0]), np.array([0.9, 0.9]))
    g.decay(0.0)
    g.update_cells(np.array([0]), np.array([0]), np.array([0.5]))   # observed again (no information)
    before = g.logodds.copy()
    g.decay(10.0)
    assert g.logodds[0, 0] == before[0, 0]
    assert g.logodds[1, 0] == pytest.approx(before[1, 0] * math.exp(-1.0), abs=1e-6)


def test_bad_parameters_and_prior():
    with pytest.raises(MapError):
        GridParams(p_min=0.6)
    with pytest.raises(MapError):
        GridParams(people_cap=0.4)
    with pytest.raises(MapError):
        GridParams(decay_tau=0.0)
    with pytest.raises(MapError):
        small_grid(prior=np.zeros((4, 6)))


# --- integration (eq. 19) and changed regions ----------------------------------------------------

def test_integration_is_the_cellwise_maximum():
    cad = np.array([[1, 0, 0], [0, 0, 0]], np.float32)
    laser = np.array([[0.2, 0.9, 0.1], [0.1, 0.1, 0.1]], np.float32)
    sonar = np.array([[0.3, 0.3, 0.6], [0.05, 0.1, 0.02]], np.float32)
    virtual = np.array([[0, 0, 0], [1, 0, 0]], np.float32)
    out = integrate_maps(cad, laser, sonar, virtual)
    np.testing.assert_array_equal(out, np.array([[1, 0.9, 0.6], [1, 0.1, 0.1]], np.float32))
    assert cad[0, 1] == 0 and laser[1, 0] == np.float32(0.1)   # inputs untouched
    with pytest.raises(MapError):
        integrate_maps()


def test_changed_region():
    old = np.zeros((5, 7), np.float32)
    new = old.copy()
    assert changed_region(new, old, 0.02) is None
    new[1, 2] = 0.5
    new[3, 5] = 0.03
    new[4, 0] = 0.02                         # exactly eps: not a change
    assert changed_region(new, old, 0.02) == (2, 1, 6, 4)
    assert union((0, 0, 2, 2), (3, 1, 4, 5)) == (0, 0, 4, 5)
    assert union(None, (1, 1, 2, 2)) == (1, 1, 2, 2) and union(None, None) is None


# --- laser and ring mappers ----------------------------------------------------------------------

def test_laser_mapper_one_beam_hand_computed():
    g = small_grid(nx=8, ny=3, params=GridParams(p_min=0.01, p_max=0.99, people_cap=0.8, decay_tau=10.0))
    m = LaserMapper(g, LaserRayModel(p_occ=0.9, p_free=0.3, max_range=10.0))
    box = m.integrate((0.5, 1.5, 0.0), np.array([4.0]), 0.0, 0.0, 0.05, 10.0)
    p = g.probability()
    np.testing.assert_allclose(p[1, :4], 0.3, atol=1e-6)
    assert p[1, 4] == pytest.approx(0.9, abs=1e-6)
    assert np.all(p[1, 5:] == 0.5) and np.all(p[0] == 0.5) and np.all(p[2] == 0.5)
    assert box == (0, 1, 5, 2)
    # the same beam read as a person: a second scan lifts the end cell only to the cap
    m.integrate((0.5, 1.5, 0.0), np.array([4.0]), 0.0, 0.0, 0.05, 10.0, people=np.array([True]))
    assert g.probability()[1, 4] == pytest.approx(0.9, abs=1e-6)          # already above the cap
    m.integrate((0.5, 0.5, 0.0), np.array([2.0]), 0.0, 0.0, 0.05, 10.0, people=np.array([True]))
    m.integrate((0.5, 0.5, 0.0), np.array([2.0]), 0.0, 0.0, 0.05, 10.0, people=np.array([True]))
    assert g.probability()[0, 2] == pytest.approx(0.8, abs=1e-6)


def test_persistence_runs_break_on_a_free_view_or_a_gap():
    pe = Persistence((4, 6), persist_s=3.0, gap_s=1.0)
    iy, ix = np.array([0, 0, 3, 0]), np.array([0, 3, 5, 1])      # (0, 1) is the rim beside (0, 0)
    for t in (0.0, 1.0, 2.0):
        assert not pe.observe(t, iy, ix, np.array([True, True, True, True])).any()
    # at 3 s: (0, 0) hit again -> persistent; (0, 1) seen through beside it -> its run goes on (an echo in
    # the neighbourhood); (0, 3) seen through, nothing beside -> run broken; (3, 5) not seen (occluded for
    # less than the gap: its run goes on)
    out = pe.observe(3.0, iy[[0, 1, 3]], ix[[0, 1, 3]], np.array([True, False, False]))
    assert out.tolist() == [True, False, False]                  # only cells with an echo now count
    assert np.argwhere(pe.persistent(3.0)).tolist() == [[0, 0], [0, 1], [3, 5]]
    assert np.isnan(pe.since[0, 3])
    assert pe.observe(3.5, iy[2:3], ix[2:3], np.array([True])).tolist() == [False]   # 1.5 s gap: a new run
    assert pe.since[3, 5] == 3.5
    assert not pe.persistent(4.6)[0, 0]                                            # no echo for 1.6 s
    grid = GridSpec(0.0, 0.0, 1.0, 6, 4)                  # where a tracked person moves: runs end
    pe.forget_near(np.array([grid.cell_to_world(5, 3)], dtype=np.float64), 0.0, grid)
    assert np.isnan(pe.since[3, 5])
    assert pe.since[0, 0] == 0.0                          # a cell away: its run goes on
    with pytest.raises(MapError):
        Persistence((2, 2), persist_s=0.0)


def test_an_echo_that_stays_put_reaches_full_confidence_a_moving_one_stays_capped():
    """§3.2: a stool closes a way; people (capped readings that move) never do."""
    params = GridParams(p_min=0.02, p_max=0.98, people_cap=0.55, decay_tau=10.0)
    g = small_grid(nx=8, ny=3, params=params)
    m = LaserMapper(g, LaserRayModel(p_occ=0.9, p_free=0.3, max_range=10.0), Persistence(g.grid.shape, 1.0, 0.5))
    people = np.array([True])
    for k in range(4):                                  # 0.0 .. 0.75 s: capped
        m.integrate((0.5, 1.5, 0.0), np.array([4.0]), 0.0, 0.0, 0.05, 10.0, people, t=0.25 * k)
        assert g.probability()[1, 4] == pytest.approx(0.55, abs=1e-6)
    m.integrate((0.5, 1.5, 0.0), np.array([4.0]), 0.0, 0.0, 0.05, 10.0, people, t=1.0)
    assert g.probability()[1, 4] == pytest.approx(odds_update(0.55, 0.9), abs=1e-5)   # cap lifted at 1 s
    # a person walking along: every cell is hit once and then seen through; none leaves the cap
    for k in range(12):
        m.integrate((0.5, 0.5, 0.0), np.array([1.0 + 0.5 * k]), 0.0, 0.0, 0.05, 10.0, people, t=2.0 + 0.25 * k)
    assert g.probability()[0].max() <= 0.55 + 1e-6


def test_laser_mapper_rejects_bad_scans():
    m = LaserMapper(small_grid())
    with pytest.raises(InvalidScan):
        m.integrate((math.nan, 0.0, 0.0), np.ones(3), 0.0, 0.1, 0.05, 10.0)
    with pytest.raises(InvalidScan):
        m.integrate((1.0, 1.0, 0.0), np.ones(3), 0.0, 0.1, 0.05, 10.0, people=np.ones(2, bool))
    with pytest.raises(InvalidScan):
        m.integrate((1.0, 1.0, 0.0), np.ones(3), math.inf, 0.1, 0.05, 10.0)


class ConstantModel:
    name = "constant"

    def __init__(self, ring: RingGeometry, p: float) -> None:
        self.ring, self.p = ring, p

    def predict(self, features: np.ndarray) -> np.ndarray:
        return np.full(len(features), self.p, np.float32)


def test_ring_mapper_veto_only_where_the_laser_explains_the_echo_and_sees_free():
    """§3.2.3: an echo the laser sees too puts no occupancy into cells the laser sees free; an echo the laser
    does not explain (glass) keeps its weight there."""
    ring = RingGeometry("sonar", 24, 0.0, 2 * math.pi / 24, 6.5, 3.0)
    seen_free = np.zeros((7, 7), dtype=bool)
    seen_free[:, 4:] = True                           # the laser sees the east half free
    explained = np.zeros(24, dtype=bool)
    explained[:12] = True                             # readings 0..11 (headings 0..165°) lie on laser obstacles
    g = small_grid(nx=7, ny=7)
    RingMapper(g, ConstantModel(ring, 0.7)).integrate((3.5, 3.5, 0.0), np.full(24, 2.0), None, explained,
                                                      seen_free)
    p = g.probability()
    assert p[5, 5] == pytest.approx(odds_update(0.5, VETO_P), abs=1e-6)    # north-east: explained and seen free
    assert p[1, 5] == pytest.approx(0.7, abs=1e-6)                          # south-east: not explained (glass)
    assert p[5, 1] == pytest.approx(0.7, abs=1e-6)                          # north-west: explained, not seen free
    with pytest.raises(InvalidScan):
        RingMapper(g, ConstantModel(ring, 0.7)).integrate((3.5, 3.5, 0.0), np.full(24, 2.0), None,
                                                          explained[:5], seen_free)


def test_ring_mapper_updates_exactly_the_cells_in_perceptual_range():
    ring = RingGeometry("sonar", 24, 0.0, 2 * math.pi / 24, 6.5, 1.0)
    g = small_grid(nx=7, ny=7)
    m = RingMapper(g, ConstantModel(ring, 0.7))
    m.integrate((3.5, 3.5, 0.3), np.full(24, 2.0))
    changed = np.argwhere(g.probability() != 0.5)
    # centres within 1 m of the centre of cell (3, 3): itself and its 4 neighbours
    assert sorted(map(tuple, changed)) == [(2, 3), (3, 2), (3, 3), (3, 4), (4, 3)]
    assert g.probability()[3, 3] == pytest.approx(0.7, abs=1e-6)
    with pytest.raises(InvalidScan):
        m.integrate((3.5, 3.5, 0.0), np.full(23, 2.0))
    with pytest.raises(InvalidScan):
        m.integrate((3.5, 3.5, 0.0), np.full(24, np.nan))


def test_ring_mapper_flags_cells_next_to_a_person_reading():
    ring = RingGeometry("laser", 8, 0.0, 2 * math.pi / 8, 10.0, 1.5)
    g = small_grid(nx=7, ny=7)
    m = RingMapper(g, ConstantModel(ring, 0.99))
    people = np.zeros(8, bool)
    people[0] = True                          # the reading straight ahead (east)
    for _ in range(5):
        m.integrate((3.5, 3.5, 0.0), np.full(8, 5.0), people)
    p = g.probability()
    assert p[3, 4] == pytest.approx(0.8, abs=1e-6)     # east: between readings 0 and 1 -> capped
    assert p[4, 3] > 0.99                              # north: readings 2 and 3 -> not capped


# --- poses ---------------------------------------------------------------------------------------

def test_scan_pose_moves_the_belief_by_odometry():
    b = PoseEstimate(1.0, 1.0, 2.0, math.pi / 2)
    # odometry (own frame, heading 0) moved 1 m forward between belief and scan
    x, y, th = scan_pose(b, (5.0, 5.0, 0.0), (6.0, 5.0, 0.0))
    assert (x, y, th) == pytest.approx((1.0, 3.0, math.pi / 2))
    x, y, th = scan_pose(b, (0.0, 0.0, math.pi / 2), (0.0, 0.0, math.pi))   # turned 90° left
    assert (x, y) == pytest.approx((1.0, 2.0)) and th == pytest.approx(-math.pi)
    assert scan_pose(b, None, (0.0, 0.0, 0.0)) == (1.0, 2.0, math.pi / 2)


def test_pose_history_nearest_and_interpolate():
    h = PoseHistory(horizon=5.0)
    for k in range(10):
        h.add(PoseEstimate(k * 1.0, k * 1.0, 0.0, 0.1 * k))
    assert len(h) == 6                                 # 4..9 within the 5 s horizon
    assert h.nearest(7.4).t == 7.0 and h.nearest(7.6).t == 8.0 and h.nearest(100).t == 9.0
    p = h.interpolate(6.25)
    assert (p.x, p.theta) == pytest.approx((6.25, 0.625))
    assert h.interpolate(0.0).t == 4.0
    h.add(PoseEstimate(8.5, 0, 0, 0))                  # slightly out of order: ignored
    assert h.latest().t == 9.0
    h.add(PoseEstimate(1.0, 0, 0, 0))                  # far back in time: a new time line
    assert len(h) == 1 and h.latest().t == 1.0


def test_ring_mapper_leaves_cells_hidden_behind_the_echoes_alone():
    ring = RingGeometry("sonar", 24, 0.0, 2 * math.pi / 24, 6.5, 3.0)
    g = small_grid(nx=20, ny=20, res=0.5)
    m = RingMapper(g, ConstantModel(ring, 0.7), hidden_margin=0.5)
    z = np.full(24, 1.0)
    z[0] = 6.5                                  # straight east: no echo, everything in range is seen
    m.integrate((5.0, 5.0, 0.0), z)
    changed = g.probability() != 0.5
    gx, gy = g.grid.cell_centers()
    d = np.hypot(gx - 5.0, gy - 5.0)
    bearing = np.degrees(np.arctan2(gy - 5.0, gx - 5.0))
    assert changed[d <= 1.5].all()                               # up to echo + margin: updated
    west = (np.abs(np.abs(bearing) - 180) < 20) & (d > 1.6) & (d <= 3.0)
    east = (np.abs(bearing) < 1) & (d <= 3.0)
    assert not changed[west].any() and changed[east].all()       # hidden behind the echo / seen


def test_unexplained_readings_are_echoes_no_cad_solid_explains():
    from services.map.core import dilate, unexplained_readings
    grid = GridSpec(0.0, 0.0, 0.1, 50, 50)
    solid = np.zeros(grid.shape, dtype=bool)
    solid[:, 40] = True                                   # a wall at x = 4.0-4.1 m
    explains = dilate(solid, 2)
    assert explains[:, 38:43].all() and not explains[:, 37].any() and not explains[:, 43].any()
    pose = (1.0, 2.5, 0.0)
    angles = np.array([0.0, 0.0, 0.0, math.pi / 2, math.pi])
    ranges = np.array([3.0, 1.5, 8.0, 1.0, 0.5])          # the wall, a person, no echo, a person, a person
    got = unexplained_readings(explains, grid, pose, angles, ranges, range_max=8.0)
    assert got.tolist() == [False, True, False, True, True]
    # a sonar cone: explained when any part of the arc reaches the grown wall
    cone = unexplained_readings(explains, grid, (3.3, 2.5, 0.0), np.array([math.pi / 2]), np.array([0.5]),
                                range_max=8.0, half_cone=math.radians(60), rays=5, rim=0.26)
    assert cone.tolist() == [False]
    narrow = unexplained_readings(explains, grid, (3.3, 2.5, 0.0), np.array([math.pi / 2]), np.array([0.5]),
                                  range_max=8.0, half_cone=math.radians(7.5), rays=5, rim=0.26)
    assert narrow.tolist() == [True]


def test_dilate_is_the_disc_of_cell_centres():
    """dilate (through the shared clearance transform) equals the union of the mask shifted by every offset
    of the disc dx^2 + dy^2 <= r^2."""
    from services.map.core import dilate

    rng = np.random.default_rng(4)
    for r in (1, 2, 3, 4, 5, 6):       # the shifted-mask path (r <= SMALL_DILATION) and the transform
        mask = rng.random((23, 31)) < 0.03
        ref = mask.copy()
        ny, nx = mask.shape
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                if dx * dx + dy * dy <= r * r:
                    ys, xs = np.nonzero(mask)
                    yy, xx = ys + dy, xs + dx
                    ok = (yy >= 0) & (yy < ny) & (xx >= 0) & (xx < nx)
                    ref[yy[ok], xx[ok]] = True
        np.testing.assert_array_equal(dilate(mask, r), ref)
    assert not dilate(np.zeros((4, 4), dtype=bool), 2).any()


def test_ring_mapper_with_an_echo_depth_puts_occupancy_only_on_the_echoes_arcs():
    """A visitor's echo 0.5 m off the rim beside readings with no echo: the model's occupancy behind that echo
    and where both closest readings had none is not taken (issue 12: the learned sonar model burned free floor
    round the robot); on the arc and in front of it the model's output stands."""
    ring = RingGeometry("sonar", 24, 0.0, 2 * math.pi / 24, 6.5, 4.0, 0.0, 0.25)
    z = np.full(24, 6.5)
    z[6] = 0.5                                    # north: an echo 0.75 m from the centre
    g = small_grid(nx=40, ny=40, res=0.1)
    m = RingMapper(g, ConstantModel(ring, 0.9), echo_depth=0.3)
    m.integrate((2.0, 2.0, 0.0), z)
    p = g.probability()
    gx, gy = g.grid.cell_centers()
    d = np.hypot(gx - 2.0, gy - 2.0)
    bearing = np.degrees(np.arctan2(gy - 2.0, gx - 2.0))
    north = np.abs(bearing - 90.0) < 5.0
    assert np.allclose(p[north & (np.abs(d - 0.75) <= 0.29)], 0.9, atol=1e-6)    # on the arc: the model's P
    assert np.allclose(p[north & (d > 1.06) & (d < 3.5)], 0.5, atol=1e-6)       # behind it: nothing
    east = np.abs(bearing) < 5.0
    assert np.allclose(p[east & (d > 0.3) & (d < 3.5)], 0.5, atol=1e-6)         # no echo either side: nothing
    free = small_grid(nx=40, ny=40, res=0.1)
    RingMapper(free, ConstantModel(ring, 0.2), echo_depth=0.3).integrate((2.0, 2.0, 0.0), z)
    assert np.allclose(free.probability()[east & (d > 0.3) & (d < 3.5)], 0.2, atol=1e-6)   # free evidence stays


def test_movers_are_tracks_that_got_somewhere_not_ones_that_jittered():
    """§5.3: a standing visitor whose track's centre jumps back and forth by 0.3 m (one cluster, then two) is
    no mover; a visitor walking 0.5 m/s is one after a second; a track coasting unseen (confidence below 0.9)
    is not seen to move however far its estimate slides; a track no longer reported is forgotten."""
    m = Movers(window_s=1.0, dist_m=0.4, confidence=0.9)
    ids = np.array([1, 2, 3])
    flags = []
    for k in range(20):
        t = 0.1 * k
        xy = np.array([[2.0 + (0.3 if k % 2 else 0.0), 1.0],       # jitter
                       [5.0 + 0.5 * t, 1.0],                        # walker
                       [8.0 + 2.0 * t, 1.0]])                       # coasting on a spurious velocity
        conf = np.array([1.0, 1.0, 1.0 if k == 0 else 0.5])
        flags.append(m.update(t, xy, conf, ids))
    flags = np.array(flags)
    assert not flags[:, 0].any()
    assert not flags[:8, 1].any() and flags[9:, 1].all()           # 0.45 m after 0.9 s, then for good
    assert not flags[:, 2].any()
    assert m.update(2.0, np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=int)).shape == (0,)
    assert not m.update(2.1, np.array([[6.0, 1.0]]), np.array([1.0]), np.array([2]))[0]   # forgotten: anew
