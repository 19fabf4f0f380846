"""Sensor interpretation (§3.2.2): the cell encoding, the hand-made models, back-propagation, the network."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compose.commands.train_sensor_net import generate_patterns, split_by_pose
from services.map.interpretation import (
    HandLaserModel,
    HandSonarModel,
    InterpretationError,
    InterpretationNetwork,
    RingGeometry,
    _backprop,
    balanced_log_loss,
    class_weights,
    default_ring,
    encode_cells,
    hand_model,
    ring_from_angles,
    train_network,
    weights_path,
)

SONAR = default_ring("sonar")


# --- the encoding --------------------------------------------------------------------------------

def test_encoding_hand_computed():
    z = np.arange(24, dtype=np.float64) * 0.25 + 0.5          # reading k = 0.5 + k / 4 m
    # straight ahead at 2 m, then 7.5° left (half way to transducer 1), then behind-right
    a = np.radians([0.0, 7.5, -100.0])
    feats, k0 = encode_cells(2.0 * np.cos(a), 2.0 * np.sin(a), 0.0, z, SONAR)
    assert k0.tolist() == [0, 0, 17]                           # -100° = 260° lies past transducer 17 (255°)
    np.testing.assert_allclose(feats[:, 0], 2.0 / SONAR.perceptual_range, rtol=1e-6)
    np.testing.assert_allclose(feats[:, 1], [0.0, 0.5, 5.0 / 15.0], atol=1e-6)
    np.testing.assert_allclose(feats[0, 2:], z[[23, 0, 1, 2]] / 6.5, rtol=1e-6)
    np.testing.assert_allclose(feats[2, 2:], z[[16, 17, 18, 19]] / 6.5, rtol=1e-6)
    # the robot turned by one transducer: the same world cell is now between readings 23 and 0
    feats2, k02 = encode_cells(np.array([2.0]), np.array([0.0]), math.radians(15.0), z, SONAR)
    assert k02[0] == 23 and feats2[0, 1] == pytest.approx(0.0, abs=1e-6)
    # readings beyond range_max are read as range_max
    f3, _ = encode_cells(np.array([1.0]), np.array([0.0]), 0.0, np.full(24, 99.0), SONAR)
    assert np.all(f3[0, 2:] == 1.0)


def test_ring_from_angles():
    ring = ring_from_angles("sonar", np.arange(24) * (2 * math.pi / 24), 6.5, 4.0)
    assert ring.count == 24 and ring.spacing == pytest.approx(math.radians(15)) and SONAR.compatible(ring)
    laser = ring_from_angles("laser", default_ring("laser").angle0 + np.arange(360) * math.pi / 180, 10.0, 5.0)
    assert default_ring("laser").compatible(laser) and not SONAR.compatible(laser)
    with pytest.raises(InterpretationError, match="uniform"):
        ring_from_angles("sonar", np.r_[0.0, 0.3, np.arange(2, 24) * (2 * math.pi / 24)], 6.5, 4.0)
    with pytest.raises(InterpretationError):
        ring_from_angles("sonar", np.array([0.0, 1.0]), 6.5, 4.0)
    with pytest.raises(InterpretationError):
        RingGeometry("sonar", 24, 0.0, 0.1, 6.5, 4.0)               # not a full ring


# --- the hand-made models ------------------------------------------------------------------------

def _cell(ring, rho, beta, z0, z1, zm1=6.5, z2=6.5):
    return np.array([[rho / ring.perceptual_range, beta / ring.spacing, zm1 / ring.range_max,
                      z0 / ring.range_max, z1 / ring.range_max, z2 / ring.range_max]], np.float32)


def test_hand_sonar_model_hand_computed():
    m = HandSonarModel(SONAR)
    # on transducer k0's axis (k0 + 1's cone, 15° away from its axis, misses it)
    assert m.predict(_cell(SONAR, 1.5, 0.0, 3.0, 6.5))[0] == pytest.approx(0.3, abs=1e-6)   # before the echo
    assert m.predict(_cell(SONAR, 3.2, 0.0, 3.0, 6.5))[0] == pytest.approx(0.7, abs=1e-3)   # on its arc
    assert m.predict(_cell(SONAR, 3.8, 0.0, 3.0, 6.5))[0] == pytest.approx(0.5, abs=1e-6)   # behind it
    assert m.predict(_cell(SONAR, 2.0, 0.0, 6.5, 6.5))[0] == pytest.approx(0.4, abs=1e-6)   # no echo
    # half way between two transducers that both echo at 3 m: two weighted occupied readings
    p = m.predict(_cell(SONAR, 3.26, math.radians(7.5), 3.0, 3.0))[0]
    assert 0.7 < p < 0.9


def test_hand_laser_model_hand_computed():
    ring = default_ring("laser")
    m = HandLaserModel(ring)
    assert m.predict(_cell(ring, 2.0, 0.0, 4.0, 9.0))[0] == pytest.approx(0.3, abs=1e-6)
    assert m.predict(_cell(ring, 4.05, 0.0, 4.0, 9.0))[0] == pytest.approx(0.9, abs=1e-6)
    assert m.predict(_cell(ring, 4.5, 0.0, 4.0, 9.0))[0] == pytest.approx(0.5, abs=1e-6)
    # frac > 0.5: the closer beam is k0 + 1
    assert m.predict(_cell(ring, 4.5, 0.8 * ring.spacing, 4.0, 9.0))[0] == pytest.approx(0.3, abs=1e-6)
    assert m.predict(_cell(ring, 4.0, 0.0, 10.0, 10.0))[0] == pytest.approx(0.3, abs=1e-6)   # max range


# --- back-propagation ----------------------------------------------------------------------------

def test_backprop_gradients_match_finite_differences():
    rng = np.random.default_rng(3)
    net = InterpretationNetwork.initial(SONAR, (5, 4), rng)
    for w in net.weights + net.biases:
        w[...] = rng.normal(0, 0.5, w.shape)
    net.weights = [w.astype(np.float64) for w in net.weights]
    net.biases = [b.astype(np.float64) for b in net.biases]
    x = rng.uniform(0, 1, (7, 6))
    y = (rng.random(7) < 0.4).astype(np.float64)
    w = rng.uniform(0.5, 2.0, 7)
    grads, _ = _backprop(net, x, y, w)
    params = net.weights + net.biases

    def loss() -> float:
        _, total = _backprop(net, x, y, w)
        return total / w.sum()

    eps = 1e-6
    for p, g in zip(params, grads, strict=True):
        for idx in [tuple(rng.integers(0, s) for s in p.shape) for _ in range(3)]:
            old = p[idx]
            p[idx] = old + eps
            up = loss()
            p[idx] = old - eps
            down = loss()
            p[idx] = old
            assert g[idx] == pytest.approx((up - down) / (2 * eps), rel=1e-4, abs=1e-8)


def test_balanced_loss_and_weights():
    y = np.array([1, 0, 0, 0], bool)
    w = class_weights(y)
    assert w[0] * 1 == pytest.approx(w[1:].sum())              # both classes weigh the same
    assert balanced_log_loss(np.full(4, 0.5), y) == pytest.approx(math.log(2))
    assert balanced_log_loss(np.array([0.9, 0.1, 0.1, 0.1]), y) == pytest.approx(-math.log(0.9))


def test_network_learns_from_simulated_scans_and_beats_the_hand_model():
    rng = np.random.Generator(np.random.PCG64(7))
    data = generate_patterns("bonn", "sonar", 120, rng, cells_per_pose=500)
    train, held = split_by_pose(data, 0.25)
    assert set(np.unique(train.pose)).isdisjoint(np.unique(held.pose) + int(train.pose.max()) + 1)
    untrained = InterpretationNetwork.initial(SONAR, (16, 16), np.random.Generator(np.random.PCG64(11)))
    before = balanced_log_loss(untrained.predict(held.x), held.y)
    res = train_network(train.x, train.y, held.x, held.y, SONAR, np.random.Generator(np.random.PCG64(11)),
                        hidden=(16, 16), epochs=8, batch=256)
    after = min(res.heldout_loss)
    hand = balanced_log_loss(hand_model(SONAR).predict(held.x), held.y)
    assert after < before - 0.05
    assert res.heldout_loss[-1] < res.heldout_loss[0]
    assert after < hand, f"network {after:.4f} vs hand-made {hand:.4f}"
    assert balanced_log_loss(res.network.predict(held.x), held.y) == pytest.approx(after, abs=1e-6)


# --- persistence and the shipped weights ---------------------------------------------------------

def test_save_and_load_round_trip(tmp_path):
    net = InterpretationNetwork.initial(SONAR, (8,), np.random.default_rng(0))
    net.meta["museums"] = ["bonn"]
    net.save(tmp_path / "w.npz")
    back = InterpretationNetwork.load(tmp_path / "w.npz")
    assert back.ring == SONAR and back.meta["museums"] == ["bonn"]
    x = np.random.default_rng(1).uniform(0, 1, (10, 6)).astype(np.float32)
    np.testing.assert_array_equal(back.predict(x), net.predict(x))


def test_bad_weight_files_are_refused(tmp_path):
    with pytest.raises(InterpretationError, match="cannot read"):
        InterpretationNetwork.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(InterpretationError):
        InterpretationNetwork.load(tmp_path / "junk.npz")
    net = InterpretationNetwork.initial(SONAR, (8,), np.random.default_rng(0))
    net.weights[1] = np.zeros((7, 1), np.float32)                    # does not fit the layer before
    net.save(tmp_path / "bad.npz")
    with pytest.raises(InterpretationError, match="layer 1"):
        InterpretationNetwork.load(tmp_path / "bad.npz")


@pytest.mark.parametrize("sensor", ["sonar", "laser"])
def test_shipped_weights_beat_the_hand_model_in_an_unseen_museum(sensor):
    net = InterpretationNetwork.load(weights_path(sensor))
    ring = default_ring(sensor)
    assert net.ring.compatible(ring) and net.ring.sensor == sensor
    assert "carnegie" not in net.meta["museums"]
    data = generate_patterns("carnegie", sensor, 40, np.random.Generator(np.random.PCG64(5)), ring,
                             cells_per_pose=400)
    nn = balanced_log_loss(net.predict(data.x), data.y)
    hand = balanced_log_loss(hand_model(ring).predict(data.x), data.y)
    assert nn < hand, f"{sensor}: network {nn:.4f} vs hand-made {hand:.4f} nats"
