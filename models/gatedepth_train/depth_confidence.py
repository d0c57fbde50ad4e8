"""Count the per-pixel confidence table of ``--method model`` (:mod:`gatedepth.depth_confidence`) on
the simulated validation split and write its card.

    PYTHONPATH=runtime:models python -m gatedepth_train.depth_confidence --data DATASET \\
        --model models/quantized/gated2depth_realtime_int8.onnx --out models/quantized/depth_confidence.json

The network decodes every validation frame as the runtime does (range prior and refinement
included), with its ambient exposure (gatedd's layout) and without (the dataset layout). Per cell
(laser signal or not x the depth's variation around the pixel) the card keeps the pixels counted
and those within the tolerance of the dense ground truth; the table is their shrunk fraction. The
design is fixed, not searched: two facts, six variation bins. The card also carries how well the
table holds on the test split and on the real frames with lidar (reported, never counted on):
the mean confidence against the observed fraction, the Brier score, the calibration error, and
delta1 of the confident pixels against the rest. Needs no torch.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from gatedepth.confidence_metrics import CONFIDENCE_TOLERANCE, CONFIDENT, scored
from gatedepth.depth_confidence import SIGNAL_ROWS, DepthConfidence, cells, shrunk_table
from gatedepth.depth_refine import DEPTH_REFINE
from gatedepth.metrics import REAL_CLIP, SIM_CLIP
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder
from gatedepth.visualize import colorize_depth, confidence_picture, error_map, gray10, write_png

from .depth_refine import REAL_ROOT, lidar_frames, runtime_frames

TOLERANCE = CONFIDENCE_TOLERANCE  # the fused decoder's: one meaning of the ring's confidence plane
WINDOW_PX = 5
EDGE_LOG_RATIO = (0.01, 0.03, 0.06, 0.12, 0.25)  # bins of log(max / min) around the pixel, about doubling
PRIOR_WEIGHT = 20.0  # pixels: only a nearly empty cell moves towards the overall fraction
ECE_BINS = 10


class Tally:
    """Pixels and hits per table cell, and (confidence, hit, delta1) of every pixel for the report."""

    def __init__(self, n_cells: int) -> None:
        self.counts, self.hits = np.zeros(n_cells, np.int64), np.zeros(n_cells, np.int64)
        self.cell_parts: list[np.ndarray] = []
        self.hit_parts: list[np.ndarray] = []
        self.d1_parts: list[np.ndarray] = []

    def add(self, depth: np.ndarray, slices: np.ndarray, gt: np.ndarray, clip: tuple[float, float],
            mask: np.ndarray | None = None) -> None:
        has, hit, d1 = scored(depth, gt, clip, mask)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = cells(depth, slices, WINDOW_PX, np.asarray(EDGE_LOG_RATIO))[has]
        self.counts += np.bincount(c, minlength=self.counts.size)
        self.hits += np.bincount(c, weights=hit, minlength=self.hits.size).astype(np.int64)
        self.cell_parts.append(c.astype(np.uint8))
        self.hit_parts.append(hit)
        self.d1_parts.append(d1)

    def report(self, table: np.ndarray) -> dict:
        """How the table holds on these pixels, pooled over all of them (``gatedepth eval`` reports
        the same figures per image, averaged)."""
        c = np.concatenate(self.cell_parts).astype(np.intp)
        hit = np.concatenate(self.hit_parts).astype(np.float64)
        d1 = np.concatenate(self.d1_parts)
        p = table.ravel()[c]
        ece = 0.0
        level = np.minimum((p * ECE_BINS).astype(int), ECE_BINS - 1)
        for b in range(ECE_BINS):
            sel = level == b
            if sel.any():
                ece += sel.mean() * abs(p[sel].mean() - hit[sel].mean())
        sure = p >= CONFIDENT

        def delta1(sel: np.ndarray) -> float | None:
            return round(float(100 * d1[sel].mean()), 2) if sel.any() else None

        observed = np.where(self.counts > 0, self.hits / np.maximum(self.counts, 1), np.nan)
        return {
            "pixels": int(c.size),
            "mean_confidence": round(float(p.mean()), 4),
            "within_tolerance": round(float(hit.mean()), 4),
            "brier": round(float(np.mean((p - hit) ** 2)), 4),
            "calibration_error": round(float(ece), 4),
            "brier_without_table": round(float(np.mean((hit.mean() - hit) ** 2)), 4),
            f"share_confidence_ge_{CONFIDENT:g}": round(float(sure.mean()), 4),
            "delta1_all": round(float(100 * d1.mean()), 2),
            f"delta1_confidence_ge_{CONFIDENT:g}": delta1(sure),
            f"delta1_confidence_lt_{CONFIDENT:g}": delta1(~sure),
            "observed_per_cell": [[None if not np.isfinite(v) else round(float(v), 4) for v in row]
                                  for row in observed.reshape(table.shape)],
        }


def picture(slices: np.ndarray, depth: np.ndarray, conf: np.ndarray, lidar: np.ndarray) -> np.ndarray:
    """The slices, the depth, its confidence and its error against the lidar, labelled, at half size."""
    grow = np.ones((5, 5), np.uint8)
    tiles = [("slices (mean)", cv2.cvtColor(gray10(slices.mean(0)), cv2.COLOR_GRAY2BGR)),
             ("depth", colorize_depth(depth, 3.0, 80.0)),
             ("confidence (black 0, white 1)", cv2.cvtColor(confidence_picture(conf), cv2.COLOR_GRAY2BGR)),
             ("error against lidar (0-10 m)", cv2.dilate(error_map(depth, lidar), grow))]
    out = []
    for label, img in tiles:
        tile = cv2.resize(np.ascontiguousarray(img), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        cv2.putText(tile, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
        out.append(tile)
    return np.vstack([np.hstack(out[:2]), np.hstack(out[2:])])


def real_frames(dec: ModelDecoder, conf: DepthConfidence, root: Path = REAL_ROOT, docs: Path | None = None
                ) -> dict:
    """The table on every real frame with lidar, the paper's protocol (150 px border, 3-80 m)."""
    table = conf.table.reshape(len(SIGNAL_ROWS), -1)
    out = {}
    for fid, slices, depth, gt, mask in lidar_frames(dec, root):
        tally = Tally(table.size)
        tally.add(depth, slices, gt, REAL_CLIP, mask)
        out[fid] = tally.report(table)
        if docs is not None:
            lidar = np.where(mask & (gt >= REAL_CLIP[0]), gt, 0.0)
            write_png(docs / f"depth_confidence_{fid}.png",
                      picture(slices, depth, conf.confidence(depth, slices), lidar))
    return out


