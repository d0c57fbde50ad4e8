import numpy as np
from gatedepth.measurement import default_sensor, expected_exposures, render_exposures
from gatedepth.profiles import load_default_profiles


def test_noiseless_render_follows_the_released_model():
    p, s = load_default_profiles(), default_sensor()
    depth = np.array([[10.0, 40.0, 70.0, 0.0, np.inf]])
    albedo = np.array([[0.2, 0.5, 0.8, 0.5, 0.5]])
    z = render_exposures(depth, albedo, 0.0, p, s, None)
    assert z.dtype == np.uint16 and z.shape == (4, 1, 5)
    expected = np.clip(np.rint(2 * albedo[0, :3, None] * p(depth[0, :3]) + [87, 70, 87]), 0, 1023)
    assert np.array_equal(z[:3, 0, :3], expected.T)
    # Sky: no return, only dark level.
    assert np.array_equal(z[:, 0, 3], [87, 70, 87, 87]) and np.array_equal(z[:, 0, 4], [87, 70, 87, 87])


def test_saturation_and_ambient_and_attenuation():
    p, s = load_default_profiles(), default_sensor()
    depth = np.full((2, 2), 3.0)
    z = render_exposures(depth, np.ones((2, 2)), 0.0, p, s, None)
    assert (z[0] == 1023).all()  # 2 * 2050 DN at 3 m saturates the 10-bit sensor
    amb = np.full((2, 2), 100.0)
    far = np.zeros((2, 2))
    z = render_exposures(far, np.zeros((2, 2)), amb, p, s, None)
    assert np.array_equal(z[:, 0, 0], [187, 170, 187, 187])
    d = np.full((1, 1), 30.0)
    half = expected_exposures(d, np.ones((1, 1)), 0.0, p, s, attenuation=np.full((1, 1), 0.5))
    full = expected_exposures(d, np.ones((1, 1)), 0.0, p, s)
    assert np.allclose(half[:3], full[:3] / 2)
    back = expected_exposures(far, np.ones((2, 2)), 0.0, p, s, backscatter=np.full((3, 2, 2), 7.0))
    assert np.allclose(back[:3], 7.0) and np.allclose(back[3], 0.0)


def test_default_sensor_has_the_real_frame_noise():
    s = default_sensor()
    assert s.dark_levels[:3] == (87.0, 70.0, 87.0)
    assert 0.0 < s.gain < 1.0 and 0 <= s.read_noise_dn < 3 and s.albedo_scale == 2.0
