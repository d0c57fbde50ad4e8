"""The Gated2Depth paper's depth metrics and evaluation protocol, as plain functions.

Per image: ground-truth pixels (gt > 0, inside the evaluation mask) are scored where the prediction
has an estimate (pred > 0); both are clipped to the evaluation range first (3-80 m on real data,
3-150 m on simulated data). RMSE [m], ARD, MAE [m], delta_i = share of pixels with
max(d/d*, d*/d) < 1.25^i [%], completeness = share of ground-truth pixels with an estimate [%].
A split's figures are the mean over its images, as in the paper's evaluation code.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

REAL_CLIP = (3.0, 80.0)
SIM_CLIP = (3.0, 150.0)
REAL_BORDER_PX = 150
METRIC_KEYS = ("rmse", "ard", "mae", "delta1", "delta2", "delta3", "completeness")
HEADERS = {"rmse": "RMSE [m]", "ard": "ARD", "mae": "MAE [m]", "delta1": "δ1 [%]", "delta2": "δ2 [%]",
           "delta3": "δ3 [%]", "completeness": "Compl. [%]"}


def evaluation_mask(shape: tuple[int, int], border_px: int = 0) -> np.ndarray:
    """True inside the image minus a border of ``border_px`` on every side (150 px on real data)."""
    mask = np.zeros(shape, dtype=bool)
    h, w = shape
    if 2 * border_px < h and 2 * border_px < w:
        mask[border_px:h - border_px, border_px:w - border_px] = True
    return mask


def compute_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None,
                    clip: tuple[float, float] = SIM_CLIP) -> dict[str, float]:
    """Metrics of one image. ``pred`` 0 = no estimate; ``gt`` 0 = no ground truth; ``mask`` extra
    pixels to score (e.g. :func:`evaluation_mask`). ``n`` is the number of ground-truth pixels;
    figures are NaN when no pixel could be scored."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} differ in shape")
    has_gt = np.isfinite(gt) & (gt > 0)
    if mask is not None:
        has_gt &= mask
    n_gt = int(has_gt.sum())
    scored = has_gt & np.isfinite(pred) & (pred > 0)
    n = int(scored.sum())
    out: dict[str, float] = {"n": float(n_gt), "n_scored": float(n)}
    if n == 0:
        out.update({k: float("nan") for k in METRIC_KEYS})
        out["completeness"] = 0.0 if n_gt else float("nan")
        return out
    lo, hi = clip
    d = np.clip(pred[scored], lo, hi)
    t = np.clip(gt[scored], lo, hi)
    err = d - t
    ratio = np.maximum(d / t, t / d)
    out.update({
        "rmse": float(np.sqrt(np.mean(err**2))),
        "ard": float(np.mean(np.abs(err) / t)),
        "mae": float(np.mean(np.abs(err))),
        "delta1": float(100.0 * np.mean(ratio < 1.25)),
        "delta2": float(100.0 * np.mean(ratio < 1.25**2)),
        "delta3": float(100.0 * np.mean(ratio < 1.25**3)),
        "completeness": float(100.0 * n / n_gt),
    })
    return out


def aggregate(per_image: Sequence[dict[str, float]]) -> dict[str, float]:
    """Mean over images (images without any ground truth are skipped); ``images`` counts the rest."""
    used = [m for m in per_image if m.get("n", 0) > 0]
    out: dict[str, float] = {"images": float(len(used))}
    for k in METRIC_KEYS:
        vals = [m[k] for m in used if np.isfinite(m[k])]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    return out


def format_table(rows: Sequence[tuple[str, dict[str, float]]], title: str = "") -> str:
    """The paper's layout: one row per (label, metrics), e.g. [("day", m_day), ("night", m_night)]."""
    label_w = max([len("Split")] + [len(r[0]) for r in rows])
    head = f"{'Split':<{label_w}}  " + "  ".join(f"{HEADERS[k]:>10}" for k in METRIC_KEYS)
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for label, m in rows:
        cells = []
        for k in METRIC_KEYS:
            v = m.get(k, float("nan"))
            cells.append(f"{v:>10.2f}" if k != "ard" else f"{v:>10.3f}")
        lines.append(f"{label:<{label_w}}  " + "  ".join(cells))
    return "\n".join(lines)
