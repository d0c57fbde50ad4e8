"""``gatedepth infer``: decode depth for samples of a Gated2Depth-layout dataset.

Writes ``OUT/<id>.npz`` (``arr_0``: float32 depth in metres at full size, 0 = no estimate),
``OUT/<id>.png`` (colourised 3-80 m) and ``OUT/meta.json`` (method, gates, timing).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gatedepth.cli import CommandError
from gatedepth.dataset import Dataset, DatasetError, select_ids
from gatedepth.decoders import DECODERS, DecoderChooser, DecoderUnavailable, get_decoder
from gatedepth.gates import GateConfig, default_gates
from gatedepth.visualize import colorize_depth, write_png

# Optional, in the dataset root: the GateConfig the frames were taken with (``gates`` key or the
# config itself); ``gatedepth simulate`` records it in simulation.json.
GATES_FILES = ("gates.json", "simulation.json")


def register(parser: argparse.ArgumentParser) -> None:
    parser.epilog = ("example: gatedepth infer ../shared/data/real/gated2gated_example "
                     "--ids 2019-01-09_08-27-29_00200 --method lsq --out out/lsq")
    parser.add_argument("root", type=Path, help="dataset root (Gated2Depth layout)")
    sel = parser.add_mutually_exclusive_group()
    sel.add_argument("--split", action="append", help="split file or name (e.g. test_night); repeatable")
    sel.add_argument("--ids", nargs="+", help="sample ids")
    parser.add_argument("--method", default="lsq", help=f"decoder: {', '.join(DECODERS)} (default lsq)")
    parser.add_argument("--model", type=Path, default=None, help="ONNX model for --method model")
    parser.add_argument("--gates", type=Path, default=None,
                        help="gate config JSON (default: ROOT/gates.json or ROOT/simulation.json, "
                        "else the shipped calibration's gates)")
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


def save_depth(path: Path, depth: np.ndarray) -> None:
    bio = io.BytesIO()
    np.savez_compressed(bio, arr_0=depth.astype(np.float32))
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(bio.getvalue())
    os.replace(tmp, path)


def run(args: argparse.Namespace) -> int:
    try:
        ds = Dataset(args.root)
        groups = select_ids(ds, args.split, args.ids)
    except DatasetError as exc:
        raise CommandError(str(exc)) from exc
    gates = load_gates(args.root, args.gates)
    kw = {"model_path": args.model} if args.method == "model" else {}
    if args.model is not None and args.method != "model":
        raise CommandError("--model is only used with --method model")
    try:
        decoder = get_decoder(args.method, **kw)
    except (DecoderUnavailable, OSError, ValueError, RuntimeError) as exc:  # e.g. model file missing
        raise CommandError(f"--method {args.method}: {exc}") from exc
    if args.method == "model":  # frames with other gate settings: least squares, with a warning
        decoder = DecoderChooser(decoder)
    ids = list(dict.fromkeys(i for _, g in groups for i in g))
    args.out.mkdir(parents=True, exist_ok=True)
    t_decode = 0.0
    for sample_id in tqdm(ids, desc=f"infer {args.method}", unit="frame"):
        try:
            slices = ds.read_slices(sample_id)
            ambient = ds.read_ambient(sample_id)
        except DatasetError as exc:
            raise CommandError(str(exc)) from exc
        t0 = time.perf_counter()
        try:
            depth, valid = decoder.decode(slices, ambient, gates)
        except RuntimeError as exc:  # e.g. onnxruntime failing on this input
            raise CommandError(f"{sample_id}: {exc}") from exc
        t_decode += time.perf_counter() - t0
        depth = np.where(valid, depth, 0.0).astype(np.float32)
        save_depth(args.out / f"{sample_id}.npz", depth)
        if not args.no_png:
            write_png(args.out / f"{sample_id}.png", colorize_depth(depth, 3.0, 80.0))
    meta = {"method": args.method, "model": str(args.model) if args.model else None,
            "dataset": str(args.root), "gates": gates.to_dict(), "frames": len(ids),
            "decode_seconds_per_frame": t_decode / max(len(ids), 1)}
    (args.out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    ms = 1e3 * t_decode / max(len(ids), 1)
    print(f"infer: {len(ids)} frames -> {args.out} ({ms:.0f} ms/frame decode)")
    return 0
