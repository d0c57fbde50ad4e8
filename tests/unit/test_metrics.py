import numpy as np
import pytest
from gatedepth.metrics import aggregate, compute_metrics, evaluation_mask, format_table


def test_metrics_against_hand_computed_values():
    gt = np.array([[10.0, 20.0, 40.0, 0.0]])
    pred = np.array([[12.0, 20.0, 20.0, 5.0]])
    m = compute_metrics(pred, gt, clip=(3.0, 150.0))
    # errors 2, 0, -20 on three gt pixels (the fourth has no ground truth)
    assert m["rmse"] == pytest.approx(np.sqrt((4 + 0 + 400) / 3))
    assert m["mae"] == pytest.approx(22 / 3)
    assert m["ard"] == pytest.approx((0.2 + 0 + 0.5) / 3)
    # ratios 1.2, 1, 2: < 1.25 two of three; < 1.5625 two; < 1.953 two
    assert m["delta1"] == pytest.approx(200 / 3)
    assert m["delta2"] == pytest.approx(200 / 3)
    assert m["delta3"] == pytest.approx(200 / 3)
    assert m["completeness"] == 100.0


def test_clipping_completeness_and_mask():
    gt = np.array([[1.0, 100.0, 30.0, 30.0]])
    pred = np.array([[3.0, 80.0, 0.0, 33.0]])
    m = compute_metrics(pred, gt, clip=(3.0, 80.0))
    # gt 1 -> 3 (pred 3: exact), gt 100 -> 80 (pred 80: exact), third has no estimate, fourth 10 %.
    assert m["completeness"] == pytest.approx(75.0)
    assert m["mae"] == pytest.approx(1.0)
    assert m["ard"] == pytest.approx(0.1 / 3)
    mask = np.array([[False, False, True, True]])
    m = compute_metrics(pred, gt, mask, clip=(3.0, 80.0))
    assert m["completeness"] == 50.0 and m["mae"] == pytest.approx(3.0)


def test_border_crop_and_aggregate_mean_over_images():
    mask = evaluation_mask((400, 500), 150)
    assert mask.sum() == 100 * 200 and not mask[149].any() and mask[150, 150]
    a = {"n": 10, "rmse": 1.0, "ard": 0.1, "mae": 1.0, "delta1": 100, "delta2": 100, "delta3": 100,
         "completeness": 50}
    b = dict(a, rmse=3.0, completeness=100)
    empty = dict(a, n=0, rmse=100.0)
    agg = aggregate([a, b, empty])
    assert agg["rmse"] == 2.0 and agg["completeness"] == 75.0 and agg["images"] == 2
    table = format_table([("day", agg), ("night", agg)])
    assert "RMSE [m]" in table and table.splitlines()[-1].startswith("night")
    assert "2.00" in table and "75.00" in table


def test_no_ground_truth_gives_nan_not_a_crash():
    m = compute_metrics(np.ones((2, 2)), np.zeros((2, 2)))
    assert np.isnan(m["rmse"]) and m["n"] == 0
