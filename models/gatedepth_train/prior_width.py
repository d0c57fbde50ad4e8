"""Measure how far a shipped network's depth is to be trusted: the parameters of
:class:`gatedepth.network_prior.PriorWidth` (the prior the fused decoder puts around it).

    PYTHONPATH=runtime:models python -m gatedepth_train.prior_width \\
        --model models/quantized/gated2depth_realtime_int8.onnx --frames 16

Renders simulated 1280x720 frames (half day, half night) of drives that neither training
(`make model` renders seeds from its own stream) nor the tests use, runs the network as the
fused decoder does (range prior, no refinement), and reports per depth bin 1.4826 x the median
absolute relative error (the sigma of a Gaussian core), the growth of the error with the depth
gradient (``edge_px``), and the tails.
Simulated frames only: real frames are never used to tune the runtime.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from gatedepth.gates import default_gates
from gatedepth.model_runtime import ModelDecoder
from gatedepth.network_prior import PriorWidth, depth_gradient
from gatedepth_sim.drive import Drive
from gatedepth_sim.render import render_frame_set
from tqdm import tqdm

MAD_TO_SIGMA = 1.4826
DRIVE_SEED0 = 700_000  # far from the dataset's drive seeds and the fixed test drives
BINS_M = (3.0, 6.0, 10.0, 20.0, 40.0, 80.0, 110.0, 145.0, 200.0)
GRAD_BINS = (0.0, 0.02, 0.05, 0.10, 0.30)  # |grad r| / r per pixel
MIN_PIXELS = 2000


def collect(model: Path, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(truth, network depth, gradient) of every pixel with ground truth, over ``frames`` frames."""
    # as the fused decoder runs it: range prior, no refinement
    dec, gates = ModelDecoder(model, refine=None), default_gates()
    truth, pred, grad = [], [], []
    for k in tqdm(range(frames), desc="prior width", unit="frame"):
        drive = Drive(DRIVE_SEED0 + k, night=k % 2 == 1, randomize=True)
        scene = drive.scene_at(1.0 + 0.7 * k)
        fs = render_frame_set(scene, gates, np.random.default_rng([DRIVE_SEED0, k]))
        ambient = fs[3] if k % 4 < 2 else None  # gatedd delivers one; the dataset layout has none
        depth, _ = dec.decode(fs[:3], ambient, gates)
        ok = scene.depth > 0
        truth.append(scene.depth[ok])
        pred.append(depth[ok])
        grad.append(depth_gradient(depth)[ok])
    return np.concatenate(truth), np.concatenate(pred), np.concatenate(grad)


def measure(truth: np.ndarray, pred: np.ndarray, grad: np.ndarray) -> dict:
    """Per depth bin: pixels, sigma of the relative error, 90th percentile / median; per gradient bin
    the median relative error; and the ``edge_px`` that explains the growth with the gradient."""
    rel = np.abs(pred - truth) / truth
    rows = []
    for lo, hi in zip(BINS_M, BINS_M[1:], strict=False):
        b = (truth >= lo) & (truth < hi)
        n = int(b.sum())
        if n < MIN_PIXELS:
            rows.append({"lo_m": lo, "hi_m": hi, "n": n})
            continue
        med = float(np.median(rel[b]))
        rows.append({"lo_m": lo, "hi_m": hi, "n": n, "sigma_rel": MAD_TO_SIGMA * med,
                     "p90_over_median": float(np.percentile(rel[b], 90) / max(med, 1e-9))})
    g_rel = grad / np.maximum(pred, 1e-3)
    grad_rows = []
    for lo, hi in zip(GRAD_BINS, GRAD_BINS[1:], strict=False):
        b = (g_rel >= lo) & (g_rel < hi) & (truth >= 3.0) & (truth < 80.0)
        grad_rows.append({"lo": lo, "hi": hi, "n": int(b.sum()),
                          "median_rel": float(np.median(rel[b])) if b.sum() >= MIN_PIXELS else None})
    # edge_px: sqrt(sigma^2 - (core r)^2) / |grad| over the steep pixels, core = the flat pixels' sigma.
    flat = (g_rel < GRAD_BINS[1]) & (truth >= 3.0) & (truth < 80.0)
    core = MAD_TO_SIGMA * float(np.median(rel[flat])) if flat.any() else 0.0
    steep = (g_rel >= GRAD_BINS[2]) & (truth >= 3.0) & (truth < 80.0) & (grad > 0)
    edge = None
    if steep.sum() >= MIN_PIXELS:
        sig = MAD_TO_SIGMA * np.abs(pred[steep] - truth[steep])
        excess = np.sqrt(np.maximum(sig ** 2 - (core * truth[steep]) ** 2, 0.0))
        edge = float(np.median(excess / grad[steep]))
    return {"depth_bins": rows, "gradient_bins": grad_rows, "flat_sigma_rel": core, "edge_px": edge}


def table(m: dict, current: PriorWidth) -> str:
    lines = ["depth bin [m]     pixels   sigma_rel   p90/median   shipped relative(r) at bin centre"]
    for r in m["depth_bins"]:
        centre = 0.5 * (r["lo_m"] + r["hi_m"])
        shipped = float(np.interp(centre, current.knots_m, current.relative))
        if "sigma_rel" not in r:
            lines.append(f"{r['lo_m']:5.0f}-{r['hi_m']:<5.0f}  {r['n']:9d}   (too few pixels)")
            continue
        lines.append(f"{r['lo_m']:5.0f}-{r['hi_m']:<5.0f}  {r['n']:9d}   {100 * r['sigma_rel']:7.1f} %"
                     f"   {r['p90_over_median']:8.1f}      {100 * shipped:5.1f} %")
    lines.append("|grad r|/r per px   median relative error")
    for g in m["gradient_bins"]:
        v = "-" if g["median_rel"] is None else f"{100 * g['median_rel']:.1f} %"
        lines.append(f"  {100 * g['lo']:4.0f}-{100 * g['hi']:<4.0f} %   {v}  ({g['n']} px)")
    edge = "-" if m["edge_px"] is None else f"{m['edge_px']:.2f}"
    lines.append(f"edge_px {edge} (shipped {current.edge_px})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", type=Path, required=True, help="INT8 ONNX model with its card beside it")
    p.add_argument("--frames", type=int, default=16, help="simulated frames (1280x720)")
    p.add_argument("--json", type=Path, default=None, help="also write the measurement here")
    opts = p.parse_args(argv)
    if opts.frames < 1:
        p.error("--frames must be >= 1")
    m = measure(*collect(opts.model, opts.frames))
    print(table(m, PriorWidth()))
    if opts.json is not None:
        opts.json.write_text(json.dumps(m, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
