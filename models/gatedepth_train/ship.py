"""Export, quantise, evaluate and ship: INT8 ONNX + model cards in models/quantized/, README pictures.

Evaluation is the paper's protocol on the held-out simulated test splits (dense ground truth, 3-150 m)
for least squares, FP32 and INT8 of every trained network, and on the real frames with projected
lidar (lidar pixels, 150 px border crop, 3-80 m), with the per-range-band and lit/unlit breakdown.
The real frames are validation only: nothing is trained or tuned on them. The unlabelled real night
frame is also judged by the re-rendering residual (how well the predicted depth explains the three
slices through the calibrated profiles with a free albedo and ambient per pixel) and by agreement
with least squares where the scene is illuminated.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
from gatedepth import REPO_ROOT
from gatedepth.card_file import card_mismatch, card_path_for, sha256_of
from gatedepth.dataset import Dataset, read_simulation_meta
from gatedepth.decoders import LsqDecoder
from gatedepth.depth_confidence import DEPTH_CONFIDENCE
from gatedepth.depth_refine import DEPTH_REFINE
from gatedepth.gates import GateConfig, default_gates
from gatedepth.measurement import default_sensor
from gatedepth.metrics import (
    REAL_BANDS_M,
    REAL_BORDER_PX,
    REAL_CLIP,
    SIM_CLIP,
    aggregate,
    banded_metrics,
    compute_metrics,
    evaluation_mask,
    format_table,
)
from gatedepth.model_runtime import FULL_SCALE_DN, normalise, pad_to_stride
from gatedepth.ort_options import session_options
from gatedepth.profiles import profiles_for
from gatedepth.range_prior import RANGE_PRIOR, RangePrior
from gatedepth.visualize import colorize_depth, error_map, gray10, write_png
from tqdm import tqdm

from .datasets import read_ids
from .datasets.gated_dataset import AMBIENT_GAIN_RANGE
from .export import export_onnx, load_generator
from .networks import GENERATORS
from .quantize import FrameReader, quantize_int8
from .schedules import SCHEDULE_COMMAND, SCHEDULE_TEXT

TEST_SPLITS = ("test_day", "test_night")
LSQ_ZERO_AMBIENT = "lsq_zero_ambient"  # least squares as the paper's baseline runs it (real frames)
RANGE_PRIOR_SUFFIX = "+range_prior"  # a network's depth with the runtime's range prior
METHOD_LABELS = {"lsq": "least squares", LSQ_ZERO_AMBIENT: "least squares, ambient taken as zero (paper)"}
CALIB_FRAMES = 16
STAGE3_TOLERANCE_D1 = 0.5  # ship the stage-3 model unless it costs more than this on simulated delta1
ILLUMINATED_SPREAD_DN = 55
EMBEDDED_DEFAULT = "realtime"  # the variant the ECU runs by default
# The HIL rig's drive (seed, night, fps, t0_s), shared with the rig's camera as data.
HIL_DRIVE = REPO_ROOT / "tests" / "data" / "hil_drive.json"


def session(path: Path) -> ort.InferenceSession:
    # One thread: on a shared box a spinning 2-thread pool was several times slower (see trainer threads).
    opts = session_options(threads=1)  # exact INT8, as the runtime and the ECU run it
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def run_net(sess: ort.InferenceSession, x: np.ndarray, stride: int = 16) -> np.ndarray:
    h, w = x.shape[1:]
    out = sess.run(None, {sess.get_inputs()[0].name: pad_to_stride(x, stride)[None].astype(np.float32)})[0]
    return np.clip(out[0, 0, :h, :w], 1.0, 150.0)


def build(work: Path, data: Path, name: str, tag: str, run: Path, dark: tuple[float, ...]) -> dict[str, Path]:
    exp = work / "export"
    fp32, int8 = exp / f"{name}_{tag}_fp32.onnx", exp / f"{name}_{tag}_int8.onnx"
    if not fp32.exists():
        gen, _ = load_generator(run / "generator.pt")
        export_onnx(gen, fp32)
    if not int8.exists():
        ids = read_ids(data, "train_day,train_night")
        step = max(1, len(ids) // CALIB_FRAMES)
        quantize_int8(fp32, int8, FrameReader(data, ids[::step][:CALIB_FRAMES], dark, 16))
    return {"fp32": fp32, "int8": int8}


def with_range_prior(preds: dict[str, np.ndarray], slices: np.ndarray,
                     prior: RangePrior | None) -> dict[str, np.ndarray]:
    """Each network's depth, and with a range prior for frames of its size also as the runtime
    decodes it (``<key>+range_prior``)."""
    if prior is None or not prior.applies_to(slices.shape):
        return preds
    return {**preds, **{f"{k}{RANGE_PRIOR_SUFFIX}": prior.apply(d, slices) for k, d in preds.items()}}


def score_frame(per: dict[str, list], slices: np.ndarray, ambient: np.ndarray | None, gt: np.ndarray,
                gates: GateConfig, lsq: LsqDecoder, sessions: dict[str, ort.InferenceSession],
                dark: tuple[float, ...], like_for_like: bool = False, prior: RangePrior | None = None
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Append the paper's metrics of least squares and of every network on one frame to ``per``;
    with ``like_for_like`` also each network on the pixels least squares answers; with ``prior``
    also each network with the range prior. Returns the least-squares depth (0 where it gives none)
    and the networks' depths."""
    d_lsq, valid = lsq.decode(slices, ambient, gates)
    lsq_depth = np.where(valid, d_lsq, 0.0)
    per["lsq"].append(compute_metrics(lsq_depth, gt, clip=SIM_CLIP))
    x = normalise(slices, ambient, np.asarray(dark))
    preds = with_range_prior({k: run_net(s, x) for k, s in sessions.items()}, slices, prior)
    for k in preds:
        per.setdefault(k, []).append(compute_metrics(preds[k], gt, clip=SIM_CLIP))
        if like_for_like and not k.endswith(RANGE_PRIOR_SUFFIX):  # least squares' pixels: all lit
            per.setdefault(f"{k}@lsq_pixels", []).append(
                compute_metrics(preds[k], np.where(valid, gt, 0.0), clip=SIM_CLIP))
    return lsq_depth, preds


