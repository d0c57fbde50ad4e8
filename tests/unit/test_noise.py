import numpy as np
import pytest
from gatedepth.measurement import SensorModel, render_exposures
from gatedepth.noise import block_statistics, estimate_poisson_gaussian, expected_variance
from gatedepth.profiles import load_default_profiles


def test_simulated_noise_mean_and_variance_match_the_model_across_signal_levels():
    s = SensorModel(gain=0.25, read_noise_dn=1.5)
    rng = np.random.default_rng(1)
    levels = np.array([0.0, 20.0, 80.0, 200.0, 500.0])
    amb = np.repeat(levels[:, None], 20000, axis=1)
    z = render_exposures(np.zeros(amb.shape), np.zeros(amb.shape), amb, load_default_profiles(), s, rng)
    for k, level in enumerate(levels):
        for e, dark in enumerate((87, 70, 87, 87)):
            v = z[e, k].astype(float)
            var = expected_variance(level, 0.25, 1.5)
            assert v.mean() == pytest.approx(dark + level, abs=4 * np.sqrt(var / v.size))  # 4 sigma
            assert v.var() == pytest.approx(var, rel=0.05)


def test_laser_signal_is_shot_noise_limited_like_ambient():
    p, s = load_default_profiles(), SensorModel(gain=0.5, read_noise_dn=0.5)
    depth = np.full((1, 40000), 30.0)
    z = render_exposures(depth, np.full(depth.shape, 0.3), 0.0, p, s, np.random.default_rng(4)).astype(float)
    mean_signal = 2 * 0.3 * p(np.array([30.0]))[0]
    for i in range(3):
        assert z[i].mean() - (87, 70, 87)[i] == pytest.approx(mean_signal[i], abs=0.2)
        assert z[i].var() == pytest.approx(expected_variance(mean_signal[i], 0.5, 0.5), rel=0.06)


def test_block_statistic_ignores_gradients():
    yy, xx = np.mgrid[0:64, 0:64]
    plane = (100 + 2.0 * xx + 3.0 * yy).astype(np.uint16)
    _, v = block_statistics(plane)
    assert np.allclose(v, 0.0)


def test_noise_estimator_recovers_known_parameters_from_a_textured_image():
    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[0:720, 0:1280]
    clean = 20 + 180 * (xx / 1280.0) + 30 * ((yy // 90) % 2)  # gradient plus steps
    s = SensorModel(gain=0.08, read_noise_dn=0.9)
    z = render_exposures(np.zeros(clean.shape), np.zeros(clean.shape), clean, load_default_profiles(), s, rng)
    est = estimate_poisson_gaussian([z[3]], [87.0])
    assert est["gain_dn_per_electron"] == pytest.approx(0.08, rel=0.2)
    assert est["read_noise_dn"] == pytest.approx(0.9, abs=0.3)
