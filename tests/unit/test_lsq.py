import numpy as np
import pytest
from gatedepth.decoders import LsqDecoder, get_decoder, least_squares_for
from gatedepth.gates import GateConfig, default_gates
from gatedepth.lsq import scipy_fit
from gatedepth.measurement import default_sensor, render_exposures
from gatedepth.profiles import load_default_profiles, profiles_for

QUANT_SIGMA = np.sqrt(1 / 12)


def _ramp_scene(profiles, n=3000, peak_dn=900.0):
    """Depth ramp 3-150 m; albedo per range so that the brightest slice reaches ~peak_dn (no saturation)."""
    r = np.linspace(3, 150, n)
    c = profiles(r)
    albedo = np.clip(peak_dn / (2 * c.max(axis=1)), 0, 1)
    return r, albedo, c


def _informative(profiles, r, albedo):
    """Ranges where 10-bit quantisation moves the least-squares range by < 3 cm (1 sigma): the slope
    of the profiles across the albedo direction must be large enough."""
    c = profiles(r)
    dc = np.gradient(c, r, axis=0)
    cc = (c * c).sum(1)
    dperp = np.sqrt(np.maximum((dc * dc).sum(1) - (dc * c).sum(1) ** 2 / cc, 0))
    return QUANT_SIGMA / (2 * albedo * dperp + 1e-12) < 0.03


def test_noiseless_frames_are_inverted_within_0_1_m_where_profiles_are_informative():
    p, s = load_default_profiles(), default_sensor()
    r, albedo, _ = _ramp_scene(p)
    z = render_exposures(r[None], albedo[None], 0.0, p, s, None)
    depth, valid = LsqDecoder().decode(z[:3], z[3], default_gates())
    inf = _informative(p, r, albedo)
    assert inf[r < 80].mean() > 0.5  # most of the paper's range is informative with these profiles
    assert valid[0, inf].all()
    assert np.abs(depth[0, inf] - r[inf]).max() < 0.1


def test_fit_agrees_with_scipy_levenberg_marquardt_on_noisy_pixels():
    p, s = load_default_profiles(), default_sensor()
    r, albedo, _ = _ramp_scene(p, n=400, peak_dn=600)
    rng = np.random.default_rng(3)
    z = render_exposures(r[None], albedo[None], 30.0, p, s, rng)
    solver = least_squares_for(p)
    zz = (z[:3, 0].astype(np.float32) - np.float32([87, 70, 87])[:, None]) - (z[3, 0] - 87.0)
    sel = np.arange(0, 400, 7)
    mine, alpha, res_mine = solver.fit_points(np.ascontiguousarray(zz[:, sel]))
    ref = scipy_fit(p, zz[:, sel].T)

    def residual(rr, zk):
        c = p(np.array(rr))
        a = zk @ c / (c @ c)
        return float(((zk - a * c) ** 2).sum())

    res_ref = np.array([residual(ref[k], zz[:, j].astype(float)) for k, j in enumerate(sel)])
    res_fast = np.array([residual(mine[k], zz[:, j].astype(float)) for k, j in enumerate(sel)])
    # Same optimum (or a better one where scipy's local fit stops in a side minimum).
    assert (res_fast <= res_ref * 1.01 + 0.5).all()
    # Where the range is determined at all (beyond ~122 m only slice 2 sees light, so the residual is
    # flat in r), both land on the same range.
    determined = r[sel] < 115
    close = np.abs(mine - ref) < 0.05
    assert close[determined].mean() > 0.95


def test_non_illuminated_and_negative_albedo_pixels_are_invalid():
    p, s = load_default_profiles(), default_sensor()
    depth = np.array([[0.0, 20.0, 20.0]])
    albedo = np.array([[0.5, 0.01, 0.6]])
    z = render_exposures(depth, albedo, 200.0, p, s, None)
    d, valid = LsqDecoder().decode(z[:3], z[3], default_gates())
    assert not valid[0, 0] and not valid[0, 1] and valid[0, 2]
    assert d[0, 0] == 0 and d[0, 2] == pytest.approx(20.0, abs=0.1)
    # Slices below the ambient: a negative albedo would be needed.
    slices = np.array([[[87 + 10]], [[70 + 80]], [[87 + 10]]], np.uint16)
    amb = np.array([[87 + 100]], np.uint16)
    _, valid = LsqDecoder().decode(slices, amb, default_gates())
    assert not valid[0, 0]


def test_decoding_uses_the_profiles_of_the_frames_gate_settings():
    s = default_sensor()
    base = default_gates()
    moved = GateConfig.from_ring_fields([[f[0] + 30, *f[1:]] for f in base.as_ring_fields()], 4)
    pm = profiles_for(moved)
    r, albedo, _ = _ramp_scene(pm, n=800)
    z = render_exposures(r[None], albedo[None], 0.0, pm, s, None)
    dec = get_decoder("lsq")
    d_right, _ = dec.decode(z[:3], z[3], moved)
    d_wrong, _ = dec.decode(z[:3], z[3], base)
    inf = _informative(pm, r, albedo)
    assert np.abs(d_right[0, inf] - r[inf]).max() < 0.1
    assert np.median(np.abs(d_wrong[0, inf] - r[inf])) > 2.0  # 30 ns = 4.5 m of shift


def test_unknown_decoder_is_a_clear_error():
    from gatedepth.decoders import DecoderUnavailable

    with pytest.raises(DecoderUnavailable, match="unknown decoder 'nope'"):
        get_decoder("nope")


def test_bench_discovers_the_lsq_benchmark(capsys):
    from gatedepth.cli import main
    from gatedepth.commands.bench import discover

    assert "lsq" in discover()
    assert main(["bench", "--list"]) == 0
    assert "lsq" in capsys.readouterr().out.split()
    assert main(["bench", "--only", "nope"]) != 0
    assert "unknown benchmark nope" in capsys.readouterr().err


