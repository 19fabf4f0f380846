"""Grid Markov localization (§3.1): initialisation, normalisation, entropy, motion, selective update,
filters, and recovery, on a small test room with synthetic scans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localize import kernels
from services.localize.core import (
    _STENCIL_F,
    _STENCIL_PINV,
    _peak3,
    _quadratic_peak,
    odometry_delta,
    validate_scan,
)
from services.localize.errors import InvalidScan, OdometryJump, OutsideMap
from services.localize.filters import LABEL_FILTERED, LABEL_SKIPPED, LABEL_UNEXPECTED
from services.localize.motion import MotionModel, quadrature
from shared.geometry import compose, normalize_angle
from shared.robot import DEFAULT_ROBOT
from tests.unit.localize.conftest import make_localizer

ANGLES = DEFAULT_ROBOT.laser.angles()
POSE = (1.5, 1.0, 0.3)


def scan_at(asm, x, y, theta, angles=ANGLES, max_range=10.0):
    """Noise-free ranges from (x, y, theta) traced in the laser-visible CAD raster."""
    fine = asm.layers.fine
    g = fine.grid
    out = np.zeros((1, len(angles)), dtype=np.uint16)
    kernels.raytrace_table(fine.visible, g.origin_x, g.origin_y, g.resolution, np.array([x]), np.array([y]),
                           theta + angles, max_range, 0.0, out)
    return (out[0] / 100.0).astype(np.float32)


def total_mass(loc):
    return float(loc.p.sum()) + loc.floor * loc.n_inactive


def test_uniform_initialisation_and_entropy(room_asm):
    loc = room_asm.localizer
    loc.reset_global()
    n = loc.grid.n_states
    assert len(loc.states) == n and np.allclose(loc.p, 1.0 / n)
    assert loc.entropy() == pytest.approx(math.log(n))
    m = loc.marginal_xy()
    assert np.nansum(m) == pytest.approx(1.0)
    assert np.isnan(m[~loc.grid.free]).all()


def test_dirac_initialisation(room_asm):
    loc = room_asm.localizer
    loc.reset_pose(*POSE)
    assert len(loc.states) == 1 and loc.p[0] == 1.0 and loc.floor == 0.0
    assert loc.entropy() == 0.0
    s = loc.summary()
    assert abs(s.cell_pose[0] - POSE[0]) <= loc.grid.resolution / 2
    assert abs(s.cell_pose[2] - POSE[2]) <= loc.grid.dtheta / 2
    assert s.hypotheses.shape == (1, 4) and s.hypotheses[0, 3] == 1.0 and s.residual == 0.0
    for bad in [(4.2, 1.2, 0.0), (-5.0, 1.0, 0.0), (0.05, 1.0, 0.0), (float("nan"), 1.0, 0.0)]:
        with pytest.raises(OutsideMap):
            loc.reset_pose(*bad)                     # inside the exhibit, off the map, in the wall, NaN


def test_the_belief_stays_normalised(room_asm):
    loc = room_asm.localizer
    loc.reset_global()
    for k in range(4):
        x, y, th = 1.5 + 0.1 * k, 1.0 + 0.05 * k, 0.3 + 0.05 * k
        if k:
            assert loc.predict(np.array([0.1, 0.05, 0.05]), 0.125)
        corr = loc.correct("laser", scan_at(room_asm, x, y, th), ANGLES, 10.0)
        assert not corr.reinitialized
        assert total_mass(loc) == pytest.approx(1.0, abs=1e-9)
        assert np.isfinite(loc.p).all() and (loc.p >= loc.threshold).all()
        assert 0 <= loc.floor < loc.threshold


def test_global_localization_in_one_scan(room_asm):
    loc = room_asm.localizer
    loc.reset_global()
    corr = loc.correct("laser", scan_at(room_asm, *POSE), ANGLES, 10.0)
    assert corr.mode == "global" and corr.updated_states == loc.grid.n_states
    assert (corr.labels == LABEL_SKIPPED).sum() == 360 - corr.n_used        # a beam subset, for speed
    s = loc.summary()
    assert math.hypot(s.pose[0] - POSE[0], s.pose[1] - POSE[1]) < 0.1
    assert abs(s.pose[2] - POSE[2]) < math.radians(3)
    assert s.hypotheses[0, 3] > 0.9 and s.entropy < 3.0
    # tracking from there uses every beam and refines the pose inside its cell
    corr = loc.correct("laser", scan_at(room_asm, *POSE), ANGLES, 10.0)
    assert corr.mode == "tracking" and corr.n_used == 360
    s = loc.summary()
    assert math.hypot(s.pose[0] - POSE[0], s.pose[1] - POSE[1]) < 0.05


def test_selective_update_leaves_unlikely_states_alone(room_asm):
    loc = room_asm.localizer
    loc.reset_global()
    loc.correct("laser", scan_at(room_asm, *POSE), ANGLES, 10.0)
    listed = len(loc.states)
    assert listed < loc.grid.n_states / 100                  # two orders of magnitude fewer, as in §3.1.5
    floor = loc.floor
    corr = loc.correct("laser", scan_at(room_asm, *POSE), ANGLES, 10.0)
    assert corr.updated_states == listed                    # only the listed states were updated
    # the states that were not listed still share one value; it only grows by the states that fell below
    assert loc.floor >= floor and loc.floor < loc.threshold
    assert loc.entropy() >= -(loc.p * np.log(loc.p)).sum()


def test_motion_moves_the_mean_and_spreads_like_the_model(room):
    motion = MotionModel(trans_per_m=0.05, rot_per_rad=0.0, rot_per_m=0.06, jitter_xy=0.0, jitter_theta=0.0)
    asm = make_localizer(room, resolution=0.05, angular=1.0, motion=motion)
    loc = asm.localizer
    start = (0.525, 2.325, float(loc.grid.theta(loc.grid.heading_cell(0.0))))   # a state's centre, facing +x
    loc.reset_pose(*start)
    d = 3.0                                                  # along open floor: no mass hits a solid
    assert loc.predict(np.array([d, 0.0, 0.0]))
    ps = loc.poses()
    w = loc.p / loc.p.sum()
    mean = w @ ps
    sig_t, sig_r = 0.05 * d, 0.06 * d
    # E[(x, y)] = start + d E[cos(e_r / 2)] (cos θ0, sin θ0), E[θ] = θ0
    shrink = d * math.exp(-sig_r ** 2 / 8)
    assert mean[0] - start[0] == pytest.approx(shrink * math.cos(start[2]), abs=0.005)
    assert mean[1] - start[1] == pytest.approx(shrink * math.sin(start[2]), abs=0.005)
    assert mean[2] - start[2] == pytest.approx(0.0, abs=0.002)
    dev = ps - mean
    var = (w[:, None] * dev * dev).sum(axis=0)
    # along-track spread from the translational error, across-track from the heading error (d * e_r / 2)
    assert math.sqrt(var[0]) == pytest.approx(sig_t, rel=0.15)
    assert math.sqrt(var[1]) == pytest.approx(d * sig_r / 2, rel=0.15)
    assert math.sqrt(var[2]) == pytest.approx(sig_r, rel=0.1)
    # the banana of Fig. 6: lateral offset and heading error go together, and the ends fall behind
    corr = (w * dev[:, 1] * dev[:, 2]).sum() / math.sqrt(var[1] * var[2])
    assert corr > 0.9
    far = np.abs(dev[:, 1]) > 1.5 * math.sqrt(var[1])
    # x = d cos(e_r / 2): the tails lag by about d (E[e_r^2 | tail] - E[e_r^2]) / 8, here ~1.3 cm
    assert (w[far] @ dev[far, 0]) / w[far].sum() < -0.008
    assert total_mass(loc) == pytest.approx(1.0)


def test_rotation_and_pushes(room_asm):
    loc = room_asm.localizer
    loc.reset_pose(*POSE)
    k0 = int(loc.states[0] % loc.grid.n_theta)
    loc.predict(np.array([0.0, 0.0, 4 * loc.grid.dtheta]))
    assert int(loc.states[np.argmax(loc.p)] % loc.grid.n_theta) == (k0 + 4) % loc.grid.n_theta
    # standing still for a second: the unseen motion (jitter) still reaches the neighbouring cells
    loc.reset_pose(*POSE)
    loc.predict(np.zeros(3), 1.0)
    assert len(loc.states) > 1 and loc.p.max() < 1.0


def test_quadrature_has_the_right_variance():
    for sigma, cell in [(0.01, 0.15), (0.09, 0.15), (0.4, 0.15), (3.0, 0.15)]:
        x, w = quadrature(sigma, cell)
        assert w.sum() == pytest.approx(1.0) and (w >= 0).all()
        assert (w * x).sum() == pytest.approx(0.0, abs=1e-12)
        assert (w * x * x).sum() == pytest.approx(sigma ** 2, rel=0.02)
    assert quadrature(0.0, 0.15)[0].tolist() == [0.0]


def test_every_state_vanishing_reinitialises_globally(room_asm):
    loc = room_asm.localizer
    loc.reset_pose(1.5, 1.0, math.pi)                     # facing the west wall, 1.4 m away
    assert not loc.predict(np.array([3.0, 0.0, 0.0]))      # driving 3 m through it
    assert len(loc.states) == loc.grid.n_states and loc.uniform


def _spread_belief(loc, pose):
    """A belief around `pose`: a Dirac, then the jitter of a second standing still."""
    loc.reset_pose(*pose)
    loc.predict(np.zeros(3), 1.0)


def _person_and_wall_scan(asm, pose):
    ranges = scan_at(asm, *pose)
    # beams that see a plain wall, far from any edge (where the map itself leaves the distance uncertain)
    smooth = np.all([np.abs(np.roll(ranges, k) - ranges) < 0.06 * abs(k) for k in range(-6, 7) if k], axis=0)
    person = np.flatnonzero((ranges > 2.5) & (ranges < 9.0) & smooth)[:12]
    ranges = ranges.copy()
    ranges[person] = 0.9                                  # someone standing 0.9 m away in front of it
    wall = np.setdiff1d(np.flatnonzero(ranges < 9.0), person)
    return ranges, person, wall


def test_distance_filter_drops_a_person_and_keeps_the_wall(room):
    loc = make_localizer(room, filter="distance").localizer
    _spread_belief(loc, POSE)
    ranges, person, wall = _person_and_wall_scan(make_localizer(room), POSE)
    corr = loc.correct("laser", ranges, ANGLES, 10.0)
    assert not corr.used[person].any()
    assert np.isin(corr.labels[person], [LABEL_FILTERED, LABEL_UNEXPECTED]).all()
    assert (corr.labels[person] == LABEL_UNEXPECTED).any()          # what people detection looks for (§3.1.7)
    assert (corr.used[wall]).mean() > 0.95
    assert (corr.stats.p_short[person] > 0.99).all() and (corr.stats.p_short[wall] < 0.9).mean() > 0.95


def test_entropy_filter_decisions_follow_the_entropy_gain(room):
    asm = make_localizer(room, filter="entropy", entropy_random_fraction=0.0)
    loc = asm.localizer
    _spread_belief(loc, POSE)
    p0 = loc.p / loc.p.sum()
    h0 = -(p0 * np.log(p0)).sum()
    ranges, person, wall = _person_and_wall_scan(asm, POSE)
    # brute force: the entropy after incorporating each reading alone (eq. 10)
    setup = loc.sensors["laser"]
    zb = setup.tables.measured_bins(ranges, 10.0)
    dir_idx = setup.dir_index(loc.grid, ANGLES)
    c, k = np.divmod(loc.states, loc.grid.n_theta)
    gains = []
    for i in range(360):
        post = p0 * setup.tables.prob[zb[i], setup.dist[c, dir_idx[k, i]]]
        post /= post.sum()
        gains.append(-(post[post > 0] * np.log(post[post > 0])).sum() - h0)
    gains = np.array(gains)
    corr = loc.correct("laser", ranges, ANGLES, 10.0)
    assert np.allclose(corr.stats.entropy_gain, gains, atol=1e-6)
    assert corr.stats.entropy == pytest.approx(h0)
    assert np.array_equal(corr.used, gains < -0.01 * h0)         # a real decrease of the entropy
    # the person's readings would make the robot (slightly) less certain: filtered, and flagged as an
    # unexpected obstacle; most wall readings confirm the belief and are kept
    assert (corr.labels[person] == LABEL_UNEXPECTED).mean() >= 0.8
    assert corr.used[wall].mean() > 0.5


def test_no_filter_uses_everything(room):
    loc = make_localizer(room, filter="none").localizer
    _spread_belief(loc, POSE)
    ranges, person, _ = _person_and_wall_scan(make_localizer(room), POSE)
    corr = loc.correct("laser", ranges, ANGLES, 10.0)
    assert corr.used.all() and corr.n_used == 360


def test_a_kidnapped_robot_is_found_again(room):
    asm = make_localizer(room, filter="distance", monitor_scans=2)
    loc = asm.localizer
    loc.reset_pose(*POSE)
    truth = (4.8, 3.0, -2.0)                                 # the robot is somewhere else entirely
    relocalized = False
    for _ in range(6):
        loc.predict(np.zeros(3), 0.125)
        corr = loc.correct("laser", scan_at(asm, *truth), ANGLES, 10.0)
        relocalized |= corr.relocalize
    assert relocalized
    s = loc.summary()
    assert math.hypot(s.pose[0] - truth[0], s.pose[1] - truth[1]) < 0.15


def test_validate_scan_rejects_bad_input():
    good = np.full(360, 2.0, np.float32)
    r, a = validate_scan(good, ANGLES, 10.0, 360)
    assert r.dtype == np.float64 and a.shape == (360,)
    bad = good.copy()
    bad[7] = np.nan
    with pytest.raises(InvalidScan, match="NaN"):
        validate_scan(bad, ANGLES, 10.0)
    bad[7] = -1.0
    with pytest.raises(InvalidScan, match="negative"):
        validate_scan(bad, ANGLES, 10.0)
    with pytest.raises(InvalidScan, match="expected 360"):
        validate_scan(good[:100], ANGLES[:100], 10.0, 360)
    with pytest.raises(InvalidScan, match="one angle per range"):
        validate_scan(good, ANGLES[:10], 10.0)
    with pytest.raises(InvalidScan, match="range_max"):
        validate_scan(good, ANGLES, float("inf"))


def test_odometry_delta_and_jumps():
    d = odometry_delta((1.0, 1.0, math.pi / 2), (1.0, 1.1, math.pi / 2 + 0.1), 0.125, 0.9, math.pi / 2)
    assert d == pytest.approx([0.1, 0.0, 0.1], abs=1e-12)
    with pytest.raises(OdometryJump, match="beyond"):
        odometry_delta((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), 0.125, 0.9, math.pi / 2)
    with pytest.raises(OdometryJump):
        odometry_delta((0.0, 0.0, 0.0), (0.0, 0.0, 2.0), 0.125, 0.9, math.pi / 2)
    with pytest.raises(OdometryJump, match="finite"):
        odometry_delta((0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0), 0.125, 0.9, math.pi / 2)


def test_the_particle_filter_baseline_tracks_and_localizes(room_asm):
    from services.localize.particles import ParticleFilter

    loc = room_asm.localizer
    pf = ParticleFilter(loc.grid, loc.sensors["laser"], MotionModel(), 2000, np.random.default_rng(1))
    pf.reset_pose(*POSE)
    x, y, th = POSE
    for _ in range(10):                     # 1 m along the heading, a scan every 10 cm
        pf.predict(np.array([0.1, 0.0, 0.0]), 0.125)
        x, y = x + 0.1 * math.cos(th), y + 0.1 * math.sin(th)
        pf.correct(scan_at(room_asm, x, y, th), ANGLES, 10.0)
    e = pf.estimate()
    assert math.hypot(e[0] - x, e[1] - y) < 0.1 and abs(e[2] - th) < 0.05
    assert pf.weights().sum() == pytest.approx(1.0) and (pf.states() >= 0).all()


def test_a_sampled_global_start_bounds_every_update_and_finds_the_robot(room):
    """global_sample: the start lists no state; each scan weighs a fresh random sample against the rest
    (their mean likelihood standing for the unlisted states'), so no update touches the whole grid."""
    asm = make_localizer(room, filter="distance", global_sample=2000, global_sample_scans=15)
    loc = asm.localizer
    n = loc.grid.n_states
    assert n > 8 * 2000 and len(loc.states) <= 2000 and loc.floor == pytest.approx(1.0 / n)
    assert loc.entropy() == pytest.approx(math.log(n), rel=1e-6)         # uniform, as a global start is
    assert total_mass(loc) == pytest.approx(1.0)
    scan = scan_at(asm, *POSE)
    found = None
    for k in range(15):
        assert loc.predict(np.zeros(3), 0.125)
        corr = loc.correct("laser", scan, ANGLES, 10.0)
        assert corr.mode == "global" and corr.updated_states <= 3 * 2000     # searched cells + uniform sample + kept
        assert total_mass(loc) == pytest.approx(1.0)
        s = loc.summary()
        if found is None and math.hypot(s.pose[0] - POSE[0], s.pose[1] - POSE[1]) < 0.15 \
                and abs(s.pose[2] - POSE[2]) < math.radians(6):
            found = k + 1
    assert loc.searching == 0
    assert found is not None and found <= 8
    s = loc.summary()
    assert math.hypot(s.pose[0] - POSE[0], s.pose[1] - POSE[1]) < 0.15 and s.peak_mass > 0.9


def test_the_estimate_inside_the_mode_is_the_scan_matched_pose(room):
    """On a 20 cm grid the most likely cell's centre is up to 10 cm off; the scan matched to the map's
    distance field puts the estimate within 2 cm of the truth, scan after scan as the robot moves; a start
    far from the mode is refused."""
    asm = make_localizer(room, scan_match_iters=20, scan_match_huber=0.02, scan_match_cutoff=0.2,
                         scan_match_radius=3.0)
    loc = asm.localizer
    truth = np.array([1.53, 1.07, 0.31])
    loc.reset_pose(1.5, 1.1, 0.3)           # where the robot is thought to start: 3 cm and 0.6 deg off
    cells = []
    for step in range(6):
        if step:
            move = (0.12, 0.0, 0.05)
            loc.predict(np.array(move), 0.5)
            truth = np.array(compose(tuple(truth), move))
        loc.correct("laser", scan_at(asm, *truth), ANGLES, 10.0)
        est = loc.summary()
        cells.append(math.hypot(*(est.cell_pose[:2] - truth[:2])))
        assert math.hypot(*(est.pose[:2] - truth[:2])) < 0.02
        assert abs(normalize_angle(est.pose[2] - truth[2])) < math.radians(0.5)
    assert max(cells) > 0.04                 # the grid alone would be that far off
    # a start more than scan_match_radius cells from the mode is refused (the grid's own estimate then)
    assert loc._matched(truth + np.array([0.7, 0.0, 0.0]), est.cell_pose) is None
    assert loc._matched(truth, est.cell_pose) is not None


def test_refine_full_stencil_fit_is_the_least_squares_fit():
    """The sub-cell refinement's precomputed solve for the full 3 x 3 x 3 stencil gives lstsq's peak."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        c = rng.normal(size=3) * 0.3
        f = -((_STENCIL_F - c) ** 2 * rng.uniform(0.5, 3.0, 3)).sum(axis=1) + 0.05 * rng.normal(size=27)
        fast, slow = _quadratic_peak(_STENCIL_F, f, _STENCIL_PINV), _quadratic_peak(_STENCIL_F, f)
        assert fast is not None and np.allclose(fast, slow, atol=1e-9)


def test_without_a_match_the_estimate_carried_by_odometry_holds(room):
    """A scan that matches nowhere (a crowd right in front: every reading 0.4 m) leaves the estimate where
    odometry carries it (scan_match_hold), not at the mode's refined cell."""
    kw = dict(scan_match_iters=20, scan_match_huber=0.02, scan_match_cutoff=0.2, scan_match_radius=3.0)
    for hold in (True, False):
        asm = make_localizer(room, scan_match_hold=hold, **kw)
        loc = asm.localizer
        truth = np.array([1.53, 1.07, 0.31])
        loc.reset_pose(*truth)
        loc.correct("laser", scan_at(asm, *truth), ANGLES, 10.0)
        before = loc.summary().pose
        move = (0.05, 0.0, 0.02)
        loc.predict(np.array(move), 0.2)
        loc.correct("laser", np.full(len(ANGLES), 0.4), ANGLES, 10.0)
        est = loc.summary().pose
        carried = np.array(compose(tuple(before), move))
        if hold:
            assert np.allclose(est, carried, atol=1e-12)
        else:
            assert not np.allclose(est, carried, atol=1e-3)      # the mode's refined cell instead


def test_the_closed_form_peak_is_numpys_solve_where_the_hessian_is_negative_definite():
    rng = np.random.default_rng(8)
    seen = {True: 0, False: 0}
    for _ in range(300):
        c = rng.normal(size=9)
        h = np.array([[2 * c[3], c[6], c[7]], [c[6], 2 * c[4], c[8]], [c[7], c[8], 2 * c[5]]])
        neg = bool(np.max(np.linalg.eigvalsh(h)) < 0)
        peak = _peak3(*c)
        seen[neg] += 1
        assert (peak is not None) == neg
        if neg:
            assert np.allclose(peak, -np.linalg.solve(h, c[:3]), rtol=1e-9, atol=1e-9)
    assert min(seen.values()) > 10
    assert _peak3(*([math.nan] * 9)) is None