def tally_split(data: Path, splits: tuple[str, ...], dec: ModelDecoder, max_frames: int) -> Tally:
    tally = Tally(len(SIGNAL_ROWS) * (len(EDGE_LOG_RATIO) + 1))
    for slices, depth, gt in runtime_frames(data, splits, dec, max_frames, what="depth confidence"):
        tally.add(depth, slices, gt, SIM_CLIP)
    return tally


def build(data: Path, model: Path, out: Path, refine: Path = DEPTH_REFINE, max_frames: int = 0,
          docs: Path | None = None) -> dict:
    dec = ModelDecoder(model, refine=refine if refine.exists() else None, confidence=None)
    val = tally_split(data, ("val_day", "val_night"), dec, max_frames)
    shape = (len(SIGNAL_ROWS), len(EDGE_LOG_RATIO) + 1)
    table = shrunk_table(val.counts, val.hits, PRIOR_WEIGHT).reshape(shape)
    card = {
        "tolerance": TOLERANCE,
        "window_px": WINDOW_PX,
        "edge_log_ratio": list(EDGE_LOG_RATIO),
        "rows": list(SIGNAL_ROWS),
        "table": [[round(float(v), 6) for v in row] for row in table],
        "counts": val.counts.reshape(shape).tolist(),
        "hits": val.hits.reshape(shape).tolist(),
        "prior_weight": PRIOR_WEIGHT,
        "model": model.name,
        "model_sha256": dec.card.sha256,
        "refine_passes": [p.as_dict() for p in dec.refiner.passes] if dec.refiner is not None else [],
        "command": ("PYTHONPATH=runtime:models python -m gatedepth_train.depth_confidence --data DATASET "
                    f"--model models/quantized/{model.name} --out models/quantized/{out.name}"),
        "data": f"simulated dataset {data.name}: validation split (val_day, val_night), every frame with "
                "and without its ambient exposure; dense ground truth 3-150 m",
        "meaning": f"P(|true - depth| < {TOLERANCE:g} depth) per cell: rows laser signal (max - min over "
                   f"the slices >= 55 DN) or not, columns log(max / min) of the depth over {WINDOW_PX} x "
                   f"{WINDOW_PX} px in bins split at {list(EDGE_LOG_RATIO)}; (hits + w p) / (counts + w), "
                   f"w = {PRIOR_WEIGHT:g}, p the fraction over all cells",
    }
    conf = DepthConfidence(card, out)  # the table as the runtime will read it
    card["validation"] = val.report(table)
    card["test"] = {s: tally_split(data, (s,), dec, max_frames).report(table)
                    for s in ("test_day", "test_night")}
    card["real_frames_validation_only"] = real_frames(dec, conf, docs=docs)
    out.write_text(json.dumps(card, indent=1, allow_nan=False) + "\n")
    return card


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="simulated dataset (gatedepth-sim simulate)")
    p.add_argument("--model", type=Path, default=REALTIME_MODEL)
    p.add_argument("--refine", type=Path, default=DEPTH_REFINE,
                   help="the refinement card the runtime decodes with (missing: no refinement)")
    p.add_argument("--out", type=Path, default=REALTIME_MODEL.parent / "depth_confidence.json")
    p.add_argument("--max-frames", type=int, default=0, help="per split (0 = all); for a quick check")
    p.add_argument("--docs", type=Path, default=None, help="write the real frames' picture here")
    a = p.parse_args(argv)
    card = build(a.data, a.model, a.out, a.refine, a.max_frames, a.docs)
    for k in ("validation",):
        print(k, {x: v for x, v in card[k].items() if x != "observed_per_cell"})
    for k, v in {**card["test"], **card["real_frames_validation_only"]}.items():
        print(k, {x: y for x, y in v.items() if x != "observed_per_cell"})
    print("table", card["table"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
