"""The shipped INT8 generators through ModelDecoder (onnxruntime only, no torch)."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
from gatedepth.card_file import sha256_of
from gatedepth.decoders import get_decoder
from gatedepth.gates import default_gates
from gatedepth.measurement import default_sensor
from gatedepth.model_runtime import (
    PAPER_MODEL,
    REALTIME_MODEL,
    GateMismatchError,
    ModelDecoder,
    ModelIntegrityError,
    ModelSelfTestError,
    card_path_for,
    normalise,
    probe_frame_set,
)
from gatedepth.profiles import profiles_for
from gatedepth_sim import Drive, render_frame_set
from repackaged_models import nan_output_model, reversed_slices_model

SHIPPED = [PAPER_MODEL, REALTIME_MODEL]


@pytest.fixture(scope="module")
def sim_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A simulated night frame the models never saw (seed outside the training data), cropped to
    an odd size so that padding to the stride and cropping back are exercised."""
    scene = Drive(seed=4242, night=True).scene_at(1.0)
    z = render_frame_set(scene, default_gates(), np.random.default_rng(5))
    rows, cols = slice(150, 520), slice(300, 950)  # 370 x 650: not multiples of 16
    # Ground truth only where the laser returns light (reflectance > 0.02): elsewhere no decoder can
    # know the depth (e.g. the simulated near road at grazing incidence returns nothing).
    gt = np.where(scene.albedo[rows, cols] > 0.02, scene.depth[rows, cols], 0.0)
    return z[:3, rows, cols], z[3, rows, cols], gt


@pytest.fixture(scope="module", params=SHIPPED, ids=lambda p: p.stem)
def decoder(request: pytest.FixtureRequest) -> ModelDecoder:
    return ModelDecoder(request.param)


def test_shipped_model_decodes_a_simulated_frame_better_than_a_constant(decoder, sim_frame):
    slices, ambient, gt = sim_frame
    depth, valid = decoder.decode(slices, ambient, default_gates())
    assert depth.shape == valid.shape == slices.shape[1:]
    assert depth.dtype == np.float32 and valid.all()
    assert np.isfinite(depth).all()
    assert depth.min() >= decoder.card.min_depth_m and depth.max() <= decoder.card.max_depth_m
    m = np.isfinite(gt) & (gt > 0)
    g, d = np.clip(gt[m], 3, 150), np.clip(depth[m], 3, 150)
    mae_model = np.mean(np.abs(d - g))
    mae_const = np.mean(np.abs(np.median(g) - g))  # the best constant guess, knowing the answer
    assert mae_model < 0.6 * mae_const


def test_card_describes_the_file_and_the_calibration_it_is_bound_to(decoder):
    assert decoder.card.sha256 == sha256_of(decoder.model_path.read_bytes())
    assert decoder.calibration_id == profiles_for(default_gates()).calibration_id
    assert decoder.gates.same_settings(default_gates())
    assert decoder.matches(default_gates())
    assert card_path_for(decoder.model_path).with_suffix(".md").exists()
    assert decoder.model_path.stat().st_size < 30e6


def test_other_gate_settings_are_a_mismatch_not_silent_depth(decoder, sim_frame):
    gates = default_gates()
    s0 = gates.slices[0]
    moved = dataclasses.replace(gates, slices=(dataclasses.replace(s0, delay_ns=s0.delay_ns + 20.0),
                                               *gates.slices[1:]))
    assert not decoder.matches(moved)
    with pytest.raises(GateMismatchError, match="least squares"):
        decoder.decode(sim_frame[0], sim_frame[1], moved)
    # Only the configuration id differs: same settings, same model.
    assert decoder.matches(dataclasses.replace(gates, config_id=gates.config_id + 7))


def copy_model(tmp_path):
    dst = tmp_path / REALTIME_MODEL.name
    shutil.copyfile(REALTIME_MODEL, dst)
    shutil.copyfile(card_path_for(REALTIME_MODEL), card_path_for(dst))
    return dst


def test_corrupt_model_file_is_refused_by_its_checksum(tmp_path):
    path = copy_model(tmp_path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ModelIntegrityError, match="sha256"):
        ModelDecoder(path)


def test_missing_model_or_card_is_refused_with_a_clear_error(tmp_path):
    path = copy_model(tmp_path)
    card_path_for(path).unlink()
    with pytest.raises(ModelIntegrityError, match="model card missing"):
        ModelDecoder(path)
    with pytest.raises(ModelIntegrityError, match="model card missing"):
        ModelDecoder(tmp_path / "nothing.onnx")
    path2 = copy_model(tmp_path / "b" if (tmp_path / "b").mkdir() is None else tmp_path)
    path2.unlink()
    with pytest.raises(ModelIntegrityError, match="cannot read model file"):
        ModelDecoder(path2)


def test_decoder_registry_builds_the_model_decoder():
    dec = get_decoder("model", model_path=REALTIME_MODEL)
    assert isinstance(dec, ModelDecoder)


def test_normalise_subtracts_each_dark_level_and_the_ambient_above_its_own():
    dark = np.asarray(default_sensor().dark_levels)
    slices = np.stack([np.full((2, 3), 300 + 10 * i, np.uint16) for i in range(3)])
    ambient = np.full((2, 3), int(dark[3]) + 50, np.uint16)
    x = normalise(slices, ambient, dark)
    np.testing.assert_allclose(x[:, 0, 0], (slices[:, 0, 0] - dark[:3] - 50) / 1023.0, rtol=1e-6)
    x0 = normalise(slices, None, dark)
    np.testing.assert_allclose(x0[:, 0, 0], (slices[:, 0, 0] - dark[:3]) / 1023.0, rtol=1e-6)
    with pytest.raises(ValueError, match="ambient"):
        normalise(slices, ambient[:1], dark)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_models_pass_their_self_test(path):
    ModelDecoder(path).self_test()


def test_a_model_that_loads_but_answers_nan_fails_its_self_test(tmp_path):
    dec = ModelDecoder(nan_output_model(tmp_path))  # matches its card: it loads
    with pytest.raises(ModelSelfTestError, match=r"8192 of 8192 probe pixels without a finite depth.*nan"):
        dec.self_test()


def test_a_model_reading_its_slices_in_reverse_fails_its_self_test(tmp_path):
    dec = ModelDecoder(reversed_slices_model(tmp_path))
    with pytest.raises(ModelSelfTestError, match="the near one must come out nearer"):
        dec.self_test()


def test_the_probe_frame_set_moves_from_slice_0_to_slice_2():
    dark = tuple(float(d) for d in default_sensor().dark_levels)
    probe = probe_frame_set(dark)
    signal = probe[:3].astype(float) - np.asarray(dark[:3])[:, None, None]
    left, right = signal[:, :, :8].mean(axis=(1, 2)), signal[:, :, -8:].mean(axis=(1, 2))
    assert left[0] > 4 * left[2] and right[2] > 4 * right[0]
    assert (probe[3] == dark[3]).all() and probe.dtype == np.uint16
