import json
from pathlib import Path

import numpy as np
import pytest
from gatedepth import HW_DIR
from gatedepth.gates import GateConfig, SliceGate, default_gates, delay_to_range_m
from gatedepth.profiles import (
    AnalyticProfiles,
    ChebyshevProfiles,
    Profiles,
    ShiftedProfiles,
    calibration_id_of,
    load_default_profiles,
    profiles_for,
)
from numpy.polynomial import chebyshev

SHARED = Path(HW_DIR).parent.parent / "shared" / "data"


def test_shipped_calibration_is_the_released_one_and_its_id_is_the_hash():
    cal = json.loads((HW_DIR / "profiles" / "calibration.json").read_text())
    released = np.loadtxt(HW_DIR / "profiles" / "cheb_coef_real_degree6.txt")
    assert np.array_equal(np.asarray(cal["chebyshev"]["coefficients"]), released)
    assert cal["dark_levels"] == [87.0, 70.0, 87.0]
    p = load_default_profiles()
    assert p.calibration_id == cal["calibration_id"]
    assert p.calibration_id == calibration_id_of(released, default_gates(), [87, 70, 87])
    # Any change of gates gives another id.
    g = GateConfig.from_ring_fields([[f[0] + 1, *f[1:]] for f in default_gates().as_ring_fields()], 1)
    assert calibration_id_of(released, g, [87, 70, 87]) != p.calibration_id
    if (SHARED / "profiles").is_dir():
        assert np.allclose(np.loadtxt(SHARED / "profiles" / "cheb_coef_real_degree6.txt"), released)


def test_calibrated_profiles_equal_the_series_inside_the_valid_range():
    p = load_default_profiles()
    r = np.linspace(3, 80, 500)
    expected = np.stack([chebyshev.chebval(r, p.coefficients[:, i]) for i in range(3)], -1)
    assert np.allclose(p(r), np.clip(expected, 0, None))
    assert isinstance(p, Profiles)


def test_profiles_stay_finite_bounded_and_continuous_beyond_the_valid_range():
    p = load_default_profiles()
    r = np.linspace(0, 1000, 200001)
    c = p(r)
    assert c.shape == (r.size, 3)
    assert np.isfinite(c).all() and (c >= 0).all()
    assert c[r > 96].max() < 200  # the raw series is > 1e4 at 150 m
    assert np.abs(np.diff(c, axis=0)).max() < 2.0  # no jumps on a 5 mm grid
    # Shape expected of the slices: 0 falls, 1 peaks in the middle, 2 rises from ~40 m.
    assert c[r == 3.0][0, 0] > c[r == 30.0][0, 0] > c[r == 60.0][0, 0]
    assert p(np.array([70.0]))[0, 2] > 5 * p(np.array([30.0]))[0, 2]


def test_analytic_model_with_the_fitted_gates_reproduces_the_calibration():
    p = load_default_profiles()
    peak = p.series(np.linspace(3, 95, 400)).max(axis=0)
    r = np.linspace(8, 95, 400)
    # Rectangular pulse and gate cannot reproduce the smooth real edges exactly ...
    assert (np.abs(p.tail(r) - p.series(r)).max(axis=0) / peak < 0.25).all()
    # ... but they must match where the tail takes over from the series.
    r = np.linspace(80, 95, 100)
    assert (np.abs(p.tail(r) - p.series(r)).max(axis=0) / peak < 0.10).all()


def test_analytic_profile_is_a_trapezoid_in_range_over_r_squared():
    g = GateConfig((SliceGate(200, 100, 100, 10),) * 3)
    a = AnalyticProfiles(g, system_gain=2.0)
    r0, r1 = delay_to_range_m(100), delay_to_range_m(300)  # support of the overlap
    peak = delay_to_range_m(200)
    r = np.array([r0 - 0.1, (r0 + peak) / 2, peak, r1 + 0.1])
    c = a(r)[:, 0]
    assert c[0] == 0 and c[3] == 0
    assert c[2] == pytest.approx(2.0 * 10 * 100 / peak**2)
    assert c[1] == pytest.approx(2.0 * 10 * 50 / r[1] ** 2)
    assert np.isfinite(a(np.array([0.0]))).all()
    coef = a.chebyshev_coefficients(5, 60)
    assert coef.shape == (7, 3)


def test_gate_delay_shift_moves_the_profile_by_c_dxi_over_2_with_r2_staying():
    cal = load_default_profiles()
    g = GateConfig.from_ring_fields([[f[0] + 40, *f[1:]] for f in cal.gates.as_ring_fields()], 9)
    shifted = profiles_for(g)
    assert isinstance(shifted, ShiftedProfiles)
    ds = delay_to_range_m(40)
    r = np.linspace(20, 80, 50)
    expect = cal(r - ds) * ((r - ds) ** 2 / r**2)[:, None]
    assert np.allclose(shifted(r), expect)


def test_profiles_for_picks_calibrated_shifted_or_analytic():
    cal = load_default_profiles()
    same_other_id = GateConfig(cal.gates.slices, config_id=5)
    assert profiles_for(same_other_id) is cal
    fields = cal.gates.as_ring_fields()
    fields[1][1] += 50
    other = profiles_for(GateConfig.from_ring_fields(fields, 6))
    assert isinstance(other, AnalyticProfiles)
    assert isinstance(cal, ChebyshevProfiles)
    # More pulses, proportionally more signal.
    fields[1][3] *= 2
    doubled = profiles_for(GateConfig.from_ring_fields(fields, 7))
    r = np.linspace(10, 90, 20)
    assert np.allclose(doubled(r)[:, 1], 2 * other(r)[:, 1])


def test_designed_profiles_in_chebyshev_form_follow_the_analytic_model():
    a = load_default_profiles().tail
    c = a.as_chebyshev(3, 100)
    assert isinstance(c, ChebyshevProfiles) and c.gates == a.gates
    r = np.linspace(0, 300, 30001)
    v = c(r)
    assert np.isfinite(v).all() and (v >= 0).all()
    outside = (r < 3) | (r > 100)
    assert np.allclose(v[outside], a(r)[outside])
    # A degree-6 series cannot follow the trapezoid's corners exactly (as in the paper): within 25 %.
    assert (np.abs(v - a(r)).max(axis=0) / a(r).max(axis=0) < 0.25).all()
