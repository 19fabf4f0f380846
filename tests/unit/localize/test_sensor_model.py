"""The perceptual model P(o | dist) (§3.1.2): its tables, its validation and its maximum-likelihood fit."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from services.localize.assets import load_model, save_model
from services.localize.errors import ModelError
from services.localize.sensor_model import (
    SPREAD_LEVELS,
    BeamModel,
    beam_tables,
    bin_probabilities,
    fit_beam_model,
    initial_model,
    model_from_dict,
    parameter_change,
    spread_level,
)

MODEL = BeamModel("laser", 4.0, 0.7, 0.15, 0.1, 0.05, 0.05, 0.01, 0.8, 0.02)


def sample(model: BeamModel, d: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Draw one reading per expected distance from the mixture (the generative model itself)."""
    n = len(d)
    comp = rng.choice(4, n, p=model.weights)
    o = np.empty(n)
    hit = comp == 0
    o[hit] = d[hit] + rng.standard_normal(hit.sum()) * model.sigma(d[hit])
    short = comp == 1
    u = rng.random(short.sum())
    lam, reach = model.lambda_short, d[short]
    o[short] = -np.log(1 - u * (1 - np.exp(-lam * reach))) / lam        # inverse CDF of the truncated exp
    rand = comp == 2
    o[rand] = rng.uniform(0, model.max_range, rand.sum())
    o[comp == 3] = model.max_range
    return np.clip(np.where(o >= model.max_range, model.max_range, o), 0, model.max_range)


def test_every_column_of_the_bin_table_is_a_distribution():
    p = bin_probabilities(MODEL)
    n = MODEL.n_bins
    assert p.shape == (n + 1, n + 1)
    assert np.allclose(p.sum(axis=0), 1.0, atol=1e-9)
    assert (p >= 0).all()
    # expecting 'nothing within range', a max-range reading takes the hit and max parts
    assert p[n, n] == pytest.approx(MODEL.z_hit + MODEL.z_max)
    # a hit is most likely in the expected bin
    assert int(np.argmax(p[:n, 100])) == 100


def test_distance_filter_and_monitor_tables():
    t = beam_tables(MODEL, weight=0.5, short_margin=0.2, long_margin=0.3)
    n = MODEL.n_bins
    assert t.stats.shape == (n + 1, len(SPREAD_LEVELS) * (n + 1), 4)       # the level-0 block comes first
    assert np.allclose(t.stats[..., 0], np.exp(0.5 * np.log(t.prob)), rtol=1e-5)
    # expected 3.0 m (bin 150): 1 m is surely short, 3.0 m is not, 2.8 m is short only without the margin;
    # 3.5 m is long, 3.1 m (within the long margin) is not
    assert t.stats[50, 150, 2] > 0.999 and t.stats[150, 150, 2] < 0.01 and t.stats[175, 150, 3] > 0.99
    assert t.stats[155, 150, 3] < 0.01
    assert beam_tables(MODEL).stats[140, 150, 2] > 0.99 > t.stats[140, 150, 2]
    # a max-range reading is neither short nor long; expecting nothing in range, every reading is short
    assert t.stats[n, 150, 2] == 0 and t.stats[n, 150, 3] == 0
    assert t.stats[100, n, 2] == pytest.approx(1.0)
    assert t.measured_bins(np.array([0.0, 0.019, 0.021, 3.999, 4.0, 5.0]), 4.0).tolist() == [0, 0, 1, 199, 200, 200]


def test_spread_levels_widen_the_hit_part():
    t = beam_tables(MODEL)
    n = MODEL.n_bins
    codes = t.code(np.full(len(SPREAD_LEVELS), 150), np.arange(len(SPREAD_LEVELS)))
    assert codes.tolist() == [k * (n + 1) + 150 for k in range(len(SPREAD_LEVELS))]
    peak = t.prob[150, codes]
    assert np.all(np.diff(peak) < 0)                        # the wider the spread, the flatter P(o | d)
    assert np.allclose(t.prob.sum(axis=0), 1.0)
    # the spread adds to the sensor's own noise in quadrature
    assert MODEL.sigma(3.0, 0.12) == pytest.approx(math.hypot(0.05 + 0.03, 0.12))
    assert spread_level(np.array([0.0, 0.01, 0.02, 0.03, 0.05, 0.1, 0.5, 5.0])).tolist() == [0, 0, 1, 1, 2, 3, 5, 7]


