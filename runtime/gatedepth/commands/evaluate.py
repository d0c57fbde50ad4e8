"""``gatedepth eval``: score predictions (``PRED/<id>.npz``) with the paper's protocol.

Real data (``--real``, or no dense depth in the dataset): lidar pixels only, 150-px border crop,
clip 3-80 m. Simulated data: dense ``depth_compressed`` when present (else the lidar), no crop,
clip 3-150 m. Prints one row per split (day / night) in the paper's table layout, then per split
the same metrics per ground-truth range band (3-10, 10-20, 20-40, 40-80 m, and 80-150 m on
simulated data) and on pixels with and without laser signal (max - min over the slices >= 55 DN).
Non-finite or negative predicted depth is scored as a wrong answer and reported, never dropped.
Where every prediction carries a ``confidence`` map (``infer --method fused``, or ``model`` with
its confidence card), it is scored too (:mod:`gatedepth.confidence_metrics`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from gatedepth.cli import CommandError
from gatedepth.commands.outputs import output_file, publish_folder, staging_folder, write_error
from gatedepth.confidence_metrics import aggregate_confidence, confidence_metrics, format_confidence_table
from gatedepth.dataset import Dataset, DatasetError, read_confidence_npz, read_depth_npz, select_ids
from gatedepth.metrics import (
    REAL_BANDS_M,
    REAL_BORDER_PX,
    REAL_CLIP,
    SIM_BANDS_M,
    SIM_CLIP,
    aggregate,
    banded_metrics,
    compute_metrics,
    evaluation_mask,
    format_table,
)
from gatedepth.visualize import error_map, text_picture, write_png


def register(parser: argparse.ArgumentParser) -> None:
    parser.epilog = "example: gatedepth eval out/sim --pred out/lsq --split test_day --split test_night"
    parser.add_argument("root", type=Path, help="dataset root (Gated2Depth layout) with ground truth")
    parser.add_argument("--pred", type=Path, required=True, help="folder of <id>.npz predictions (arr_0, m)")
    sel = parser.add_mutually_exclusive_group()
    sel.add_argument("--split", action="append", help="split file or name; repeatable (default test_*)")
    sel.add_argument("--ids", nargs="+", help="sample ids")
    kind = parser.add_mutually_exclusive_group()
    kind.add_argument("--real", action="store_true", help="real-data protocol (lidar, crop, 3-80 m)")
    kind.add_argument("--sim", action="store_true", help="simulated-data protocol (dense, 3-150 m)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON instead")
    parser.add_argument("--out-png", type=Path, default=None, help="also write the table as a PNG picture")
    parser.add_argument("--error-maps", type=Path, default=None, metavar="DIR",
                        help="write DIR/<id>_error.png: |prediction - ground truth| (0-10 m) where scored")


Rows = list[tuple[str, dict[str, float]]]


def evaluate(ds: Dataset, pred_dir: Path, groups: list[tuple[str, list[str]]], real: bool | None = None,
             progress: bool = True, error_maps: Path | None = None,
             bands: dict[str, Rows] | None = None,
             confidence: Rows | None = None) -> tuple[Rows, bool]:
    """Rows (label, aggregated metrics) and whether the real-data protocol was used. ``bands``,
    if given, receives per group label the rows of the range-band and lit/unlit breakdown;
    ``confidence`` the rows of the confidence figures of groups whose every prediction has one."""
    if real is None:  # simulated datasets carry dense depth
        first = groups[0][1][0]
        real = not (ds.root / "depth_compressed" / f"{first}.npz").is_file()
    clip = REAL_CLIP if real else SIM_CLIP
    rows = []
    for label, ids in groups:
        per_image = []
        per_band: dict[str, list[dict[str, float]]] = {}
        per_conf: list[dict[str, float]] | None = []
        for sample_id in tqdm(ids, desc=f"eval {label}", unit="frame", disable=not progress):
            pred_path = pred_dir / f"{sample_id}.npz"
            if not pred_path.is_file():
                raise DatasetError(f"{pred_path}: prediction missing")
            pred = read_depth_npz(pred_path, prediction=True)
            bad = int(np.count_nonzero(~np.isfinite(pred) | (pred < 0)))
            if bad:
                print(f"eval: {pred_path}: {bad} pixels of non-finite or negative depth, "
                      "scored as wrong answers", file=sys.stderr)
            gt = None if real else ds.read_dense(sample_id)
            if gt is None:
                gt = ds.read_lidar(sample_id)
            if gt is None:
                lidar = ds.root / "depth_hdl64_gated_compressed" / f"{sample_id}.npz"
                raise DatasetError(f"{lidar}: ground truth missing")
            if gt.shape != pred.shape:
                raise DatasetError(f"{pred_path}: shape {pred.shape} != ground truth {gt.shape}")
            mask = evaluation_mask(gt.shape, REAL_BORDER_PX if real else 0)
            per_image.append(compute_metrics(pred, gt, mask, clip))
            conf = read_confidence_npz(pred_path, pred.shape) if per_conf is not None else None
            if conf is None:
                per_conf = None  # a group is scored for confidence only if every frame has one
            elif per_conf is not None:
                per_conf.append(confidence_metrics(pred, conf, gt, mask, clip))
            if bands is not None:
                found = banded_metrics(pred, gt, mask, clip, REAL_BANDS_M if real else SIM_BANDS_M,
                                       ds.read_slices(sample_id))
                for band, m in found.items():
                    per_band.setdefault(band, []).append(m)
            if error_maps is not None:
                scored = np.where(mask, gt, 0.0)
                img = error_map(np.clip(pred, *clip) * (pred > 0), np.clip(scored, *clip) * (scored > 0))
                if real:  # sparse lidar points: grow them so that they can be seen
                    img = cv2.dilate(img, np.ones((3, 3), np.uint8))
                write_png(error_maps / f"{sample_id}_error.png", img)
        rows.append((label, aggregate(per_image)))
        if confidence is not None and per_conf:
            confidence.append((label, aggregate_confidence(per_conf)))
        if bands is not None:
            bands[label] = [(band, aggregate(ms)) for band, ms in per_band.items()]
    return rows, real


def run(args: argparse.Namespace) -> int:
    if not args.pred.is_dir():
        why = "not a folder" if args.pred.exists() else "no such folder"
        raise CommandError(f"--pred {args.pred}: {why}")
    if args.out_png is not None:
        output_file(args.out_png, "--out-png")
    maps = None  # error maps are drawn into a staging folder and published only when all frames scored
    if args.error_maps is not None:
        if args.error_maps.exists() and not args.error_maps.is_dir():
            raise CommandError(f"--error-maps {args.error_maps}: exists and is not a folder")
        output_file(args.error_maps, "--error-maps")
    try:
        ds = Dataset(args.root)
        groups = select_ids(ds, args.split, args.ids)
        bands: dict[str, Rows] = {}
        conf_rows: Rows = []
        if args.error_maps is not None:
            maps = staging_folder(args.error_maps)
        rows, real = evaluate(ds, args.pred, groups, True if args.real else (False if args.sim else None),
                              progress=not args.json, error_maps=maps, bands=bands, confidence=conf_rows)
        if maps is not None:
            publish_folder(maps, args.error_maps)
    except DatasetError as exc:
        raise CommandError(str(exc)) from exc
    except OSError as exc:
        if args.error_maps is None:
            raise
        raise write_error("--error-maps", args.error_maps, exc) from None
    finally:
        if maps is not None:
            shutil.rmtree(maps, ignore_errors=True)
    method = args.pred.name
    meta = args.pred / "meta.json"
    if meta.is_file():
        with contextlib.suppress(ValueError):
            method = json.loads(meta.read_text()).get("method", method)
    lo, hi = REAL_CLIP if real else SIM_CLIP
    title = (f"{method} on {'real' if real else 'simulated'} data ({lo:.0f}-{hi:.0f} m"
             f"{', lidar pixels, 150 px border crop' if real else ''})")
    table = format_table(rows, title)
    for label, band_rows in bands.items():
        table += "\n\n" + format_table(band_rows, f"{label}: per range band (ground truth) and laser signal")
    if conf_rows:
        title = "confidence: P(|error| < 5 % of depth) on the same pixels (Brier a fraction, the rest in %)"
        table += "\n\n" + format_confidence_table(conf_rows, title)

    def clean(m: dict[str, float]) -> dict[str, float | None]:
        return {k: (None if np.isnan(v) else v) for k, v in m.items()}

    if args.json:
        print(json.dumps({"method": method, "protocol": "real" if real else "sim", "clip_m": [lo, hi],
                          "rows": {label: clean(m) for label, m in rows},
                          "bands": {label: {band: clean(m) for band, m in br}
                                    for label, br in bands.items()},
                          "confidence": {label: clean(m) for label, m in conf_rows}},
                         indent=2))
    else:
        print(table)
    if args.out_png is not None:
        try:
            write_png(args.out_png, text_picture(table))
        except OSError as exc:
            raise write_error("--out-png", args.out_png, exc) from None
    return 0