def evaluate(data: Path, nets: dict[str, Path], dark: tuple[float, ...],
             max_frames: int, prior: RangePrior | None = None) -> tuple[dict[str, dict[str, dict]], dict]:
    ds, gates = Dataset(data), default_gates()
    lsq = LsqDecoder()
    sessions = {k: session(p) for k, p in nets.items()}
    results: dict[str, dict[str, dict]] = {}
    example: dict = {}
    for split in TEST_SPLITS:
        try:
            ids = ds.read_split(split)[:max_frames]
        except ValueError:
            continue
        per: dict[str, list] = {"lsq": [], **{k: [] for k in sessions}}
        for fid in tqdm(ids, desc=f"evaluate {split}"):
            slices, ambient, gt = ds.read_slices(fid), ds.read_ambient(fid), ds.read_dense(fid)
            lsq_depth, preds = score_frame(per, slices, ambient, gt, gates, lsq, sessions, dark,
                                           like_for_like=True, prior=prior)
            if not example.get(split):
                example[split] = {"id": fid, "slices": slices, "gt": gt, "lsq": lsq_depth, **preds}
        results[split] = {k: aggregate(v) for k, v in per.items()}
    return results, example


def drive_metrics(nets: dict[str, Path], dark: tuple[float, ...], frames: int = 6,
                  prior: RangePrior | None = None) -> dict[str, dict]:
    """The HIL rig's and `make demo`'s drive, offline: the scenes its simulated camera serves by
    default, at the calibration's gates; least squares against every network, dense ground truth."""
    from gatedepth_sim import Drive, render_frame_set

    spec = json.loads(HIL_DRIVE.read_text())
    drive = Drive(seed=int(spec["seed"]), night=bool(spec["night"]))
    gates, lsq = default_gates(), LsqDecoder()
    sessions = {k: session(p) for k, p in nets.items()}
    per: dict[str, list] = {"lsq": [], **{k: [] for k in sessions}}
    for i in tqdm(range(frames), desc="evaluate HIL drive"):
        scene = drive.scene_at(float(spec["t0_s"]) + i / float(spec["fps"]))
        z = render_frame_set(scene, gates, np.random.default_rng(i))
        score_frame(per, z[:3], z[3], scene.depth, gates, lsq, sessions, dark, prior=prior)
    return {k: aggregate(v) for k, v in per.items()}


def rerender_residual(slices: np.ndarray, depth: np.ndarray, profiles: object,
                      dark: np.ndarray, mask: np.ndarray) -> float:
    """RMS (DN) of z - (alpha C(d) + a) with the per-pixel least-squares alpha, a (3 slices, 2 unknowns)."""
    z = slices.reshape(3, -1)[:, mask.ravel()].astype(np.float64) - dark[:3, None]
    c = np.asarray(profiles(depth.ravel()[mask.ravel()].astype(np.float64))).T  # (3, n)
    # Normal equations of [c, 1] per pixel.
    s_cc, s_c, n = (c * c).sum(0), c.sum(0), 3.0
    s_cz, s_z = (c * z).sum(0), z.sum(0)
    det = s_cc * n - s_c**2
    det = np.where(np.abs(det) < 1e-9, 1e-9, det)
    alpha = (s_cz * n - s_c * s_z) / det
    amb = (s_cc * s_z - s_c * s_cz) / det
    res = z - (alpha * c + amb)
    return float(np.sqrt(np.mean(res**2)))


def real_frame(nets: dict[str, Path], dark: tuple[float, ...], real: Path, docs: Path) -> dict[str, dict]:
    ds, gates = Dataset(real), default_gates()
    fid = ds.ids()[0]
    slices = ds.read_slices(fid)
    profiles = profiles_for(gates)
    d_lsq, valid = LsqDecoder().decode(slices, None, gates)
    spread = slices.max(0).astype(np.int32) - slices.min(0)
    lit = (spread >= ILLUMINATED_SPREAD_DN) & (slices.max(0) < 1020) & valid & (d_lsq > 3) & (d_lsq < 80)
    x = normalise(slices, None, np.asarray(dark))
    darr = np.asarray(dark, dtype=np.float64)
    out = {"lsq": {"rerender_rms_dn": rerender_residual(slices, d_lsq, profiles, darr, lit)}}
    depths = {"least squares": np.where(valid, d_lsq, 0.0)}
    for k, p in nets.items():
        d = run_net(session(p), x)
        ratio = np.maximum(d[lit] / d_lsq[lit], d_lsq[lit] / d[lit])
        out[k] = {"rerender_rms_dn": rerender_residual(slices, d, profiles, darr, lit),
                  "agree_lsq_delta1": float(100 * np.mean(ratio < 1.25)),
                  "median_rel_diff_lsq": float(np.median(np.abs(d[lit] - d_lsq[lit]) / d_lsq[lit]))}
        depths[k] = d
    out["_pixels"] = {"illuminated_scored": int(lit.sum())}
    tiles = [("real slices (mean)", cv2.cvtColor(gray10(slices.mean(0)), cv2.COLOR_GRAY2BGR))]
    tiles += [(k, colorize_depth(v)) for k, v in depths.items()]
    write_png(docs / "model_real_frame.png", mosaic(tiles))
    return out


