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