def _offset_free_reference(profiles, z, grid):
    """Brute force: for every range of ``grid`` the least-squares (alpha, offset) by lstsq, alpha >= 0;
    the range of the smallest residual, nearest first."""
    out = np.empty(z.shape[1])
    cg = profiles(grid)
    for k in range(z.shape[1]):
        best = (np.inf, 0.0)
        for j, c in enumerate(cg):
            a = np.stack([c, np.ones(3)], axis=1)
            coef, *_ = np.linalg.lstsq(a, z[:, k], rcond=None)
            res = float(((z[:, k] - a @ coef) ** 2).sum()) if coef[0] > 0 else np.inf
            if res < best[0] - 1e-9:
                best = (res, grid[j])
        out[k] = best[1]
    return out


def test_without_an_ambient_exposure_the_ambient_level_is_fitted_as_a_common_offset():
    p, s = load_default_profiles(), default_sensor()
    r, albedo, _ = _ramp_scene(p, n=1200, peak_dn=700)
    z = render_exposures(r[None], albedo[None], 120.0, p, s, None)  # 120 DN of ambient in every slice
    depth, valid = LsqDecoder().decode(z[:3], None, default_gates())
    assert valid[0, (r > 5) & (r < 110)].all()
    band = (r > 8) & (r < 100)  # both ends carry one slice only: offset and return cannot be told apart
    err = np.abs(depth[0] - r)
    assert np.median(err[band]) < 0.05 and np.percentile(err[band], 95) < 0.3
    # Taking the ambient as zero (the paper's baseline) reads the same pixels metres off.
    zero, _ = LsqDecoder(ambient_offset=False).decode(z[:3], None, default_gates())
    assert np.median(np.abs(zero[0] - r)[band]) > 1.0


def test_offset_free_fit_lands_on_the_brute_force_optimum():
    p, s = load_default_profiles(), default_sensor()
    rng = np.random.default_rng(5)
    r, albedo, _ = _ramp_scene(p, n=300, peak_dn=600)
    z = render_exposures(r[None], albedo[None], 90.0, p, s, rng)[:3, 0].astype(np.float32)
    z -= np.float32(s.dark()[:3])[:, None]
    sel = np.flatnonzero((r > 6) & (r < 110))[::5]
    mine, alpha, offset, _ = least_squares_for(p).fit_points_offset_free(np.ascontiguousarray(z[:, sel]))
    ref = _offset_free_reference(p, z[:, sel].astype(np.float64), np.arange(3.0, 150.0, 0.02))
    assert np.median(np.abs(mine - ref)) < 0.03
    assert (np.abs(mine - ref) < 0.5).mean() > 0.95
    lit = alpha > 0
    assert np.median(offset[lit]) == pytest.approx(90.0, abs=5.0)  # the ambient it took out


def test_saturated_pixels_are_left_unanswered_where_the_clipped_fit_reads_them_wrong():
    p, s = load_default_profiles(), default_sensor()
    r, albedo, _ = _ramp_scene(p, n=600, peak_dn=900)
    z = render_exposures(r[None], albedo * 2.5, 0.0, p, s, None)  # the brightest slice clips at 1023
    saturated = (z[:3, 0] >= s.saturation_dn).any(axis=0)
    assert saturated.mean() > 0.3 and (~saturated).any()
    depth, valid = LsqDecoder().decode(z[:3], z[3], default_gates())
    assert not valid[0, saturated].any() and (depth[0, saturated] == 0).all()
    assert valid[0, ~saturated & (r < 100)].all()
    # What the rule keeps out: a fit of the clipped values is metres off on many of these pixels.
    dark = s.dark()
    clipped, answered = least_squares_for(p).fit(z[:3], dark[:3], z[3], float(dark[3]))
    off = np.abs(clipped[0] - r) > 0.05 * r
    assert answered[0, saturated].all() and off[saturated].mean() > 0.3


def test_a_slice_or_ambient_near_full_scale_counts_as_saturated():
    s = default_sensor()
    # A real pixel's full well ends below 1023: a slice at 1012 DN is saturated, at 990 it is not.
    slices = np.array([[[1012, 990]], [[600, 600]], [[120, 120]]], np.uint16)
    amb = np.array([[100, 100]], np.uint16)
    _, valid = LsqDecoder().decode(slices, amb, default_gates())
    assert valid.tolist() == [[False, True]]
    # An ambient exposure at full scale: the ambient level under the slices is not known.
    amb = np.array([[100, s.saturation_dn]], np.uint16)
    _, valid = LsqDecoder().decode(slices, amb, default_gates())
    assert valid.tolist() == [[False, False]]


def test_the_real_cameras_saturated_pixels_lie_at_or_above_the_sensors_saturation_level():
    from gatedepth.dataset import Dataset
    from real_frames import REAL_DAY, REAL_DAY_ID, REAL_NIGHT, REAL_NIGHT_ID

    s = default_sensor()
    for root, sample in ((REAL_NIGHT, REAL_NIGHT_ID), (REAL_DAY, REAL_DAY_ID)):
        values = Dataset(root).read_slices(sample).ravel()
        counts = np.bincount(values, minlength=1024)
        below = counts[s.saturation_dn - 50:s.saturation_dn].mean()  # per DN, just below the level
        pile = counts[s.saturation_dn:s.full_scale + 1]
        # The saturated pile-up starts at the level (ten times the density just below it) ...
        assert pile.mean() > 10 * below, root.name
        # ... and most of it is below the 10-bit full scale, where a test at 1023 would miss it.
        assert pile[-1] < 0.5 * pile.sum(), root.name