def real_lidar(nets: dict[str, Path], dark: tuple[float, ...], root: Path,
               docs: Path | None = None, prior: RangePrior | None = None) -> dict[str, dict]:
    """The paper's real-data protocol on every frame of ``root`` that has projected lidar: least
    squares and every network, overall and per range band / laser signal. Frames in the dataset
    layout have no ambient exposure (daylight sits in every slice): least squares fits it as an
    offset common to the slices, and beside it runs as the paper's baseline, ambient taken as zero."""
    ds, gates = Dataset(root), default_gates()
    lsq, lsq_zero = LsqDecoder(), LsqDecoder(ambient_offset=False)
    sessions = {k: session(p) for k, p in nets.items()}
    per: dict[str, list] = {"lsq": [], LSQ_ZERO_AMBIENT: [], **{k: [] for k in sessions}}
    bands: dict[str, dict[str, list]] = {k: {} for k in per}
    frames = []
    for fid in ds.ids():
        gt = ds.read_lidar(fid)
        if gt is None:
            continue
        slices, ambient = ds.read_slices(fid), ds.read_ambient(fid)
        mask = evaluation_mask(gt.shape, REAL_BORDER_PX)
        d_lsq, valid = lsq.decode(slices, ambient, gates)
        d_zero, valid_zero = lsq_zero.decode(slices, ambient, gates)
        preds = {"lsq": np.where(valid, d_lsq, 0.0), LSQ_ZERO_AMBIENT: np.where(valid_zero, d_zero, 0.0)}
        x = normalise(slices, ambient, np.asarray(dark))
        preds.update(with_range_prior({k: run_net(sess, x) for k, sess in sessions.items()}, slices, prior))
        for k, d in preds.items():
            per.setdefault(k, []).append(compute_metrics(d, gt, mask, REAL_CLIP))
            for band, m in banded_metrics(d, gt, mask, REAL_CLIP, REAL_BANDS_M, slices).items():
                bands.setdefault(k, {}).setdefault(band, []).append(m)
        frames.append((fid, slices, gt, mask, preds))
    out = {k: {**aggregate(v), "bands": {b: aggregate(ms) for b, ms in bands[k].items()}}
           for k, v in per.items()}
    out["_frames"] = {"ids": [f[0] for f in frames], "root": root.name}
    if docs is not None and frames:
        fid, slices, gt, mask, preds = frames[0]
        scored = np.where(mask, gt, 0.0)
        grow = np.ones((5, 5), np.uint8)
        tiles = [(f"real {fid}: slices (mean)", cv2.cvtColor(gray10(slices.mean(0)), cv2.COLOR_GRAY2BGR)),
                 ("lidar (3-80 m)", cv2.dilate(colorize_depth(np.clip(scored, 0, 80)), grow))]
        for k, d in preds.items():
            if k == LSQ_ZERO_AMBIENT:
                continue
            label = _method_label(k)
            m = out[k]
            tiles.append((f"{label}: d1 {m['delta1']:.0f}% rmse {m['rmse']:.1f}", colorize_depth(d)))
            err = error_map(np.clip(d, *REAL_CLIP) * (d > 0), np.clip(scored, *REAL_CLIP) * (scored > 0))
            tiles.append((f"{label}: |error| at lidar (0-10 m)", cv2.dilate(err, grow)))
        write_png(docs / "model_real_lidar.png", mosaic(tiles))
    return out


def _method_label(key: str) -> str:
    return METHOD_LABELS.get(key, key)


def _band_cell(m: dict[str, float]) -> str:
    if not m.get("n", 0):
        return "– (no lidar)"
    if not np.isfinite(m.get("delta1", float("nan"))):
        return "– (no answer)"
    return f"{m['delta1']:.1f} ({m['rmse']:.1f})"


def real_lidar_markdown(real: dict[str, dict], name: str) -> str:
    """The real-frame-with-lidar section of a model card: overall rows and delta1 per band."""
    keys = [k for k in real if k in METHOD_LABELS or k.startswith(name)]
    rows = "\n".join(f"| {_method_label(k)} | {m['rmse']:.2f} | {m['ard']:.3f} | "
                     f"{m['mae']:.2f} | {m['delta1']:.1f} | {m['delta2']:.1f} | {m['delta3']:.1f} | "
                     f"{m['completeness']:.1f} |" for k in keys for m in [real[k]])
    band_names = list(real[keys[0]]["bands"]) if keys else []
    head = " | ".join(band_names)
    band_rows = "\n".join(
        f"| {_method_label(k)} | "
        + " | ".join(_band_cell(real[k]["bands"][b]) for b in band_names) + " |" for k in keys)
    ids = ", ".join(f"`{i}`" for i in real.get("_frames", {}).get("ids", []))
    return f"""{REAL_LIDAR_HEADING} (validation only: never trained or tuned on)
Frames {ids} (Gated2Depth layout, HDL64 lidar projected into the gated camera), the paper's protocol:
lidar pixels, 150 px border crop, 3-80 m. Least squares answers only illuminated pixels (its completeness);
without an ambient exposure it fits the ambient level as an offset common to the slices.

| method | RMSE [m] | ARD | MAE [m] | δ1 [%] | δ2 [%] | δ3 [%] | compl. [%] |
|---|---|---|---|---|---|---|---|
{rows}

δ1 [%] (RMSE [m]) per lidar range band and on pixels with / without laser signal (spread ≥ 55 DN):

| method | {head} |
|---|{'---|' * len(band_names)}
{band_rows}
"""


