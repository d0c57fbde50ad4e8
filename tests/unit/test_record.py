"""`gatedepth record --decode` end to end: gatedd in host mode writes the frame ring, the recording
stores the frame sets as a Gated2Depth-layout dataset with the depth service's decode beside them.
The stored depth and confidence must equal the decoder applied offline to the stored images."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from gatedepth.cli import main
from gatedepth.dataset import CONFIDENCE_DIR, Dataset, DatasetError, DatasetWriter
from gatedepth.decoders import LsqDecoder
from gatedepth.depth_service import NOT_DECODED, shipped_model
from gatedepth.gates import GateConfig, default_gates
from gatedepth.ring import L, RingReader
from host_gatedd import Gatedd, build_host_firmware, camera_images


@pytest.fixture(scope="module")
def built() -> None:
    build_host_firmware()


def recorded(tmp_path: Path, *options: str, stalled: bool = False) -> tuple[Dataset, list[dict]]:
    """Record 2.5 s of gatedd's ring; ``stalled``: the camera answers no exposure (camera errors)."""
    g = Gatedd(tmp_path)
    out = tmp_path / "rec"
    try:
        if stalled:
            g.cam.stalled.set()
            with RingReader(g.ring) as ring:
                deadline = time.monotonic() + 10
                while (fs := ring.latest()) is None or not fs.camera_error:
                    assert time.monotonic() < deadline, "gatedd published no frame set with a camera error"
                    time.sleep(0.05)
        assert main(["record", "--out", str(out), "--ring", str(g.ring), "--seconds", "2.5", *options]) == 0
    finally:
        g.stop()
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert frames, "nothing recorded"
    return Dataset(out), frames


def stored_images(ds: Dataset, frame: dict) -> np.ndarray:
    images = np.concatenate([ds.read_slices(frame["id"]), ds.read_ambient(frame["id"])[None]])
    np.testing.assert_array_equal(images, camera_images(frame["seq"]))  # the camera's, bit for bit
    return images


def test_record_decode_stores_the_models_depth_and_confidence(built, tmp_path, capsys):
    model = shipped_model()
    if model is None:
        pytest.skip("no shipped INT8 model")
    from gatedepth.model_runtime import ModelDecoder

    ds, frames = recorded(tmp_path, "--decode")
    decoder = ModelDecoder(model, threads=1)
    assert f"record: --decode model: model {decoder.card.name}, confidence: " in capsys.readouterr().err
    for f in frames[:2]:
        assert f["decoder"] == "model"
        images = stored_images(ds, f)
        want, valid, conf = decoder.decode_with_confidence(images[:3], images[3], default_gates())
        assert conf is not None
        np.testing.assert_allclose(ds.read_dense(f["id"]), np.where(valid, want, 0.0), rtol=0, atol=1e-4)
        got = ds.read_confidence(f["id"])
        assert got is not None
        np.testing.assert_allclose(got, conf, rtol=0, atol=1e-6)


def test_record_decode_lsq_stores_least_squares_and_no_confidence(built, tmp_path):
    ds, frames = recorded(tmp_path, "--decode", "lsq")
    assert not (ds.root / CONFIDENCE_DIR).exists()
    for f in frames[:2]:
        assert f["decoder"] == "lsq"
        images = stored_images(ds, f)
        gates = GateConfig.from_ring_fields(f["gates"], f["config_id"])
        want, valid = LsqDecoder().decode(images[:3], images[3], gates)
        np.testing.assert_array_equal(ds.read_dense(f["id"]), np.where(valid, want, 0.0))
        assert ds.read_confidence(f["id"]) is None


def test_record_decode_stores_no_estimate_for_a_frame_set_with_a_camera_error(built, tmp_path):
    ds, frames = recorded(tmp_path, "--decode", stalled=True)
    blank = [f for f in frames if f["flags"] & L["GD_FRAME_FLAG_CAMERA_ERROR"]]
    assert blank, frames
    for f in blank:
        assert f["decoder"] == NOT_DECODED
        assert not ds.read_dense(f["id"]).any() and ds.read_confidence(f["id"]) is None


def test_record_without_decode_stores_images_only(built, tmp_path):
    ds, frames = recorded(tmp_path)
    assert "decoder" not in frames[0] and ds.read_dense(frames[0]["id"]) is None
    stored_images(ds, frames[0])


def test_model_option_needs_decode_model_and_an_existing_file(tmp_path, capsys):
    ring = tmp_path / "ring"
    ring.write_bytes(b"")
    for options, why in ((["--model", str(ring)], "--model goes with --decode model"),
                         (["--decode", "lsq", "--model", str(ring)], "--model goes with --decode model"),
                         (["--decode", "--model", str(tmp_path / "none.onnx")],
                          f"--model {tmp_path / 'none.onnx'}: no such file")):
        assert main(["record", "--out", str(tmp_path / "o"), "--ring", str(ring), *options]) == 1
        assert why in capsys.readouterr().err
        assert not (tmp_path / "o").exists()


def test_a_confidence_out_of_range_or_without_its_depth_is_refused_before_anything_is_written(tmp_path):
    writer = DatasetWriter(tmp_path)
    images = camera_images(1)
    depth = np.ones((720, 1280), np.float32)
    for conf, depth_arg, why in ((np.full((720, 1280), 1.5, np.float32), depth, "within 0..1"),
                                 (np.full((720, 1280), np.nan, np.float32), depth, "within 0..1"),
                                 (np.zeros((720, 1280), np.float32), None, "needs the depth"),
                                 (np.zeros((72, 128), np.float32), depth, r"\(72, 128\) != image")):
        with pytest.raises(ValueError, match=why):
            writer.write_sample("s", images, dense_depth=depth_arg, confidence=conf)
        assert not any(tmp_path.iterdir())


def test_a_stored_confidence_out_of_range_is_named(tmp_path):
    writer = DatasetWriter(tmp_path)
    writer.write_sample("s", camera_images(1), dense_depth=np.ones((720, 1280), np.float32),
                        confidence=np.full((720, 1280), 0.5, np.float32))
    ds = Dataset(tmp_path)
    np.testing.assert_array_equal(ds.read_confidence("s"), np.full((720, 1280), 0.5, np.float32))
    np.savez_compressed(tmp_path / CONFIDENCE_DIR / "s.npz", arr_0=np.full((720, 1280), 2.0, np.float32))
    with pytest.raises(DatasetError, match=r"confidence/s\.npz: confidence must be finite and within 0\.\.1"):
        ds.read_confidence("s")
