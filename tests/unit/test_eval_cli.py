import json

import numpy as np
import pytest
from gatedepth.cli import main
from gatedepth.dataset import DatasetWriter
from gatedepth.measurement import default_sensor, render_exposures
from gatedepth.metrics import compute_metrics
from gatedepth.profiles import load_default_profiles


def _sim_dataset(root, n=2, h=40, w=60):
    """Small simulated dataset: planes at several ranges, night (no ambient) and day (ambient)."""
    p, s = load_default_profiles(), default_sensor()
    rng = np.random.default_rng(5)
    writer = DatasetWriter(root)
    ids = {"test_day": [], "test_night": []}
    for k in range(n):
        for split, amb in (("test_day", 150.0), ("test_night", 0.0)):
            depth = np.repeat(np.linspace(8, 60, w)[None], h, 0) + k
            depth[:5] = 0  # sky
            alb = np.full((h, w), 0.3)
            ex = render_exposures(depth, alb, amb, p, s, rng)
            sid = f"{split}_{k:03d}"
            lidar = np.where(rng.random((h, w)) < 0.1, depth, 0).astype(np.float32)
            writer.write_sample(sid, ex, depth.astype(np.float32), lidar)
            ids[split].append(sid)
    writer.write_splits(ids)
    return ids


def test_infer_then_eval_on_simulated_data_prints_the_paper_table(tmp_path, capsys):
    ids = _sim_dataset(tmp_path / "sim")
    pred = tmp_path / "pred"
    assert main(["infer", str(tmp_path / "sim"), "--split", "test_day", "--split", "test_night",
                 "--out", str(pred)]) == 0
    capsys.readouterr()
    assert main(["eval", str(tmp_path / "sim"), "--pred", str(pred), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["protocol"] == "sim" and res["method"] == "lsq" and res["clip_m"] == [3.0, 150.0]
    for label in ("day", "night"):
        row = res["rows"][label]
        assert row["images"] == len(ids[f"test_{label}"])
        assert row["mae"] < 1.0 and row["delta1"] > 95 and row["completeness"] > 80
    png = tmp_path / "table.png"
    assert main(["eval", str(tmp_path / "sim"), "--pred", str(pred), "--out-png", str(png),
                 "--error-maps", str(tmp_path / "err")]) == 0
    assert sorted(p.name for p in (tmp_path / "err").iterdir()) == sorted(
        f"{i}_error.png" for v in ids.values() for i in v)
    out = capsys.readouterr().out
    assert "RMSE [m]" in out and "\nday " in out and "\nnight " in out
    assert png.stat().st_size > 1000


def test_real_protocol_uses_lidar_pixels_inside_the_border_crop_only(tmp_path, capsys):
    h, w = 400, 500
    gt_lidar = np.zeros((h, w), np.float32)
    gt_lidar[200, 200] = 20.0
    gt_lidar[200, 250] = 100.0  # clipped to 80 on real data
    gt_lidar[10, 10] = 30.0  # inside the 150 px border: ignored
    dense = np.full((h, w), 50.0, np.float32)  # must be ignored by --real
    ex = np.full((4, h, w), 100, np.uint16)
    DatasetWriter(tmp_path / "r").write_sample("a", ex, dense, gt_lidar)
    pred = np.zeros((h, w), np.float32)
    pred[200, 200] = 22.0
    pred[200, 250] = 90.0
    pred[10, 10] = 1000.0
    (tmp_path / "p").mkdir()
    np.savez_compressed(tmp_path / "p" / "a.npz", arr_0=pred)
    assert main(["eval", str(tmp_path / "r"), "--pred", str(tmp_path / "p"), "--ids", "a", "--real",
                 "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["rows"]["all"]
    assert row["mae"] == pytest.approx(1.0)  # |22-20| = 2 and |80-80| = 0
    assert row["rmse"] == pytest.approx(np.sqrt(2.0))
    assert row["completeness"] == 100.0
    expected = compute_metrics(pred, gt_lidar, None, (3.0, 80.0))
    assert expected["mae"] != pytest.approx(1.0)  # without the crop the border point would count


def test_missing_prediction_names_the_file(tmp_path, capsys):
    _sim_dataset(tmp_path / "sim", n=1)
    (tmp_path / "pred").mkdir()
    assert main(["eval", str(tmp_path / "sim"), "--pred", str(tmp_path / "pred")]) != 0
    assert "pred/test_day_000.npz: prediction missing" in capsys.readouterr().err


def test_a_confidence_beside_the_depth_is_scored_too(tmp_path, capsys):
    ids = _sim_dataset(tmp_path / "sim", n=1)
    pred = tmp_path / "pred"
    pred.mkdir()
    from gatedepth.dataset import Dataset

    ds = Dataset(tmp_path / "sim")
    for sid in ids["test_day"] + ids["test_night"]:
        gt = ds.read_dense(sid)
        depth = np.where(gt > 0, gt, 10.0).astype(np.float32)
        depth[:, 30:] *= 1.5  # the right half wrong by 50 %, and its confidence says so
        conf = np.where(np.arange(60) < 30, 0.9, 0.1)[None].repeat(40, 0).astype(np.float32)
        np.savez_compressed(pred / f"{sid}.npz", depth, confidence=conf)
    assert main(["eval", str(tmp_path / "sim"), "--pred", str(pred), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["confidence"]
    for label in ("day", "night"):
        m = res[label]
        assert m["share_confident"] == pytest.approx(50.0)  # columns 0-29 of the scored rows
        assert m["within_tolerance"] == pytest.approx(50.0) and m["mean_confidence"] == pytest.approx(50.0)
        assert m["delta1_confident"] == 100.0 and m["delta1_rest"] == 0.0
        assert m["brier"] == pytest.approx(0.01)  # (0.9 - 1)^2 and (0.1 - 0)^2
    assert main(["eval", str(tmp_path / "sim"), "--pred", str(pred)]) == 0
    assert "confidence: P(|error| < 5 % of depth)" in capsys.readouterr().out
    # a frame without one: that split has no confidence rows, the other keeps them
    sid = ids["test_day"][0]
    with np.load(pred / f"{sid}.npz") as z:
        depth = z["arr_0"]
    np.savez_compressed(pred / f"{sid}.npz", depth)
    assert main(["eval", str(tmp_path / "sim"), "--pred", str(pred), "--json"]) == 0
    assert set(json.loads(capsys.readouterr().out)["confidence"]) == {"night"}
    # a broken confidence map is refused, naming the file
    for bad, why in ((np.full((40, 60), np.nan, np.float32), "finite and within 0..1"),
                     (np.full((40, 60), 1.5, np.float32), "finite and within 0..1"),
                     (np.zeros((20, 60), np.float32), "confidence of shape (20, 60)")):
        np.savez_compressed(pred / f"{sid}.npz", depth, confidence=bad)
        assert main(["eval", str(tmp_path / "sim"), "--pred", str(pred)]) != 0
        err = capsys.readouterr().err
        assert why in err and f"{sid}.npz" in err
