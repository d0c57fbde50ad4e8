"""Choose the depth refinement's parameters (:mod:`gatedepth.depth_refine`) on the simulated
validation split and write its card.

    PYTHONPATH=runtime:models python -m gatedepth_train.depth_refine --data DATASET \\
        --model models/quantized/gated2depth_realtime_int8.onnx --out models/quantized/depth_refine.json

Every pass has 5 x 5 neighbours (the cost), spread over 17 x 17 pixels (radius 8, step 4) or, in a
coarse pass before it, over 33 x 33 (radius 16, step 8). The candidates are that one pass alone, or
the coarse pass then the fine one, at each Gaussian width and flat ratio. Each is scored on the
validation split with the network as the runtime decodes it (range prior included), every frame
with its ambient exposure (gatedd's layout) and without (the dataset layout). The candidate with
the best mean delta1 ships; where several are within 0.1 point of it, the cheapest: the fewest
passes, then the largest flat ratio (the fewest pixels to refine), then the best of those. The
card also carries the test split, the HIL drive and the real frames with lidar, before and after:
reported, never chosen by. Needs no torch.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from gatedepth import REPO_ROOT
from gatedepth.dataset import Dataset
from gatedepth.depth_refine import DEPTH_REFINE, DepthRefiner, Passes, RefineParams, describe
from gatedepth.gates import default_gates
from gatedepth.metrics import (
    REAL_BANDS_M,
    REAL_BORDER_PX,
    REAL_CLIP,
    SIM_CLIP,
    aggregate,
    banded_metrics,
    compute_metrics,
    evaluation_mask,
)
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder
from gatedepth.visualize import colorize_depth, error_map, gray10, write_png
from tqdm import tqdm

FINE = (8, 4)  # radius, step: 5 x 5 taps over 17 x 17 pixels
COARSE = (16, 8)  # the same taps over 33 x 33
SIGMAS_DN = (10.0, 20.0, 40.0)
FLAT_RATIOS = (1.25, 1.5)
TIE_D1 = 0.1
REAL_ROOT = REPO_ROOT / "tests" / "data" / "real"
HIL_DRIVE = REPO_ROOT / "tests" / "data" / "hil_drive.json"  # the scenes the HIL rig and `make demo` serve
METRICS = ("rmse", "mae", "delta1")


def candidates() -> list[Passes]:
    """In order of cost: one pass, then the coarse pass before it."""
    return [tuple(RefineParams(*w, s, f) for w in windows)
            for windows in ((FINE,), (COARSE, FINE)) for s in SIGMAS_DN for f in FLAT_RATIOS]


def key_of(passes: Passes) -> str:
    return f"{describe(passes)}, flat " + "/".join(f"{f:g}" for f in sorted({p.flat_ratio for p in passes}))


def cost(passes: Passes) -> tuple[int, float]:
    """Fewer passes are cheaper, then a larger flat ratio (fewer pixels to refine)."""
    return len(passes), -min(p.flat_ratio for p in passes)


def runtime_frames(data: Path, splits: tuple[str, ...], dec: ModelDecoder, max_frames: int = 0,
                   what: str = "depth refine") -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(slices, ``dec``'s depth, dense ground truth) of every frame of the splits, each with and
    without its ambient exposure; ``what`` labels the progress bar."""
    ds, gates = Dataset(data), default_gates()
    out = []
    for split in splits:
        ids = ds.read_split(split)
        for fid in tqdm(ids[:max_frames] if max_frames else ids, desc=f"{what}: {split}", unit="frame"):
            slices, ambient, gt = ds.read_slices(fid), ds.read_ambient(fid), ds.read_dense(fid)
            for amb in (ambient, None) if ambient is not None else (None,):
                out.append((slices, dec.decode(slices, amb, gates)[0], gt))
    return out


def scores(frames: list, refiners: dict[str, DepthRefiner | None]) -> dict[str, dict]:
    per: dict[str, list] = {k: [] for k in refiners}
    for slices, depth, gt in tqdm(frames, desc="depth refine: candidates", unit="frame"):
        for k, ref in refiners.items():
            d = depth if ref is None else ref.refine(depth, slices)
            per[k].append(compute_metrics(d, gt, clip=SIM_CLIP))
    return {k: aggregate(v) for k, v in per.items()}


