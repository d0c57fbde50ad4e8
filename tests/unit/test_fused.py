"""The fused decoder: the network's depth as a prior, the slices' likelihood through the calibrated
profiles and the Poisson-Gaussian noise model, per-pixel MAP and a confidence map."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from gatedepth.decoders import DecoderChooser, LsqDecoder, get_decoder, least_squares_for
from gatedepth.fused import CONFIDENCE_TOLERANCE, FusedDecoder, FusedInputError, FusedSolver, confidence_of
from gatedepth.gates import GateConfig, default_gates
from gatedepth.lsq import VALID_MIN_SPREAD
from gatedepth.measurement import default_sensor, render_exposures
from gatedepth.network_prior import PriorWidth, depth_gradient
from gatedepth.noise import expected_variance
from gatedepth.profiles import load_default_profiles
from gatedepth_sim import Drive, render_frame_set
from scipy.special import erf

SIZE = (320, 180)  # same rays as the 1280x720 camera, at a quarter of the resolution
DRIVES = [(seed, night) for seed in (11, 12, 13, 14) for night in (True, False)]


@pytest.fixture(scope="module")
def fused() -> FusedDecoder:
    return FusedDecoder(threads=1)


@pytest.fixture(scope="module")
def solver() -> FusedSolver:
    return FusedSolver(least_squares_for(load_default_profiles()), default_sensor())


@pytest.fixture(scope="module")
def drives(fused: FusedDecoder) -> list[dict]:
    """Simulated frame sets (randomised drives, day and night) decoded three ways."""
    gates, lsq = default_gates(), LsqDecoder()
    out = []
    for seed, night in DRIVES:
        scene = Drive(seed=seed, night=night, randomize=True, size=SIZE).scene_at(1.0)
        z = render_frame_set(scene, gates, np.random.default_rng(seed))
        lsq_depth, lsq_valid = lsq.decode(z[:3], z[3], gates)
        # The Gated2Depth layout: no ambient exposure, the ambient light stays in the slices; least
        # squares as the paper's baseline runs it, with the ambient taken as zero.
        lsq_alone, lsq_alone_valid = LsqDecoder(ambient_offset=False).decode(z[:3], None, gates)
        raw = z[:3].astype(np.int32)
        out.append({"z": z, "truth": scene.depth, "fused": fused.decode_full(z[:3], z[3], gates),
                    "network": fused.model.decode(z[:3], z[3], gates)[0],
                    "lsq": lsq_depth, "lsq_valid": lsq_valid,
                    "fused_no_ambient": fused.decode_full(z[:3], None, gates),
                    "network_no_ambient": fused.model.decode(z[:3], None, gates)[0],
                    "lsq_no_ambient": lsq_alone, "lsq_no_ambient_valid": lsq_alone_valid,
                    "lit": (raw.max(0) - raw.min(0)) >= VALID_MIN_SPREAD})
    return out


def _metrics(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    err = pred - truth
    ratio = np.maximum(pred / truth, truth / pred)
    return {"mae": float(np.mean(np.abs(err))), "rmse": float(np.sqrt(np.mean(err**2))),
            "ard": float(np.mean(np.abs(err) / truth)), "delta1": float(np.mean(ratio < 1.25))}


def _on_lsq_pixels(drives, suffix: str = "") -> tuple[dict, dict, dict]:
    """Metrics of fused, least squares and the network, pooled over the pixels least squares answers."""
    pred, lsq, net, truth = [], [], [], []
    for d in drives:
        m = d["lsq_valid" if not suffix else f"lsq{suffix}_valid"] & (d["truth"] >= 3) & (d["truth"] <= 150)
        pred.append(d[f"fused{suffix}"].depth[m])
        lsq.append(d[f"lsq{suffix}"][m])
        net.append(d[f"network{suffix}"][m])
        truth.append(d["truth"][m])
    t = np.concatenate(truth)
    assert t.size > 20000
    f, ls, nw = (_metrics(np.concatenate(a), t) for a in (pred, lsq, net))
    return f, ls, nw


def test_lit_pixels_are_at_least_as_good_as_least_squares_on_simulated_drives(drives):
    """On the pixels least squares answers (lit, not saturated). delta1 within 0.2 points: where a
    wrong network (here one scene by day, ~10 m read as ~15 m) meets a measurement washed out by
    bright ambient light, the prior can win (98.74 against 98.84 % on these drives; on drives 21-28
    99.06 against 97.92 %)."""
    f, ls, nw = _on_lsq_pixels(drives)
    assert f["mae"] <= ls["mae"] and f["rmse"] <= ls["rmse"] and f["ard"] <= ls["ard"]
    assert f["delta1"] >= ls["delta1"] - 0.002
    assert f["mae"] < nw["mae"]  # and the slices improve the network where the laser lights the scene


def test_without_an_ambient_exposure_the_ambient_level_is_fitted_not_ignored(drives):
    """Gated2Depth layout: least squares with the ambient taken as zero reads the ambient light in
    the slices as laser return; the fused decoder fits it as an offset common to the slices and
    stays close to what least squares does with an ambient exposure."""
    f, ls, nw = _on_lsq_pixels(drives, "_no_ambient")
    assert f["mae"] <= ls["mae"] and f["rmse"] <= ls["rmse"] and f["ard"] <= ls["ard"]
    assert f["delta1"] >= ls["delta1"]
    with_exposure = _on_lsq_pixels(drives)[1]
    assert f["delta1"] >= with_exposure["delta1"] - 1.0 and f["mae"] <= 1.5 * with_exposure["mae"]


def test_pixels_without_laser_signal_keep_the_network_depth_exactly(drives):
    for d in drives:
        res, lit = d["fused"], d["lit"]
        assert (~lit).any() and lit.any()
        np.testing.assert_array_equal(res.depth[~lit], d["network"][~lit])
        assert not res.measured[~lit].any()
        assert res.measured[lit].mean() > 0.95  # the rest needed a negative return: network kept too
        np.testing.assert_array_equal(res.depth[lit & ~res.measured], d["network"][lit & ~res.measured])


def test_outputs_are_finite_with_confidence_in_0_1(drives):
    for d in drives:
        res = d["fused"]
        assert res.depth.dtype == np.float32 and res.depth.shape == d["truth"].shape
        assert np.isfinite(res.depth).all() and (res.depth > 0).all()
        assert np.isfinite(res.sigma).all() and (res.sigma > 0).all()
        assert (res.confidence >= 0).all() and (res.confidence <= 1).all()


def test_laser_signal_never_lowers_the_confidence_and_raises_it_where_it_determines_the_range(drives, solver):
    for d in drives:
        res = d["fused"]
        dark = np.broadcast_to(np.asarray(default_sensor().dark_levels[:3], np.uint16)[:, None, None],
                               d["z"][:3].shape)
        prior_only = solver.fuse(dark, None, d["network"])  # same prior, no laser signal anywhere
        assert not prior_only.measured.any()
        m = res.measured
        assert (res.sigma[m] <= prior_only.sigma[m] * (1 + 1e-5)).all()
        assert np.median(res.confidence[m]) > np.median(prior_only.confidence[m]) + 0.1


def _plane_scene(albedo_left: float, albedo_right: float, h: int = 24, w: int = 80) -> tuple:
    depth = np.repeat(np.linspace(15.0, 90.0, w)[None], h, 0)
    albedo = np.full((h, w), albedo_left)
    albedo[:, w // 2:] = albedo_right
    return depth, albedo


def test_confidence_is_lower_where_the_slices_carry_no_laser_signal(solver):
    depth, albedo = _plane_scene(0.5, 0.0)  # right half: no laser return (black to the laser)
    depth = np.hstack([depth[:, :40], depth[:, :40]])  # same ranges in both halves
    z = render_exposures(depth, albedo, 60.0, load_default_profiles(), default_sensor(),
                         np.random.default_rng(0))
    prior = (depth * 1.04).astype(np.float32)  # a network 4 % long
    res = solver.fuse(z[:3], z[3], prior)
    left, right = res.confidence[:, :40], res.confidence[:, 40:]
    assert res.measured[:, :40].all() and not res.measured[:, 40:].any()
    assert (left > right).mean() > 0.95
    assert np.median(left) > 0.9 and np.median(right) < 0.8
    np.testing.assert_array_equal(res.depth[:, 40:], prior[:, 40:])
    err, err_prior = np.abs(res.depth - depth)[:, :40], np.abs(prior - depth)[:, :40]
    assert np.median(err) < 0.3 * np.median(err_prior)  # the slices corrected the network's 4 %


def test_a_clear_measurement_overrules_a_wrong_network(solver):
    p, s = load_default_profiles(), default_sensor()
    depth, albedo = _plane_scene(0.4, 0.4)
    z = render_exposures(depth, albedo, 0.0, p, s, np.random.default_rng(1))
    lsq_depth, valid = LsqDecoder().decode(z[:3], z[3], default_gates())
    res = solver.fuse(z[:3], z[3], (depth * 1.3).astype(np.float32))  # network 30 % too far
    assert valid.all() and res.measured.all()
    err_f, err_l = np.abs(res.depth - depth), np.abs(lsq_depth - depth)
    assert np.median(err_f) <= 1.1 * np.median(err_l)  # what the slices say, not the network
    assert (err_f < 0.05 * depth).mean() > 0.98


def _reference_cost(profiles, sensor, prior: PriorWidth, raw, amb, mean, sigma_net, r):
    """J(r) per pixel from the definition, in float64 with Sigma built and inverted explicitly.
    Without an ambient exposure (``amb`` None) the ambient level is a free offset common to the
    slices, fitted together with alpha by two-parameter weighted least squares."""
    dark = sensor.dark()
    r = np.atleast_1d(np.asarray(r, dtype=np.float64))
    out = np.empty((r.size, raw.shape[1]))
    profile = profiles(r)  # (len(r), 3)
    for j in range(raw.shape[1]):
        above = raw[:, j] - dark[:3]
        use = raw[:, j] < sensor.saturation_dn
        cov = np.diag(expected_variance(above, sensor.gain, sensor.read_noise_dn))
        if amb is not None:
            cov = cov + expected_variance(amb[j] - dark[3], sensor.gain, sensor.read_noise_dn)
            zj = (above - (amb[j] - dark[3]))[use]
        else:
            zj = above[use]
        inv = np.linalg.inv(cov[np.ix_(use, use)])
        c = profile[:, use]
        one = np.ones(int(use.sum()))
        cwc, cwz = np.einsum("ki,ij,kj->k", c, inv, c), c @ inv @ zj
        if amb is not None:
            alpha = np.maximum(np.divide(cwz, cwc, out=np.zeros_like(cwc), where=cwc > 0), 0.0)
            offset = np.zeros_like(alpha)
        else:  # normal equations of [alpha, offset] with the design [C, 1]
            cw1, owo, owz = c @ inv @ one, one @ inv @ one, one @ inv @ zj
            det = cwc * owo - cw1**2
            safe = np.where(np.abs(det) > 1e-12, det, 1.0)
            alpha = np.where(np.abs(det) > 1e-12, (owo * cwz - cw1 * owz) / safe, 0.0)
            offset = np.where(np.abs(det) > 1e-12, (cwc * owz - cw1 * cwz) / safe, owz / owo)
            negative = alpha < 0  # no negative laser return: alpha = 0, the offset alone
            alpha = np.where(negative, 0.0, alpha)
            offset = np.where(negative, owz / owo, offset)
        e = zj[None] - alpha[:, None] * c - offset[:, None]
        nu = prior.dof
        out[:, j] = 0.5 * np.einsum("ki,ij,kj->k", e, inv, e) \
            + 0.5 * (nu + 1) * np.log1p((r - mean[j]) ** 2 / (nu * sigma_net[j] ** 2))
    return out


@pytest.mark.parametrize("ambient_exposure", [True, False])
def test_the_answer_is_the_maximum_a_posteriori_range_of_its_definition(drives, solver, ambient_exposure):
    """Against a brute-force search over a 1 cm grid of the cost written out with the full
    covariance matrix (ambient noise shared by the three slices, saturated slices dropped) or, without
    an ambient exposure, with the ambient level as a fitted offset."""
    d = drives[1]  # a day frame: ambient matters
    res = d["fused"] if ambient_exposure else d["fused_no_ambient"]
    net = d["network"] if ambient_exposure else d["network_no_ambient"]
    rng = np.random.default_rng(0)
    lit = np.flatnonzero((d["lit"] & res.measured).ravel())
    idx = rng.choice(lit, size=150, replace=False)
    raw = d["z"][:3].reshape(3, -1)[:, idx].astype(np.float64)
    amb = d["z"][3].reshape(-1)[idx].astype(np.float64) if ambient_exposure else None
    sigma_net = solver.prior.sigma(net, depth_gradient(net)).reshape(-1)[idx]
    mean = net.reshape(-1)[idx]
    profiles, sensor = load_default_profiles(), default_sensor()
    grid = np.arange(3.0, 150.0, 0.01)
    costs = _reference_cost(profiles, sensor, solver.prior, raw, amb, mean, sigma_net, grid)
    answer = res.depth.reshape(-1)[idx]
    at_answer = np.array([_reference_cost(profiles, sensor, solver.prior, raw[:, [j]],
                                          None if amb is None else amb[[j]], mean[[j]], sigma_net[[j]],
                                          answer[[j]])[0, 0] for j in range(idx.size)])
    excess = at_answer - costs.min(axis=0)
    assert (excess < 0.05).mean() >= 0.95  # J in units of log-probability
    assert np.median(excess) < 0.01


def test_non_finite_or_malformed_inputs_are_clear_errors(solver, fused):
    z = render_exposures(np.full((4, 6), 30.0), np.full((4, 6), 0.3), 20.0, load_default_profiles(),
                         default_sensor(), None)
    prior = np.full((4, 6), 30.0, np.float32)
    bad = prior.copy()
    bad[1, 2] = np.nan
    with pytest.raises(FusedInputError, match=r"prior depth: 1 non-finite value"):
        solver.fuse(z[:3], z[3], bad)
    amb = z[3].astype(np.float32)
    amb[0, 0] = np.inf
    with pytest.raises(FusedInputError, match=r"ambient exposure: 1 non-finite"):
        solver.fuse(z[:3], amb, prior)
    slices = z[:3].astype(np.float64)
    slices[2, 3, 5] = np.nan
    with pytest.raises(FusedInputError, match=r"slices: 1 non-finite"):
        solver.fuse(slices, z[3], prior)
    with pytest.raises(FusedInputError, match=r"prior depth: 1 value\(s\) <= 0 m"):
        solver.fuse(z[:3], z[3], np.where(np.arange(24).reshape(4, 6) == 7, 0.0, prior))
    with pytest.raises(FusedInputError, match=r"does not match"):
        solver.fuse(z[:3], z[3], prior[:, :5])
    with pytest.raises(FusedInputError, match=r"slices must be \(3, H, W\)"):
        solver.fuse(z[:2], z[3], prior)


class _BrokenNetwork:
    """A network whose output has NaN in it (as a corrupt or badly quantised model would)."""

    def __init__(self, model) -> None:
        self.model = model

    def matches(self, gates: GateConfig) -> bool:
        return True

    def decode(self, slices, ambient, gates):
        depth, valid = self.model.decode(slices, ambient, gates)
        depth = depth.copy()
        depth[0, :3] = np.nan
        valid = np.isfinite(depth)
        return np.where(valid, depth, 0.0), valid


def test_a_network_answering_nan_is_an_error_not_a_hole(fused, drives):
    broken = FusedDecoder(model=_BrokenNetwork(fused.model), threads=1)  # type: ignore[arg-type]
    z = drives[0]["z"]
    with pytest.raises(FusedInputError, match=r"network output: 3 non-finite"):
        broken.decode_full(z[:3], z[3], default_gates())


def test_prior_width_follows_range_and_edges():
    pw = PriorWidth()
    depth = np.array([[8.0, 30.0, 100.0, 150.0]], np.float32)
    s = pw.sigma(depth, np.zeros_like(depth))
    at_100 = 0.10 + 0.06 * 5 / 32.5  # between the knots at 95 and 127.5 m
    np.testing.assert_allclose(s[0], [0.11 * 8, 0.074 * 30, at_100 * 100, 0.30 * 150], rtol=2e-3)
    edge = pw.sigma(depth, np.full_like(depth, 3.0))  # 3 m per pixel: a depth edge
    np.testing.assert_allclose(edge, np.sqrt(s**2 + (1.45 * 3.0) ** 2), rtol=1e-5)
    assert pw.sigma(np.array([3.0], np.float32), np.zeros(1, np.float32))[0] == pytest.approx(0.9)
    for bad in ({"relative": (0.1,)}, {"knots_m": (3.0, 3.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)}, {"dof": 0.0}):
        with pytest.raises(ValueError, match="prior width"):
            PriorWidth(**bad)  # type: ignore[arg-type]


def test_depth_gradient_is_the_larger_central_difference():
    d = np.array([[10.0, 10.0, 10.0], [10.0, 20.0, 40.0], [10.0, 20.0, 40.0]], np.float32)
    g = depth_gradient(d)
    assert g[1, 1] == pytest.approx(15.0)  # |40 - 10| / 2 along the row
    assert g[0, 2] == pytest.approx(15.0)  # border replicated: |40 - 10| / 2 down the column
    np.testing.assert_array_equal(depth_gradient(d, slice(1, 3)), g[1:3])


def test_confidence_is_the_probability_of_an_error_within_5_percent():
    depth = np.linspace(3, 150, 400, dtype=np.float32)
    sigma = np.geomspace(0.01, 50, 400).astype(np.float32)
    want = erf(CONFIDENCE_TOLERANCE * depth / (math.sqrt(2) * sigma))
    np.testing.assert_allclose(confidence_of(depth, sigma), want, atol=1e-3)


def test_other_gates_fall_back_to_least_squares(fused):
    gates = default_gates()
    other = GateConfig(slices=tuple(replace(s, delay_ns=s.delay_ns + 20.0) for s in gates.slices),  # type: ignore[arg-type]
                       config_id=77)
    chooser = DecoderChooser(fused)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert chooser.choose(gates)[1] is fused
    with pytest.warns(UserWarning, match="config id 77"):
        assert isinstance(chooser.choose(other)[1], LsqDecoder)


def test_fused_is_a_named_decoder():
    dec = get_decoder("fused", threads=1)
    assert isinstance(dec, FusedDecoder) and dec.matches(default_gates())


def test_the_fused_decoders_network_session_answers_like_the_runtimes(fused, drives):
    from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder

    z = drives[0]["z"]
    # busy-waiting threads, the runtime's default; without the refinement, as the fused decoder runs it
    alone = ModelDecoder(REALTIME_MODEL, threads=1, refine=None)
    np.testing.assert_array_equal(fused.model.decode(z[:3], z[3], default_gates())[0],
                                  alone.decode(z[:3], z[3], default_gates())[0])


def test_bench_reports_the_three_decoders_side_by_side(monkeypatch, tmp_path, capsys):
    from gatedepth.benchmarks import fused as bench
    from gatedepth.commands.bench import discover
    from gatedepth_sim.commands.frames import bench_frame_sets

    assert "fused" in discover() and bench.NEEDS_FRAME_SETS
    small = [z[:, 352:720, 320:960].copy() for z in bench_frame_sets(2)]  # a quarter of the frame
    monkeypatch.setattr(bench, "REPEATS", 2)
    r = bench.run(tmp_path, small)
    for key in ("network", "network_no_spin", "lsq", "fused", "fusion_only"):
        assert r[key]["ms"] > 0 and r[key]["fps"] == pytest.approx(1e3 / r[key]["ms"])
    assert r["frame"] == "640x368" and 0 < r["lit_share"] < 1
    assert r["fused_meets_target"] == (r["fused"]["fps"] >= bench.TARGET_FPS)
    text = capsys.readouterr().out
    assert "fused (network + MAP)" in text and "least squares" in text and "real-time INT8 network" in text
    assert (tmp_path / "fused_speed.json").is_file()
