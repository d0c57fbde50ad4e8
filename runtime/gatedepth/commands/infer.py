"""``gatedepth infer``: decode depth for samples of a Gated2Depth-layout dataset.

Writes ``OUT/<id>.npz`` (``arr_0``: float32 depth in metres at full size, 0 = no estimate),
``OUT/<id>.png`` (colourised 3-80 m) and ``OUT/meta.json`` (method, gates, timing). ``--method fused``
adds ``confidence`` (float32, 0..1) and ``sigma_m`` (posterior standard deviation, metres) to each
npz and ``OUT/<id>_confidence.png`` (grey, black 0 to white 1); see :mod:`gatedepth.fused`.
``--method model`` adds the same ``confidence`` and picture where its confidence card describes
the decode (:mod:`gatedepth.depth_confidence`: the shipped real-time network, refinement on).
``--min-confidence C`` then leaves pixels below C unanswered (0), as a depth camera's confidence
threshold does: fewer pixels, fewer wrong ones.

Every sample's slice files are checked before anything is decoded, and the outputs are written to
a hidden folder beside OUT and moved into OUT only when every frame has been decoded (meta.json
last), so a run that fails leaves OUT as it was.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gatedepth.cli import CommandError
from gatedepth.dataset import SIMULATION_META, SLICE_DIRS, Dataset, DatasetError, select_ids
from gatedepth.decoders import DECODERS, DecoderChooser, DecoderUnavailable, get_decoder
from gatedepth.gates import GateConfig, default_gates
from gatedepth.visualize import colorize_depth, confidence_picture, write_png

# Optional, in the dataset root: the GateConfig the frames were taken with (``gates`` key or the
# config itself); ``gatedepth-sim simulate`` records it in its simulation record (SIMULATION_META).
GATES_FILES = ("gates.json", SIMULATION_META)
MODEL_METHODS = ("model", "fused")  # methods that run a network (and take --model)


def register(parser: argparse.ArgumentParser) -> None:
    parser.epilog = ("example: gatedepth infer tests/data/real/gated2depth_example_day "
                     "--ids example_day --method model --out out/day")
    parser.add_argument("root", type=Path, help="dataset root (Gated2Depth layout)")
    sel = parser.add_mutually_exclusive_group()
    sel.add_argument("--split", action="append", help="split file or name (e.g. test_night); repeatable")
    sel.add_argument("--ids", nargs="+", help="sample ids")
    parser.add_argument("--method", default="lsq", help=f"decoder: {', '.join(DECODERS)} (default lsq)")
    parser.add_argument("--model", type=Path, default=None,
                        help="ONNX model for --method model or fused "
                        "(default: the real-time network, the embedded default)")
    parser.add_argument("--gates", type=Path, default=None,
                        help="gate config JSON (default: ROOT/gates.json or ROOT/simulation.json, "
                        "else the shipped calibration's gates)")
    parser.add_argument("--refine", choices=("on", "off"), default="on",
                        help="--method model: on moves the network's depth edges onto the slices' edges "
                             "(gatedepth.depth_refine, the shipped card); off: the network's depth with its "
                             "range prior only (default on)")
    parser.add_argument("--min-confidence", type=float, default=None, metavar="C",
                        help="answer only pixels whose confidence is at least C (0..1; the others get 0 = "
                             "no estimate): --method fused, or model with its confidence card. Frames that "
                             "fall back to least squares keep its answer (measured pixels only)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--no-png", action="store_true", help="skip the colourised pictures")


def load_gates(root: Path, explicit: Path | None) -> GateConfig:
    """The gate settings a dataset was taken with (so that LSQ picks the matching profiles)."""
    path = explicit
    if path is None:
        found = [root / name for name in GATES_FILES if (root / name).is_file()]
        if not found:
            return default_gates()
        path = found[0]
    try:
        d = json.loads(Path(path).read_text())
        return GateConfig.from_dict(d.get("gates", d))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CommandError(f"{path}: not a gate configuration ({exc})") from exc


def save_depth(path: Path, depth: np.ndarray, **extra: np.ndarray) -> None:
    bio = io.BytesIO()
    arrays = {"arr_0": depth, **extra}
    np.savez_compressed(bio, **{k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()})
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(bio.getvalue())
    os.replace(tmp, path)


def check_output(out: Path) -> None:
    """OUT must be a folder or not exist yet, and its parent (if it exists) must be a folder."""
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out}: exists and is not a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise CommandError(f"--out {out}: {parent} is not a folder")
            break


def check_inputs(ds: Dataset, ids: list[str]) -> None:
    """Every sample's three slices must exist before the first frame is decoded."""
    missing = [ds.root / d / f"{i}.png" for i in ids for d in SLICE_DIRS
               if not (ds.root / d / f"{i}.png").is_file()]
    if missing:
        more = f" (and {len(missing) - 1} more file(s))" if len(missing) > 1 else ""
        raise CommandError(f"{missing[0]}: missing{more}; nothing written")