def rounded(m: dict) -> dict:
    return {k: round(float(m[k]), 4) for k in METRICS}


def lidar_frames(dec: ModelDecoder, root: Path = REAL_ROOT
                 ) -> Iterator[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(id, slices, ``dec``'s depth, lidar, the paper's evaluation mask) of every real frame with
    lidar under ``root``."""
    gates = default_gates()
    for frame_root in sorted(p for p in root.iterdir() if p.is_dir()):
        ds = Dataset(frame_root)
        for fid in ds.ids():
            gt = ds.read_lidar(fid)
            if gt is None:
                continue
            slices = ds.read_slices(fid)
            depth = dec.decode(slices, ds.read_ambient(fid), gates)[0]
            yield fid, slices, depth, gt, evaluation_mask(gt.shape, REAL_BORDER_PX)


def real_frames(dec: ModelDecoder, refiner: DepthRefiner, root: Path = REAL_ROOT,
                docs: Path | None = None) -> dict[str, dict]:
    """The paper's real-data protocol, before and after, on every real frame with lidar: overall and
    per band. Reported only."""
    out: dict[str, dict] = {}
    for fid, slices, before, gt, mask in lidar_frames(dec, root):
        after = refiner.refine(before, slices)
        for name, d in (("without", before), ("with", after)):
            m = compute_metrics(d, gt, mask, REAL_CLIP)
            bands = banded_metrics(d, gt, mask, REAL_CLIP, REAL_BANDS_M, slices)
            out.setdefault(fid, {})[name] = {**rounded(m),  # bands without lidar points left out
                                             "bands_delta1": {b: round(float(v["delta1"]), 2)
                                                              for b, v in bands.items()
                                                              if math.isfinite(v["delta1"])}}
        if docs is not None:
            lidar = np.where(mask, gt, 0.0)
            write_png(docs / f"depth_refine_{fid}.png", picture(slices, before, after, lidar))
    return out


def drive(dec: ModelDecoder, refiner: DepthRefiner, frames: int = 6) -> dict[str, dict]:
    """The HIL rig's drive offline (its default scenes at the calibration's gates), before and after."""
    from gatedepth_sim import Drive, render_frame_set

    spec = json.loads(HIL_DRIVE.read_text())
    sim, gates = Drive(seed=int(spec["seed"]), night=bool(spec["night"])), default_gates()
    per: dict[str, list] = {"without": [], "with": []}
    for i in tqdm(range(frames), desc="depth refine: HIL drive", unit="frame"):
        scene = sim.scene_at(float(spec["t0_s"]) + i / float(spec["fps"]))
        z = render_frame_set(scene, gates, np.random.default_rng(i))
        before = dec.decode(z[:3], z[3], gates)[0]
        for name, d in (("without", before), ("with", refiner.refine(before, z[:3]))):
            per[name].append(compute_metrics(d, scene.depth, clip=SIM_CLIP))
    return {k: rounded(aggregate(v)) for k, v in per.items()}


def picture(slices: np.ndarray, before: np.ndarray, after: np.ndarray, lidar: np.ndarray) -> np.ndarray:
    """The middle of the frame at full resolution (where outlines are): the slices, the depth before
    and after, and each one's error against the lidar, labelled."""
    h, w = before.shape
    rows, cols = slice(h // 5, h // 5 + 288), slice(w // 4, w // 4 + 512)
    grow = np.ones((3, 3), np.uint8)
    tiles = [("slices (mean)", cv2.cvtColor(gray10(slices.mean(0)), cv2.COLOR_GRAY2BGR)),
             ("depth before", colorize_depth(before)), ("depth refined", colorize_depth(after)),
             ("lidar (3-80 m)", cv2.dilate(colorize_depth(np.clip(lidar, 0, 80)), grow)),
             ("error before", cv2.dilate(error_map(before, lidar), grow)),
             ("error refined", cv2.dilate(error_map(after, lidar), grow))]
    out = []
    for label, img in tiles:
        tile = np.ascontiguousarray(img[rows, cols])
        cv2.putText(tile, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
        out.append(tile)
    return np.vstack([np.hstack(out[:3]), np.hstack(out[3:])])


def choose(table: dict[str, dict], params: dict[str, Passes]) -> str:
    best = max(table[k]["delta1"] for k in params)
    tied = [k for k in params if table[k]["delta1"] >= best - TIE_D1]
    return min(tied, key=lambda k: (cost(params[k]), -table[k]["delta1"]))  # equally cheap: the best


def build(data: Path, model: Path, out: Path, max_frames: int = 0, docs: Path | None = None) -> dict:
    dec = ModelDecoder(model, refine=None, confidence=None)
    params = {key_of(p): p for p in candidates()}
    val = runtime_frames(data, ("val_day", "val_night"), dec, max_frames)
    table = scores(val, {"none": None, **{k: DepthRefiner(p, threads=0) for k, p in params.items()}})
    chosen = choose(table, params)
    refiner = DepthRefiner(params[chosen], threads=0)
    test = {}
    for split in ("test_day", "test_night"):
        frames = runtime_frames(data, (split,), dec, max_frames)
        test[split] = {k: rounded(v) for k, v in scores(frames, {"without": None, "with": refiner}).items()}
    card = {
        "passes": [p.as_dict() for p in params[chosen]],
        "model": model.name,
        "model_sha256": dec.card.sha256,
        "calibration_id": dec.card.calibration_id,
        "command": ("PYTHONPATH=runtime:models python -m gatedepth_train.depth_refine --data DATASET "
                    f"--model models/quantized/{model.name} --out models/quantized/{out.name}"),
        "data": f"simulated dataset {data.name}: validation split (val_day, val_night), every frame with "
                "and without its ambient exposure",
        "chosen_by": (f"mean delta1 of {model.name} as the runtime decodes it (range prior included) on "
                      f"the validation split; within {TIE_D1} point of the best, the fewest passes, then "
                      "the largest flat ratio, then the best of those"),
        "validation": {k: rounded(v) for k, v in table.items()},
        "candidates": {k: [p.as_dict() for p in v] for k, v in params.items()},
        "test": test,
        "hil_drive": drive(dec, refiner, frames=min(max_frames, 6) if max_frames else 6),
        "real_frames_validation_only": real_frames(dec, refiner, docs=docs),
    }
    out.write_text(json.dumps(card, indent=1, allow_nan=False) + "\n")
    return card


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="simulated dataset (gatedepth-sim simulate)")
    ap.add_argument("--model", type=Path, default=REALTIME_MODEL, help="network whose depth is refined")
    ap.add_argument("--out", type=Path, default=DEPTH_REFINE)
    ap.add_argument("--docs", type=Path, default=None,
                    help="folder for the real frames' before/after pictures")
    ap.add_argument("--max-frames", type=int, default=0, help="frames per split at most (0 = all; tests)")
    args = ap.parse_args(argv)
    card = build(args.data, args.model, args.out, args.max_frames, args.docs)
    print(f"depth refine: {card['passes']} -> {args.out}")
    for key, m in card["validation"].items():
        print(f"  {key:44s} RMSE {m['rmse']:6.2f} m  MAE {m['mae']:6.2f} m  delta1 {m['delta1']:6.2f} %")
    for split, rows in card["test"].items():
        print(f"  {split}: " + ", ".join(f"{k} delta1 {v['delta1']:.2f} % RMSE {v['rmse']:.2f} m"
                                         for k, v in rows.items()))
    print("  HIL drive: " + ", ".join(f"{k} delta1 {v['delta1']:.2f} % RMSE {v['rmse']:.2f} m"
                                    for k, v in card["hil_drive"].items()))
    for fid, rows in card["real_frames_validation_only"].items():
        print(f"  real {fid}: " + ", ".join(f"{k} delta1 {v['delta1']:.2f} % RMSE {v['rmse']:.2f} m"
                                           for k, v in rows.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
