"""The per-pixel confidence of ``--method model`` (gatedepth.depth_confidence): its cells worked by
hand, the card's refusals, the shipped card re-derived from its counts, its binding to one decode,
and on the real day frame with lidar: confident pixels right more often than the rest."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from gatedepth.dataset import Dataset
from gatedepth.depth_confidence import (
    DEPTH_CONFIDENCE,
    SIGNAL_ROWS,
    DepthConfidence,
    DepthConfidenceError,
    cells,
    shrunk_table,
)
from gatedepth.gates import default_gates
from gatedepth.metrics import REAL_BORDER_PX, REAL_CLIP, evaluation_mask
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder, ModelIntegrityError
from real_frames import REAL_DAY, REAL_DAY_ID

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "models"))
from gatedepth.confidence_metrics import scored  # noqa: E402
from gatedepth_train.depth_confidence import Tally  # noqa: E402

EDGES = np.array([0.01, 0.03, 0.06, 0.12, 0.25])


def card(**over) -> dict:
    """A card whose table entries name their cell: row r, bin b -> (10 r + b) / 100."""
    table = [[(10 * r + b) / 100 for b in range(len(EDGES) + 1)] for r in range(len(SIGNAL_ROWS))]
    return {"tolerance": 0.05, "window_px": 5, "edge_log_ratio": EDGES.tolist(), "table": table, **over}


def test_cells_worked_by_hand():
    # columns 0-19: depth grows by 2 % per column, so a 5 px window spans a log ratio of 4 x 0.02 =
    # 0.08: bin 3 (0.06 <= 0.08 < 0.12); columns 20-39: flat 10 m, bin 0.
    h, w = 9, 40
    depth = np.full((h, w), 10.0, np.float32)
    depth[:, :20] = 10.0 * np.exp(0.02 * np.arange(20, dtype=np.float32)) * np.exp(-0.4)
    slices = np.full((3, h, w), 100, np.uint16)
    slices[0, :, :10] = 300  # laser signal (spread 200 DN) in columns 0-9 only
    c = cells(depth, slices, 5, EDGES)
    assert c.dtype == np.uint8
    unlit_row = len(EDGES) + 1
    assert (c[:, 3:8] == 3).all()  # lit ramp
    assert (c[:, 12:17] == unlit_row + 3).all()  # unlit ramp
    assert (c[:, 24:] == unlit_row + 0).all()  # unlit, flat
    depth[:, 30:] = 20.0  # a step to twice the range: every window that holds both sides is bin 5
    c = cells(depth, slices, 5, EDGES)
    assert (c[:, 28:32] == unlit_row + 5).all() and (c[:, 33:] == unlit_row).all()
    conf = DepthConfidence(card()).confidence(depth, slices)
    assert conf.dtype == np.float32
    np.testing.assert_allclose(conf[:, 5], 0.03)  # row 0, bin 3
    np.testing.assert_allclose(conf[:, 30], 0.15)  # row 1, bin 5


def test_no_estimate_pixels_do_not_raise():
    depth = np.full((8, 8), 10.0, np.float32)
    depth[4, 4] = 0.0  # what a decoder gives where it has no estimate
    slices = np.zeros((3, 8, 8), np.uint16)
    with np.errstate(all="raise"):
        conf = DepthConfidence(card()).confidence(depth, slices)
    assert np.isfinite(conf).all() and conf[4, 4] == pytest.approx(0.15)  # the top bin


@pytest.mark.parametrize("change, why", [
    ({"table": [[0.5] * 6]}, "table has shape"),
    ({"table": [[0.5] * 6, [0.5] * 5 + [1.5]]}, "probabilities in"),
    ({"table": [[0.5] * 6, [0.5] * 5 + [float("nan")]]}, "probabilities in"),
    ({"edge_log_ratio": [0.03, 0.01, 0.06, 0.12, 0.25]}, "positive and increasing"),
    ({"edge_log_ratio": [-0.01, 0.03, 0.06, 0.12, 0.25]}, "positive and increasing"),
    ({"window_px": 4}, "window_px must be odd"),
    ({"rows": ["no laser", "laser"]}, "rows"),
    ({"edge_log_ratio": [0.001 * (i + 1) for i in range(127)]}, "at most 127"),
    ({"tolerance": 0.0}, "tolerance must be in"),
    ({"tolerance": "five"}, "not a valid depth confidence card"),
])
def test_a_bad_card_is_refused_naming_the_file_and_why(tmp_path, change, why):
    path = tmp_path / "depth_confidence.json"
    path.write_text(json.dumps(card(**change)))
    with pytest.raises(DepthConfidenceError, match=why) as err:
        DepthConfidence.load(path)
    assert str(path) in str(err.value)


def test_a_missing_or_unreadable_card_is_refused(tmp_path):
    with pytest.raises(DepthConfidenceError, match="missing"):
        DepthConfidence.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DepthConfidenceError, match="cannot read"):
        DepthConfidence.load(tmp_path / "bad.json")
    other = card()
    del other["table"]
    (tmp_path / "short.json").write_text(json.dumps(other))
    with pytest.raises(DepthConfidenceError, match="not a valid depth confidence card"):
        DepthConfidence.load(tmp_path / "short.json")


def test_a_corrupt_card_stops_the_decoder_and_a_missing_one_only_drops_the_confidence(tmp_path):
    pytest.importorskip("onnxruntime")
    (tmp_path / "bad.json").write_text("[]")
    with pytest.raises(ModelIntegrityError, match="not a valid depth confidence card"):
        ModelDecoder(REALTIME_MODEL, fast_graph="off", confidence=tmp_path / "bad.json")
    dec = ModelDecoder(REALTIME_MODEL, fast_graph="off", confidence=tmp_path / "none.json")
    assert dec.confidence is None and "missing" in dec.confidence_note


def test_shrinking_moves_only_nearly_empty_cells():
    counts, hits = np.array([0, 10, 1_000_000]), np.array([0, 10, 250_000])
    p = hits.sum() / counts.sum()
    t = shrunk_table(counts, hits, 20.0)
    assert t[0] == pytest.approx(p)  # no pixels: the overall fraction
    assert t[1] == pytest.approx((10 + 20 * p) / 30)  # a few: between
    assert t[2] == pytest.approx(0.25, abs=1e-5)  # many: its own fraction


def test_scoring_follows_the_metrics_protocol():
    depth = np.array([[10.0, 10.0, 2.0, 200.0, 10.0]], np.float32)
    gt = np.array([[10.4, 11.0, 2.9, 180.0, 0.0]], np.float32)
    has, hit, d1 = scored(depth, gt, (3.0, 150.0))
    assert has.tolist() == [[True, True, True, True, False]]  # no ground truth, not scored
    # clipped to 3-150 m first: 2 -> 3 against 2.9 is within 5 %; 200 and 180 both read 150
    assert hit.tolist() == [True, False, True, True] and d1.tolist() == [True, True, True, True]


def test_the_shipped_card_is_its_counts_and_binds_the_shipped_decode():
    c = json.loads(DEPTH_CONFIDENCE.read_text())
    np.testing.assert_allclose(c["table"], shrunk_table(c["counts"], c["hits"], c["prior_weight"]), atol=1e-6)
    assert sum(map(sum, c["counts"])) == c["validation"]["pixels"]
    assert c["tolerance"] == 0.05  # the fused decoder's: the ring's confidence plane has one meaning
    assert c["model"] == REALTIME_MODEL.name


@pytest.fixture(scope="module")
def real_day():
    pytest.importorskip("onnxruntime")
    ds = Dataset(REAL_DAY)
    slices = ds.read_slices(REAL_DAY_ID)
    dec = ModelDecoder(REALTIME_MODEL)
    return dec, slices, ds.read_lidar(REAL_DAY_ID)


def test_the_decoder_gives_confidence_only_for_the_decode_it_was_counted_on(real_day):
    dec, slices, _ = real_day
    depth, valid, conf = dec.decode_with_confidence(slices, None, default_gates())
    assert dec.confidence is not None and valid.all()
    np.testing.assert_array_equal(depth, dec.decode(slices, None, default_gates())[0])
    np.testing.assert_array_equal(conf, dec.confidence.confidence(depth, slices))
    unrefined = ModelDecoder(REALTIME_MODEL, refine=None)
    assert unrefined.decode_with_confidence(slices, None, default_gates())[2] is None
    paper = REALTIME_MODEL.parent / "gated2depth_paper_int8.onnx"
    other = ModelDecoder(paper, fast_graph="off")
    assert other.confidence is None and "another model" in other.confidence_note


def test_no_estimate_pixels_get_zero_confidence(real_day, monkeypatch):
    dec, slices, _ = real_day
    real = dec.network_depth

    def broken(s, a):
        out = real(s, a).copy()
        out[0, 0, 100:110, 200:220] = np.nan
        return out

    monkeypatch.setattr(dec, "network_depth", broken)
    depth, valid, conf = dec.decode_with_confidence(slices, None, default_gates())
    assert (~valid).sum() == 200 and (conf[~valid] == 0).all() and (conf[valid] > 0).all()


def test_on_the_real_frame_confident_pixels_are_right_more_often(real_day):
    """Counted on simulated frames only; here the lidar says whether it carries over."""
    dec, slices, gt = real_day
    depth, _, conf = dec.decode_with_confidence(slices, None, default_gates())
    mask = evaluation_mask(gt.shape, REAL_BORDER_PX)
    has, hit, d1 = scored(depth, gt, REAL_CLIP, mask)
    p = conf[has]
    sure = p >= 0.5
    assert 0.1 < sure.mean() < 0.9
    assert d1[sure].mean() > d1[~sure].mean() + 0.05  # measured: 94.7 against 83.1 %
    assert hit[sure].mean() > hit[~sure].mean() + 0.1
    assert abs(p.mean() - hit.mean()) < 0.1  # measured: 0.40 against 0.36
    assert np.mean((p - hit) ** 2) < np.mean((hit.mean() - hit) ** 2)  # beats one number for all
    # the builder's tally reads the same pixels the same way
    tally = Tally(dec.confidence.table.size)
    tally.add(depth, slices, gt, REAL_CLIP, mask)
    report = tally.report(dec.confidence.table.reshape(len(SIGNAL_ROWS), -1))
    assert report["pixels"] == has.sum() and report["delta1_confidence_ge_0.5"] == pytest.approx(
        100 * d1[sure].mean(), abs=0.01)


def test_an_image_without_scored_pixels_is_left_out_of_the_mean():
    from gatedepth.confidence_metrics import aggregate_confidence, confidence_metrics, format_confidence_table

    depth, conf = np.full((4, 4), 10.0, np.float32), np.full((4, 4), 0.8, np.float32)
    empty = confidence_metrics(depth, conf, np.zeros((4, 4), np.float32))
    assert empty["n"] == 0 and np.isnan(empty["brier"])
    right = confidence_metrics(depth, conf, np.full((4, 4), 10.2, np.float32))
    assert right["within_tolerance"] == 100.0 and right["brier"] == pytest.approx(0.04)
    assert np.isnan(right["delta1_rest"])  # no pixel below the threshold
    agg = aggregate_confidence([empty, right])
    assert agg["images"] == 1 and agg["brier"] == pytest.approx(0.04)
    assert "nan" in format_confidence_table([("all", agg)])  # delta1_rest, shown as such


@pytest.mark.parametrize("window", [3, 5, 7])
def test_the_window_extremes_equal_opencv(window):
    """opencv's dilate and erode (not used by the runtime) as an independent implementation."""
    import cv2
    from gatedepth.depth_confidence import window_extremes

    rng = np.random.default_rng(window)
    d = rng.uniform(1, 150, (37, 53)).astype(np.float32)
    d[10:20, 5:30] = 12.5  # flat patches and edges, as depth has
    kernel = np.ones((window, window), np.uint8)
    hi, lo = window_extremes(d, window)
    np.testing.assert_array_equal(hi, cv2.dilate(d, kernel, borderType=cv2.BORDER_REPLICATE))
    np.testing.assert_array_equal(lo, cv2.erode(d, kernel, borderType=cv2.BORDER_REPLICATE))