def test_em_recovers_the_parameters_it_sampled_from():
    rng = np.random.default_rng(11)
    d = rng.uniform(0.3, 3.8, 60_000)
    o = sample(MODEL, d, rng)
    fitted = fit_beam_model(o, d, initial_model("laser", 4.0), rng=rng)
    assert fitted.z_hit == pytest.approx(MODEL.z_hit, abs=0.02)
    assert fitted.z_short == pytest.approx(MODEL.z_short, abs=0.02)
    assert fitted.z_rand == pytest.approx(MODEL.z_rand, abs=0.02)
    assert fitted.z_max == pytest.approx(MODEL.z_max, abs=0.005)
    assert fitted.sigma0 == pytest.approx(MODEL.sigma0, abs=0.005)
    assert fitted.sigma1 == pytest.approx(MODEL.sigma1, abs=0.005)
    assert fitted.lambda_short == pytest.approx(MODEL.lambda_short, rel=0.2)
    assert parameter_change(fitted, MODEL) < 0.2
    assert fitted.info["pairs"] == 60_000


def test_em_with_spread_separates_the_sensor_noise_from_the_grid():
    rng = np.random.default_rng(12)
    d = rng.uniform(0.3, 3.8, 40_000)
    spread = rng.choice(SPREAD_LEVELS[:5], 40_000)
    model = replace(MODEL, z_short=0.0, z_rand=0.15, z_max=0.15)
    o = np.where(rng.random(40_000) < 0.7, d + rng.standard_normal(40_000) * model.sigma(d, spread),
                 sample(model, d, rng))
    fitted = fit_beam_model(o, d, initial_model("laser", 4.0), rng=rng, spread=spread)
    assert fitted.sigma0 == pytest.approx(MODEL.sigma0, abs=0.006)
    ignoring = fit_beam_model(o, d, initial_model("laser", 4.0), rng=rng)
    assert ignoring.sigma0 > fitted.sigma0 + 0.02            # without it, the grid's part lands in sigma


def test_fit_refuses_too_little_data():
    with pytest.raises(ModelError, match="at least 100"):
        fit_beam_model(np.ones(10), np.ones(10), MODEL)
    with pytest.raises(ModelError, match="as many"):
        fit_beam_model(np.ones(200), np.ones(100), MODEL)


@pytest.mark.parametrize("change, message", [
    ({"z_hit": 0.9}, "expected 1"),
    ({"sigma0": 0.0}, "sigma0"),
    ({"z_rand": 0.0, "z_hit": 0.8}, "z_rand"),
    ({"lambda_short": float("nan")}, "finite"),
    ({"bin_size": 0.03}, "divides"),
    ({"sensor": "radar"}, "sensor"),
])
def test_invalid_parameters_are_refused(change, message):
    with pytest.raises(ModelError, match=message):
        replace(MODEL, **change)


def test_model_files_round_trip_and_bad_files_name_the_problem(tmp_path):
    path = tmp_path / "m.json"
    save_model(MODEL, path)
    assert load_model(path, "laser") == MODEL
    with pytest.raises(ModelError, match="expected a sonar model"):
        load_model(path, "sonar")
    path.write_text("{not json")
    with pytest.raises(ModelError, match="expected JSON"):
        load_model(path)
    data = MODEL.to_dict()
    del data["sigma1"]
    with pytest.raises(ModelError, match="missing sigma1"):
        model_from_dict(data)
    path.write_text(json.dumps({**MODEL.to_dict(), "extra": 1}))
    with pytest.raises(ModelError, match="unknown fields extra"):
        load_model(path)
    with pytest.raises(ModelError, match="readable"):
        load_model(tmp_path / "missing.json")


def test_shipped_models_load():
    from services.localize.assets import default_model_path

    for sensor in ("laser", "sonar"):
        m = load_model(default_model_path(sensor), sensor)
        assert m.info.get("fitted") is True
        assert 0.5 < m.z_hit < 1.0 if sensor == "laser" else 0.3 < m.z_hit < 1.0
        assert math.isfinite(m.sigma0) and m.sigma0 < 0.2