def mosaic(tiles: list[tuple[str, np.ndarray]], cols: int = 2,
           size: tuple[int, int] = (640, 360)) -> np.ndarray:
    imgs = []
    for label, img in tiles:
        t = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        cv2.putText(t, label, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2, cv2.LINE_AA)
        imgs.append(t)
    while len(imgs) % cols:
        imgs.append(np.zeros_like(imgs[0]))
    rows = [np.hstack(imgs[i:i + cols]) for i in range(0, len(imgs), cols)]
    return np.vstack(rows)


def git_commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def shipped_model(out: Path, name: str) -> Path:
    """The shipped INT8 file of variant ``name``; SystemExit if it is not the file its card describes."""
    path = out / f"gated2depth_{name}_int8.onnx"
    card = json.loads(card_path_for(path).read_text())
    why = card_mismatch(path, path.read_bytes(), card.get("sha256"), card="model card")
    if why is not None:
        raise SystemExit(why)
    return path


def shipped_models(out: Path, names: list[str]) -> dict[str, Path]:
    """``<name>_shipped_int8`` -> the shipped file of each of ``names`` that ships in ``out``."""
    return {f"{name}_shipped_int8": shipped_model(out, name) for name in names
            if (out / f"gated2depth_{name}_int8.onnx").exists()}


def range_prior_for(data: Path, fingerprint: str | None, nets: dict[str, Path], dark: tuple[float, ...],
                    calibration_id: str, out: Path) -> RangePrior:
    """The range prior of the run's dataset. Its quantile is chosen with the embedded default's
    network (the runtime applies the prior to every model): the one this run trained, else the
    shipped one. A shipped prior built from the same dataset is kept when the run does not retrain
    the embedded default, so the cards of models not retrained stay true."""
    from .range_prior import build as build_range_prior

    path = out / RANGE_PRIOR.name
    trained = f"{EMBEDDED_DEFAULT}_stage2_int8"
    if trained not in nets and path.exists() and fingerprint is not None:
        shipped = RangePrior.load(path)
        if shipped.card.get("data", {}).get("simulator") == fingerprint:
            return shipped
    candidates = [trained, f"{EMBEDDED_DEFAULT}_shipped_int8",
                  *(k for k in nets if k.endswith("_stage2_int8"))]
    chooser = next(k for k in candidates if k in nets)
    chooser_session = session(nets[chooser])
    return build_range_prior(
        data, lambda z, amb: run_net(chooser_session, normalise(z, amb, np.asarray(dark))), chooser,
        calibration_id, path, command="make model (gatedepth_train.ship, from the run's dataset)")