def test_the_ecu_depth_service_gets_the_same_confidence_without_opencv(tmp_path):
    """The ECU's slot has no opencv (release/gdflash/wheels.py): the depth service must import and
    give the host's confidence without it."""
    pytest.importorskip("onnxruntime")
    import subprocess

    script = tmp_path / "no_cv2.py"
    script.write_text(
        "import sys\n"
        "sys.modules['cv2'] = None  # any import of it now fails, as on the ECU\n"
        "import numpy as np\n"
        "import gatedepth.commands.serve  # noqa: F401  the service's imports\n"
        "from gatedepth.gates import default_gates\n"
        "from gatedepth.model_runtime import ModelDecoder\n"
        "z = np.load(sys.argv[1])\n"
        "conf = ModelDecoder(fast_graph='off').decode_with_confidence(z['s'], None, default_gates())[2]\n"
        "np.save(sys.argv[2], conf)\n")
    ds = Dataset(REAL_DAY)
    slices = ds.read_slices(REAL_DAY_ID)
    np.savez(tmp_path / "in.npz", s=slices)
    env = {**__import__("os").environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "runtime")}
    subprocess.run([sys.executable, str(script), str(tmp_path / "in.npz"), str(tmp_path / "conf.npy")],
                   check=True, env=env)
    want = ModelDecoder(REALTIME_MODEL).decode_with_confidence(slices, None, default_gates())[2]
    np.testing.assert_array_equal(np.load(tmp_path / "conf.npy"), want)
