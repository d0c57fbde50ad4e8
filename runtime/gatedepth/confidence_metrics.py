"""How far a decoder's per-pixel confidence can be trusted, against ground truth.

Every decoder that reports a confidence (``--method fused``, ``--method model`` with its card)
means the same by it: the probability that the true range lies within ``CONFIDENCE_TOLERANCE``
of the answer. A pixel is scored as the paper's metrics score it (ground truth > 0, inside the
mask, both clipped to the evaluation range) and is a hit where |depth - truth| < tolerance x depth.
Per image: the mean confidence against the fraction of hits (a calibrated confidence matches it),
the Brier score (mean squared difference between confidence and hit), and delta1 of the pixels at
or above a confidence threshold against the rest (a useful confidence ranks the right ones first).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CONFIDENCE_TOLERANCE = 0.05  # confidence = P(|true - answer| < 5 % of the answer)
CONFIDENT = 0.5  # the threshold the reports split the pixels at
KEYS = ("mean_confidence", "within_tolerance", "brier", "share_confident", "delta1_confident", "delta1_rest")
HEADERS = {"mean_confidence": "mean conf.", "within_tolerance": "within 5 %", "brier": "Brier",
           "share_confident": "share >=0.5", "delta1_confident": "δ1 >=0.5", "delta1_rest": "δ1 <0.5"}


def scored(depth: np.ndarray, gt: np.ndarray, clip: tuple[float, float], mask: np.ndarray | None = None,
           tolerance: float = CONFIDENCE_TOLERANCE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pixels scored (H, W), hit per scored pixel, delta1 per scored pixel): ground truth > 0 (in
    ``mask``) where the depth answered (> 0), both clipped to the evaluation range."""
    depth, gt = np.asarray(depth, np.float64), np.asarray(gt, np.float64)
    has = np.isfinite(gt) & (gt > 0) & np.isfinite(depth) & (depth > 0)
    if mask is not None:
        has &= mask
    lo, hi = clip
    d, t = np.clip(depth[has], lo, hi), np.clip(gt[has], lo, hi)
    return has, np.abs(d - t) < tolerance * d, np.maximum(d / t, t / d) < 1.25


def confidence_metrics(depth: np.ndarray, confidence: np.ndarray, gt: np.ndarray,
                       mask: np.ndarray | None = None, clip: tuple[float, float] = (3.0, 150.0),
                       threshold: float = CONFIDENT) -> dict[str, float]:
    """The figures of one image (fractions in %, Brier as a fraction); NaN where no pixel counts."""
    has, hit, d1 = scored(depth, gt, clip, mask)
    p = np.asarray(confidence, np.float64)[has]
    out = {"n": float(p.size)}
    if not p.size:
        return {**out, **{k: float("nan") for k in KEYS}}
    sure = p >= threshold

    def delta1(sel: np.ndarray) -> float:
        return float(100.0 * d1[sel].mean()) if sel.any() else float("nan")

    return {**out, "mean_confidence": float(100.0 * p.mean()), "within_tolerance": float(100.0 * hit.mean()),
            "brier": float(np.mean((p - hit) ** 2)), "share_confident": float(100.0 * sure.mean()),
            "delta1_confident": delta1(sure), "delta1_rest": delta1(~sure)}


def aggregate_confidence(per_image: Sequence[dict[str, float]]) -> dict[str, float]:
    """Mean over the images with scored pixels, as the paper's metrics are aggregated."""
    used = [m for m in per_image if m.get("n", 0) > 0]
    out = {"images": float(len(used)), "n": float(sum(m["n"] for m in used))}
    for k in KEYS:
        vals = [m[k] for m in used if np.isfinite(m[k])]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    return out


def format_confidence_table(rows: Sequence[tuple[str, dict[str, float]]], title: str = "") -> str:
    label_w = max([len("Split")] + [len(r[0]) for r in rows])
    head = f"{'Split':<{label_w}}  " + "  ".join(f"{HEADERS[k]:>11}" for k in KEYS)
    lines = ([title] if title else []) + [head, "-" * len(head)]
    for label, m in rows:
        cells = [f"{m.get(k, float('nan')):>11.{3 if k == 'brier' else 1}f}" for k in KEYS]
        lines.append(f"{label:<{label_w}}  " + "  ".join(cells))
    return "\n".join(lines)