def ship(work: Path, data: Path, variants: list[str], opts: argparse.Namespace, schedule: dict) -> None:
    sensor, gates = default_sensor(), default_gates()
    dark = tuple(float(d) for d in sensor.dark_levels)
    profiles = profiles_for(gates)
    nets: dict[str, Path] = {}
    for name in variants:
        for tag, run in (("stage2", work / "runs" / name), ("stage3", work / "runs" / f"{name}_stage3")):
            if (run / "generator.pt").exists():
                for prec, path in build(work, data, name, tag, run, dark).items():
                    nets[f"{name}_{tag}_{prec}"] = path
    # The shipped models of the variants this run does not retrain are scored beside it.
    others = shipped_models(Path(opts.out), [n for n in schedule if n not in variants])
    eval_nets = {**nets, **others}
    Path(opts.out).mkdir(parents=True, exist_ok=True)
    sim_meta = read_simulation_meta(data) or {}
    prior = range_prior_for(data, sim_meta.get("simulator"), eval_nets, dark, profiles.calibration_id,
                            Path(opts.out))
    results, example = evaluate(data, eval_nets, dark, max_frames=getattr(opts, "eval_frames", 8),
                                prior=prior)
    int8 = {k: v for k, v in eval_nets.items() if k.endswith("_int8")}
    real = real_frame(int8, dark, opts.real, opts.docs)
    lidar = real_lidar(eval_nets, dark, opts.real_lidar, opts.docs, prior=prior)
    drive = drive_metrics(int8, dark, prior=prior)
    (work / "eval.json").write_text(json.dumps({"sim": results, "real": real, "real_lidar": lidar,
                                                "hil_drive": drive}, indent=1))
    tables = []
    for split, res in results.items():
        tables.append(format_table([(k, v) for k, v in res.items()], title=f"{split} (simulated, dense GT)"))
    tables.append(format_table(list(drive.items()), title="HIL drive (night street seed 1, dense GT)"))
    tables.append(format_table([(k, v) for k, v in lidar.items() if not k.startswith("_")],
                               title="real frames with lidar (3-80 m, 150 px crop)"))
    (work / "results.txt").write_text("\n\n".join(tables) + "\n\nreal frame:\n" + json.dumps(real, indent=1))
    print("\n\n".join(tables))
    print(json.dumps(real, indent=1))
    if example:
        split = next(iter(example))
        ex = example[split]
        tiles = [("slices (mean)", cv2.cvtColor(gray10(ex["slices"].mean(0)), cv2.COLOR_GRAY2BGR)),
                 ("ground truth", colorize_depth(ex["gt"])), ("least squares", colorize_depth(ex["lsq"]))]
        tiles += [(k, colorize_depth(ex[k])) for k in eval_nets if k.endswith("_int8")]
        write_png(opts.docs / "model_sim_test.png", mosaic(tiles))

    for name in variants:
        def d1(tag: str, name: str = name) -> float:
            key = f"{name}_{tag}_int8"
            vals = [res[key]["delta1"] for res in results.values() if key in res]
            return float(np.mean(vals)) if vals else float("nan")
        def residual(tag: str, name: str = name) -> float:
            return float(real.get(f"{name}_{tag}_int8", {}).get("rerender_rms_dn", float("inf")))
        # Stage 3 exists for real frames: ship it only if it explains the real frame better (lower
        # re-rendering residual) and costs at most STAGE3_TOLERANCE_D1 of simulated delta1.
        keep3 = (f"{name}_stage3_int8" in nets and d1("stage3") >= d1("stage2") - STAGE3_TOLERANCE_D1
                 and residual("stage3") < residual("stage2"))
        tag = "stage3" if keep3 else "stage2"
        src = nets[f"{name}_{tag}_int8"]
        dst = Path(opts.out) / f"gated2depth_{name}_int8.onnx"
        dst.parent.mkdir(parents=True, exist_ok=True)
        data_bytes = src.read_bytes()
        dst.write_bytes(data_bytes)
        v = schedule[name]
        run_dir = work / "runs" / (name if tag == "stage2" else f"{name}_stage3")
        done = {}
        for rd in (work / "runs" / name, work / "runs" / f"{name}_stage3"):
            if (rd / "results.json").exists():
                done.update(json.loads((rd / "results.json").read_text()))
        steps_done = [int(done.get(str(k), {}).get("steps_done", 0)) for k in (1, 2, 3)]
        base_cfg = json.loads((work / "runs" / name / "config.json").read_text())  # the stages 1+2 run
        card = {
            "format": "gatedepth-model-card/1",
            "name": f"gated2depth-{name}-int8",
            "file": dst.name,
            "sha256": sha256_of(data_bytes),
            "size_bytes": len(data_bytes),
            "architecture": {"arch": v["arch"], "width": v["width"],
                             "description": ARCH_TEXT[v["arch"]] + INPUT_TEXT},
            "stages": "1,2,3" if tag == "stage3" else "1,2",
            "shipped_stage_rule": "stage 3 only if it lowers the real frame's re-rendering residual and "
                                  f"costs at most {STAGE3_TOLERANCE_D1} of simulated INT8 delta1",
            "calibration_id": profiles.calibration_id,
            "gates": gates.to_dict(),
            "dark_levels": list(dark),
            "stride": GENERATORS[v["arch"]].stride,
            "input": {"name": "slices", "shape": ["N", 3, "H", "W"], "dtype": "float32",
                      "preprocessing": "per slice (z_i - dark_i - (ambient - dark_ambient)) / 1023, ambient "
                                       "term only if an ambient exposure exists; clip [-0.1, 1]; pad H, W "
                                       "(edge) to a multiple of 16",
                      "full_scale_dn": FULL_SCALE_DN},
            "output": {"name": "depth", "shape": ["N", 1, "H", "W"], "unit": "m", "min_depth_m": 1.0,
                       "max_depth_m": 150.0},
            "quantization": "onnxruntime static QDQ, per-channel int8 weights, uint8 activations, MinMax "
                            f"calibration on {CALIB_FRAMES} simulated training frames (368x640 crops); "
                            "2x2 ConvTranspose rewritten as 1x1 Conv + DepthToSpace; the input transform "
                            "FP32 up to one quantisation at the first conv's input; output conv FP32",
            "training": {
                "command": SCHEDULE_COMMAND[opts.schedule]
                + ("" if variants == [EMBEDDED_DEFAULT] else f", with --variants {','.join(variants)}"),
                "schedule": opts.schedule, "schedule_text": SCHEDULE_TEXT[opts.schedule],
                "crop": list(v["crop"]), "batch": v["batch"],
                "steps_planned_stage1_2_3": list(v["steps"]),
                "steps_stage1_2_3": steps_done,
                "minutes_cap_stages12_stage3": [base_cfg.get("max_minutes", v["minutes"][0]),
                                                v["minutes"][1]],
                "lr": v["lr"], "disc_width": v["disc_width"],
                "validation_after_each_stage": done,
                "full_schedule_steps": list(FULL_STEPS[name]),
                "config": portable(json.loads((run_dir / "config.json").read_text())),
                "data": {"simulator": "gatedepth-sim simulate", "frames": opts.sim_frames,
                         "seed": opts.sim_seed,
                         "simulator_fingerprint": sim_meta.get("simulator", "unrecorded"),
                         "simulation_json": sim_meta if len(json.dumps(sim_meta)) < 4000 else "see dataset"},
                "real_frames_stage3": str(Path(opts.real).name),
                "repo_commit": git_commit(),
                "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            },
            "range_prior": range_prior_ref(prior),
            "metrics_sim_test": {split: {k: res[k] for k in res if k == "lsq" or k.startswith(name)}
                                 for split, res in results.items()},
            "real_frame": {k: v for k, v in real.items() if k == "lsq" or k.startswith(name)},
            "metrics_hil_drive": {k: v for k, v in drive.items() if k == "lsq" or k.startswith(name)},
            "metrics_real_lidar": {k: v for k, v in lidar.items()
                                   if k in (*METHOD_LABELS, "_frames") or k.startswith(name)},
        }
        dst.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
        dst.with_suffix(".md").write_text(card_markdown(card, results, name) + "\n"
                                          + range_prior_markdown(card) + "\n"
                                          + real_lidar_markdown(card["metrics_real_lidar"], name))
        print(f"shipped {dst} ({len(data_bytes) / 1e6:.1f} MB, {tag})")
    if EMBEDDED_DEFAULT in variants:  # chosen with the embedded default as the runtime decodes it
        from .depth_confidence import build as build_depth_confidence
        from .depth_refine import build as build_depth_refine

        out = Path(opts.out)
        model, frames = out / f"gated2depth_{EMBEDDED_DEFAULT}_int8.onnx", getattr(opts, "eval_frames", 0)
        build_depth_refine(data, model, out / DEPTH_REFINE.name, max_frames=frames, docs=opts.docs)
        # counted on the decode the runtime now runs: that model with that refinement
        build_depth_confidence(data, model, out / DEPTH_CONFIDENCE.name, refine=out / DEPTH_REFINE.name,
                               max_frames=frames, docs=opts.docs)


REAL_LIDAR_HEADING = "## Real frames with lidar"


def range_prior_ref(prior: RangePrior) -> dict:
    """What a model card says about the range prior the runtime applies to its depth."""
    return {k: prior.card.get(k) for k in ("file", "sha256", "quantile", "cell", "chosen_by", "data")}


def rescore_shipped(names: list[str], opts: argparse.Namespace) -> None:
    """Score already shipped models (not retrained in this run) and put the result into their
    cards; everything else in a card stays as its training run wrote it. The real frames with
    lidar: least squares, each network alone and with the shipped range prior. With the run's
    simulated dataset (``--work``/sim) also the test split and the HIL drive, network alone and
    with the range prior, side by side (a card's own simulated rows are those of its dataset;
    least squares' rows beside them are scored again, as the runtime's least squares now reads).
    The README's picture of the real frame shows least squares and every network."""
    dark = tuple(float(d) for d in default_sensor().dark_levels)
    paths = {name: shipped_model(Path(opts.out), name) for name in names}
    prior_path = Path(opts.out) / RANGE_PRIOR.name
    prior = RangePrior.load(prior_path) if prior_path.exists() else None
    shipped = {f"{name}_shipped_int8": path for name, path in paths.items()}
    lidar = real_lidar(shipped, dark, opts.real_lidar, opts.docs, prior=prior)
    data = Path(opts.work) / "sim" if getattr(opts, "work", None) else None
    sim: dict = {}
    sim_meta = read_simulation_meta(data) if data is not None else None
    if prior is not None and data is not None and sim_meta is not None:
        results, _ = evaluate(data, shipped, dark, max_frames=getattr(opts, "eval_frames", 20), prior=prior)
        sim = {"dataset": sim_meta.get("simulator"),
               "sim_test": results, "hil_drive": drive_metrics(shipped, dark, prior=prior)}
    for name, onnx_path in paths.items():
        card_path, md_path = onnx_path.with_suffix(".json"), onnx_path.with_suffix(".md")
        card = json.loads(card_path.read_text())
        card["metrics_real_lidar"] = {k: v for k, v in lidar.items()
                                      if k in (*METHOD_LABELS, "_frames") or k.startswith(name)}
        if prior is not None:
            card["range_prior"] = range_prior_ref(prior)
        if sim:
            card["metrics_range_prior"] = {
                "dataset": sim["dataset"],
                "sim_test": {sp: _rows_of(r, name) for sp, r in sim["sim_test"].items()},
                "hil_drive": _rows_of(sim["hil_drive"], name)}
            # Least squares' rows beside the network's own follow the runtime's least squares; the
            # network's rows stay those of its training run.
            for sp, r in sim["sim_test"].items():
                if sp in card.get("metrics_sim_test", {}):
                    card["metrics_sim_test"][sp]["lsq"] = r["lsq"]
            if "metrics_hil_drive" in card:
                card["metrics_hil_drive"]["lsq"] = sim["hil_drive"]["lsq"]
        if "config" in card.get("training", {}):
            card["training"]["config"] = portable(card["training"]["config"])
        card_path.write_text(json.dumps(card, indent=1) + "\n")
        md = md_path.read_text()
        if sim and "metrics_sim_test" in card:
            md = card_markdown(card, card["metrics_sim_test"], name)
        for heading in (RANGE_PRIOR_HEADING, REAL_LIDAR_HEADING):
            md = md[:md.index(heading)].rstrip() + "\n" if heading in md else md
        md += "\n" + range_prior_markdown(card) if "range_prior" in card else ""
        md_path.write_text(md + "\n" + real_lidar_markdown(card["metrics_real_lidar"], name))
        print(f"rescored {onnx_path.name}")


RANGE_PRIOR_HEADING = "## Range prior on pixels without laser signal"
METRICS_HEAD = ("| method | RMSE [m] | ARD | MAE [m] | δ1 [%] | δ2 [%] | δ3 [%] | compl. [%] |\n"
                "|---|---|---|---|---|---|---|---|")


def _rows_of(res: dict, name: str) -> dict:
    """Least squares and the model's own rows (no like-for-like subsets)."""
    return {k: v for k, v in res.items() if k == "lsq" or (k.startswith(name) and "@" not in k)}


def _metric_row(label: str, m: dict) -> str:
    return (f"| {label} | {m['rmse']:.2f} | {m['ard']:.3f} | {m['mae']:.2f} | {m['delta1']:.2f} | "
            f"{m['delta2']:.2f} | {m['delta3']:.2f} | {m['completeness']:.1f} |")


def range_prior_markdown(card: dict) -> str:
    """The card's range-prior section: what the runtime applies and, where measured, the network
    alone against the network with the prior on the simulated test split and the HIL drive."""
    ref = card["range_prior"]
    text = f"""{RANGE_PRIOR_HEADING}
The runtime (`ModelDecoder`: `infer`, `serve`, `--method fused`, the HIL rig) clips this network's
depth on pixels without laser signal (max - min over the slices < 55 DN) into the range their image
position allows. Pixels with laser signal keep the network's answer. Rows `+range_prior` are the
network with the prior, the others the network alone. The runtime then also moves depth edges onto
the slices' edges (`gatedepth.depth_refine`, with its own card `depth_refine.json`). The embedded
default's decode also reports a per-pixel confidence (`gatedepth.depth_confidence`, with its own
card `depth_confidence.json`, counted for that network and that refinement only).
- Range: quantiles {ref['quantile']:g} and {1 - ref['quantile']:g} of the depth at that position over the
  simulated training drives, per {ref['cell']}x{ref['cell']}-pixel block (`gatedepth.range_prior`).
- File: `{ref['file']}`, sha256 `{ref['sha256']}`.
- Quantile chosen by: {ref['chosen_by']}.
"""
    mrp = card.get("metrics_range_prior")
    if not mrp:
        return text
    parts = [text, f"Measured side by side on the simulated dataset `{mrp['dataset']}` (test split, dense "
                   "ground truth, 3-150 m) and on the HIL drive:\n"]
    for title, res in [*mrp["sim_test"].items(), ("HIL drive", mrp["hil_drive"])]:
        rows = "\n".join(_metric_row(k, m) for k, m in res.items())
        parts.append(f"{title}:\n\n{METRICS_HEAD}\n{rows}\n")
    return "\n".join(parts)


def portable(config: dict) -> dict:
    """A run's config with paths relative to the repository (others by name only): a card must not
    carry the paths of the machine it was made on."""
    out = {}
    for k, v in config.items():
        if isinstance(v, str) and v.startswith("/"):
            path = Path(v)
            v = str(path.relative_to(REPO_ROOT)) if path.is_relative_to(REPO_ROOT) else path.name
        out[k] = v
    return out


FULL_STEPS = {"paper": (60000, 40000, 10000), "realtime": (60000, 40000, 10000)}
INPUT_TEXT = ("; in front of the first conv a fixed transform turns z/1023 into the three slice ratios "
              "and a log total level (4 channels), which keeps 8-bit activations well conditioned (FP32 "
              "in training and in the INT8 graph, quantised once at the first conv's input)")
ARCH_TEXT = {
    "paper": "Gated2Depth multi-scale U-Net: encoder 32-64-128-256-512 (two 3x3 conv + LeakyReLU 0.2 per "
             "level, 2x2 max-pool), decoder 2x2 stride-2 transposed convs + skip concatenation, 1x1 "
             "outputs at 1, 1/2, 1/4 (only full scale exported)",
    "realtime": "real-time variant (ours): 4x4 stride-4 stem (a learned space-to-depth that sees every "
                "pixel), dense 3x3 convs at 1/4, 1/8, 1/16 (channels 2, 3, 4 x width; three at 1/16, one "
                "dilated, for context), decoder with 2x2 transposed convs + skips back to 1/4, and a 1x1 "
                "head predicting 16 sub-pixel depths per 1/4-scale cell, rearranged to full resolution "
                "by DepthToSpace: no learned layer runs at full resolution; outputs at 1, 1/4, 1/8 (only "
                "full scale exported)",
}


def card_markdown(card: dict, results: dict, name: str) -> str:
    t = card["training"]
    steps = " / ".join(str(s) for s in t["steps_stage1_2_3"])
    full = " / ".join(str(s) for s in t["full_schedule_steps"])
    planned = " / ".join(str(s) for s in t["steps_planned_stage1_2_3"])
    caps = " / ".join(str(s) for s in t["minutes_cap_stages12_stage3"])
    # where it ran: the GPU, else the torch threads; and the learning-rate schedule
    ran_on = f" ({t['config']['gpu']})" if t["config"].get("gpu") else ""
    threads = int(t["config"].get("threads") or 0)
    if not ran_on and threads > 0:
        ran_on = f", {threads} torch thread{'s' if threads > 1 else ''}"
    if t["config"].get("lr_decay", "none") == "cosine":
        ran_on += ", each stage's rate falling to 0 by a cosine"
    p_dim = float(t["config"].get("p_dim_laser") or 0.0)
    dim = (f", the laser return weakened in places (a smooth random field, `--p_dim_laser`) on {p_dim:.0%}"
           " of them" if p_dim > 0 else "")
    p_gain = float(t["config"].get("p_ambient_gain") or 0.0)
    if p_gain > 0:
        lo, hi = t["config"].get("ambient_gain_range") or AMBIENT_GAIN_RANGE
        dim += (f", each slice's ambient light scaled by its own gain ({lo}-{hi}, `--p_ambient_gain`, "
                f"`--ambient_gain_range`) on {p_gain:.0%} of them")
    stage3 = (f"stage 3 on the unlabelled real frame `{t['real_frames_stage3']}`"
              if t["steps_planned_stage1_2_3"][2] > 0 else "no stage 3 (self-supervised on real frames)")
    gate_rows = [[s["delay_ns"], s["gate_width_ns"], s["pulse_width_ns"], s["pulse_count"]]
                 for s in card["gates"]["slices"]]
    rows = []
    for split, res in results.items():
        for k, m in res.items():
            if k == "lsq" or k.startswith(name):
                rows.append(f"| {split} | {k} | {m['rmse']:.2f} | {m['ard']:.3f} | {m['mae']:.2f} | "
                            f"{m['delta1']:.2f} | {m['delta2']:.2f} | {m['delta3']:.2f} | "
                            f"{m['completeness']:.1f} |")
    real = "\n".join(f"| {k} | {v.get('rerender_rms_dn', float('nan')):.2f} | "
                     f"{v.get('agree_lsq_delta1', float('nan')):.1f} |"
                     for k, v in card["real_frame"].items() if not k.startswith("_"))
    drive_rows = "\n".join(f"| {k} | {m['rmse']:.2f} | {m['ard']:.3f} | {m['mae']:.2f} | {m['delta1']:.2f} | "
                           f"{m['delta2']:.2f} | {m['delta3']:.2f} | {m['completeness']:.1f} |"
                           for k, m in card.get("metrics_hil_drive", {}).items())
    return f"""# Model card: {card['name']}

File `{card['file']}`, {card['size_bytes'] / 1e6:.2f} MB, sha256 `{card['sha256']}` (the runtime refuses
the file if this does not match). Machine-readable card: `{Path(card['file']).with_suffix('.json').name}`.

## Architecture
{card['architecture']['description']}. Base width {card['architecture']['width']}.
Trained stages: {card['stages']} ({card['shipped_stage_rule']}).

## Bound to
Calibration id `{card['calibration_id']}` and gate configuration (delay, gate width, pulse width, pulses)
`{gate_rows}`.
Frames with other gate settings are not decoded by this model; the runtime falls back to least squares.

## Input / output
Input `slices` float32 (N, 3, H, W), H and W multiples of {card['stride']}: {card['input']['preprocessing']}.
Dark levels {card['dark_levels']} (slices 0..2, ambient). Output `depth` float32 (N, 1, H, W) metres,
clipped to [{card['output']['min_depth_m']}, {card['output']['max_depth_m']}].

## Quantisation
{card['quantization']}.

## Training
{t.get('schedule_text', SCHEDULE_TEXT['short'])}{ran_on}: {steps} iterations of stages 1 / 2 / 3 (planned
{planned}, capped at {caps} minutes for stages 1+2 / 3), batch {t['batch']}, {t['crop'][0]}x{t['crop'][1]}
crops of full-resolution frames (full height: the crop borders are the image's borders, so pixels
without laser signal can be decided by position), Adam lr {t['lr']}, PatchGAN base width
{t['disc_width']} (paper 64; its loss weight is 1e-3).
A full schedule (`--schedule full`: lr 1e-4, D width 64, 720x640 crops, GPUs, `--nproc` for DDP) is
{full} iterations; expect clearly better numbers from it.
Command: `{t['command']}`. Data: `{t['data']['simulator']} --frames {t['data']['frames']} --seed
{t['data']['seed']}` (simulator fingerprint `{t['data']['simulator_fingerprint']}`, repo commit
`{t['repo_commit']}`), the ambient exposure dropped on {t['config'].get('p_drop_ambient', 0.3):.0%} of the
training frames (the dataset layout has none; gatedd delivers one){dim}; {stage3}. No real frame's depth
is used for training or for choosing a checkpoint within a run; the real day frame's lidar score
does decide whether a change of the simulator is kept (`sim/docs/simulator.md` says which were
not). Exported and scored {t['date']}.

## Metrics (held-out simulated test split, dense ground truth, 3-150 m)
| split | method | RMSE [m] | ARD | MAE [m] | δ1 [%] | δ2 [%] | δ3 [%] | compl. [%] |
|---|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}

## HIL drive (the scenes the HIL rig and `make demo` serve; night street seed 1, 6 frame sets)
| method | RMSE [m] | ARD | MAE [m] | δ1 [%] | δ2 [%] | δ3 [%] | compl. [%] |
|---|---|---|---|---|---|---|---|
{drive_rows}

## Real frame (no ground truth)
Re-rendering residual (RMS DN of the slices explained by the depth with a free per-pixel albedo and ambient,
illuminated pixels) and agreement with least squares (δ1 of the ratio, same pixels):

| method | residual [DN] | agreement δ1 [%] |
|---|---|---|
{real}
"""