class Staging:
    """A hidden folder beside OUT that collects the outputs; :meth:`publish` moves them into OUT
    (meta.json last), :meth:`discard` removes it and any parent folders it had to create."""

    def __init__(self, out: Path) -> None:
        out = out.resolve()
        self.out = out
        self.created = [p for p in [out.parent, *out.parent.parents] if not p.exists()]
        out.parent.mkdir(parents=True, exist_ok=True)
        self.path = out.parent / f".{out.name}.infer-{os.getpid()}"
        shutil.rmtree(self.path, ignore_errors=True)
        self.path.mkdir()

    def publish(self) -> None:
        self.out.mkdir(exist_ok=True)
        (self.out / "meta.json").unlink(missing_ok=True)  # OUT looks unfinished until the end
        for f in sorted(self.path.iterdir()):
            if f.name != "meta.json":
                os.replace(f, self.out / f.name)
        os.replace(self.path / "meta.json", self.out / "meta.json")
        self.path.rmdir()
        self.created = []

    def discard(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
        for p in self.created:  # innermost first
            try:
                p.rmdir()
            except OSError:
                break


def _decode(chooser: DecoderChooser | None, decoder: object, slices: np.ndarray, ambient: np.ndarray | None,
            gates: GateConfig) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Depth (0 = no estimate) and the extra maps of decoders that report them."""
    if chooser is not None:
        decoder = chooser.choose(gates)[1]
    if hasattr(decoder, "decode_full"):
        res = decoder.decode_full(slices, ambient, gates)
        return res.depth, {"confidence": res.confidence, "sigma_m": res.sigma}
    with_conf = getattr(decoder, "decode_with_confidence", None)
    if callable(with_conf):
        depth, valid, conf = with_conf(slices, ambient, gates)
        extra = {} if conf is None else {"confidence": conf}
    else:
        (depth, valid), extra = decoder.decode(slices, ambient, gates), {}  # type: ignore[attr-defined]
    return np.where(valid, depth, 0.0).astype(np.float32), extra


def run(args: argparse.Namespace) -> int:
    check_output(args.out)
    try:
        ds = Dataset(args.root)
        groups = select_ids(ds, args.split, args.ids)
    except DatasetError as exc:
        raise CommandError(str(exc)) from exc
    gates = load_gates(args.root, args.gates)
    if args.model is not None and args.method not in MODEL_METHODS:
        raise CommandError(f"--model is only used with --method {' or '.join(MODEL_METHODS)}")
    ids = list(dict.fromkeys(i for _, g in groups for i in g))
    check_inputs(ds, ids)
    kw: dict[str, object] = (
        {"model_path": args.model} if args.method in MODEL_METHODS and args.model is not None else {})
    if args.refine == "off":
        if args.method != "model":
            raise CommandError("--refine off is only used with --method model (fused and lsq do not refine)")
        kw["refine"] = None
    if args.min_confidence is not None and not 0.0 <= args.min_confidence <= 1.0:  # NaN too
        raise CommandError(f"--min-confidence {args.min_confidence}: must be within 0..1")
    try:
        decoder = get_decoder(args.method, **kw)
    except (DecoderUnavailable, OSError, ValueError, RuntimeError) as exc:  # e.g. model file missing
        raise CommandError(f"--method {args.method}: {exc}") from exc
    if args.min_confidence is not None and not (
            hasattr(decoder, "decode_full") or getattr(decoder, "confidence", None) is not None):
        why = getattr(decoder, "confidence_note", "it reports none")
        raise CommandError(f"--min-confidence: --method {args.method} gives no confidence here ({why})")
    # A network bound to other gate settings: least squares, with a warning.
    chooser = DecoderChooser(decoder) if args.method in MODEL_METHODS else None
    try:
        staging = Staging(args.out)
    except OSError as exc:
        raise CommandError(f"--out {args.out}: cannot create it ({exc.strerror or exc})") from exc
    try:
        try:
            t_decode = _decode_all(ds, ids, chooser, decoder, gates, staging.path, args)
            meta = {"method": args.method, "model": str(args.model) if args.model else None,
                    "dataset": str(args.root), "gates": gates.to_dict(), "frames": len(ids),
                    "refine": getattr(decoder, "refine_note", None),
                    "confidence": getattr(decoder, "confidence_note", None),
                    "min_confidence": args.min_confidence,
                    "decode_seconds_per_frame": t_decode / max(len(ids), 1)}
            if args.method == "fused":
                meta["npz_keys"] = {"arr_0": "depth [m]", "confidence": "P(|error| < 5 % of depth), 0..1",
                                    "sigma_m": "posterior standard deviation [m]"}
            elif getattr(decoder, "confidence", None) is not None:
                meta["npz_keys"] = {"arr_0": "depth [m]", "confidence": "P(|error| < 5 % of depth), 0..1 "
                                    "(frames least squares decoded have none)"}
            (staging.path / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
            staging.publish()
        except OSError as exc:  # disk full, permissions: nothing is left half-written either
            raise CommandError(f"--out {args.out}: cannot write the results ({exc.strerror or exc})") from exc
    finally:
        staging.discard()
    ms = 1e3 * t_decode / max(len(ids), 1)
    print(f"infer: {len(ids)} frames -> {args.out} ({ms:.0f} ms/frame decode)")
    return 0


def _decode_all(ds: Dataset, ids: list[str], chooser: DecoderChooser | None, decoder: object,
                gates: GateConfig, dest: Path, args: argparse.Namespace) -> float:
    """Decode and write every frame into ``dest``; seconds spent decoding."""
    t_decode = 0.0
    for sample_id in tqdm(ids, desc=f"infer {args.method}", unit="frame"):
        try:
            slices = ds.read_slices(sample_id)
            ambient = ds.read_ambient(sample_id)
        except DatasetError as exc:
            raise CommandError(f"{exc}; nothing written") from exc
        t0 = time.perf_counter()
        try:
            depth, extra = _decode(chooser, decoder, slices, ambient, gates)
        except (RuntimeError, ValueError) as exc:  # onnxruntime failing, non-finite network output
            raise CommandError(f"{sample_id}: {exc}; nothing written") from exc
        t_decode += time.perf_counter() - t0
        if args.min_confidence is not None and "confidence" in extra:
            depth = np.where(extra["confidence"] >= args.min_confidence, depth, np.float32(0.0))
        save_depth(dest / f"{sample_id}.npz", depth, **extra)
        if not args.no_png:
            write_png(dest / f"{sample_id}.png", colorize_depth(depth, 3.0, 80.0))
            if "confidence" in extra:
                write_png(dest / f"{sample_id}_confidence.png", confidence_picture(extra["confidence"]))
    return t_decode
