"""`gatedepth-sim simulate`: render simulated drives as a Gated2Depth-layout dataset.

Frames come in sequences (one drive each, consecutive frames dt apart); sequences, not frames,
are split into train/val/test per day/night condition so that the test set is held out.
Each sample is first written to DIR/.partial/<sequence>/ and then moved into place with gated0 last, so
readers (which list ids from gated0_10bit) never see a half-written sample.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from gatedepth.cli import CommandError
from gatedepth.dataset import (
    AMBIENT_DIR,
    DENSE_DIR,
    LIDAR_DIR,
    SIMULATION_META,
    SLICE_DIRS,
    SPLIT_NAMES,
    DatasetWriter,
)
from gatedepth.gates import GateConfig, default_gates
from tqdm import tqdm

from gatedepth_sim.fingerprint import simulator_fingerprint

PARTIAL_DIR = ".partial"
ORDER = (AMBIENT_DIR, DENSE_DIR, LIDAR_DIR, SLICE_DIRS[2], SLICE_DIRS[1], SLICE_DIRS[0])
# A full-size frame is ~3 MB on disk (four 10-bit PNGs, dense depth, lidar) and ~0.3 s of CPU:
# a million frames is 3 TB and a CPU-day per core, far past any dataset this tool is meant for.
MAX_FRAMES = 1_000_000
MAX_DT_S = 10.0  # frames further apart than this are separate drives, not a sequence


def register(parser: argparse.ArgumentParser) -> None:
    parser.epilog = "example: gatedepth-sim simulate --out /tmp/sim --frames 40 --seed 1 --size 640x360"
    parser.add_argument("--out", required=True, type=Path, help="dataset folder to write")
    parser.add_argument("--frames", required=True, type=int, help="number of frames")
    parser.add_argument("--seed", type=int, default=0, help="seed: same seed, same dataset")
    parser.add_argument("--night-ratio", type=float, default=0.5, help="share of night sequences")
    parser.add_argument("--fog-prob", type=float, default=0.0, help="probability that a sequence is foggy")
    parser.add_argument("--size", default="1280x720", help="image size WxH (same rays as the real camera)")
    parser.add_argument("--seq-len", type=int, default=10, help="frames per sequence (one drive)")
    parser.add_argument("--dt", type=float, default=0.1, help="seconds between consecutive frames")
    parser.add_argument("--val-frac", type=float, default=0.1, help="share of sequences for val")
    parser.add_argument("--test-frac", type=float, default=0.1, help="share of sequences for test")
    parser.add_argument("--gates", type=Path, help="gate configuration JSON (GateConfig.to_dict); "
                        "default: the calibration's gates")
    parser.add_argument("--no-randomize", action="store_true", help="no domain randomisation")
    parser.add_argument("--exact-noise", action="store_true", help="true Poisson draws (slower)")
    parser.add_argument("--workers", type=int, default=1, help="processes (sequences render in parallel)")


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CommandError(f"--size {text!r}: expected WxH, e.g. 640x360") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise CommandError(f"--size {text!r}: width and height must be within 16..4096")
    return w, h


def plan_sequences(frames: int, seed: int, seq_len: int, night_ratio: float, fog_prob: float,
                   val_frac: float, test_frac: float) -> list[dict]:
    """Sequence table: drive seed, condition, fog, start time, frame count and split."""
    n_seq = math.ceil(frames / seq_len)
    rng = np.random.default_rng([seed, 99])
    n_night = round(n_seq * night_ratio)
    night = np.zeros(n_seq, bool)
    night[rng.permutation(n_seq)[:n_night]] = True
    seqs = []
    left = frames
    for q in range(n_seq):
        n = min(seq_len, left)
        left -= n
        foggy = rng.random() < fog_prob
        seqs.append({
            "sequence": q, "drive_seed": int(rng.integers(1 << 31)), "night": bool(night[q]),
            "fog": float(rng.uniform(0.01, 0.05)) if foggy else 0.0,
            "speed_mps": float(rng.uniform(5.0, 15.0)), "t0": float(rng.uniform(0.0, 60.0)), "frames": n,
        })
    for cond in (False, True):
        qs = [s for s in seqs if s["night"] == cond]
        order = rng.permutation(len(qs))
        n = len(qs)
        n_test, n_val = round(n * test_frac), round(n * val_frac)
        # Small runs: still hold out a test sequence (n >= 2) and a val sequence (n >= 3),
        # but always keep at least one training sequence.
        n_test = max(n_test, 1 if test_frac > 0 and n >= 2 else 0)
        n_val = max(n_val, 1 if val_frac > 0 and n >= 3 else 0)
        while n > 0 and n - n_test - n_val < 1:
            if n_val > 0:
                n_val -= 1
            else:
                n_test -= 1
        for rank, i in enumerate(order):
            qs[i]["split"] = "test" if rank < n_test else "val" if rank < n_test + n_val else "train"
    return seqs


def _move_sample(partial: Path, root: Path, sample_id: str) -> None:
    for folder in ORDER:
        name = f"{sample_id}.npz" if folder in (DENSE_DIR, LIDAR_DIR) else f"{sample_id}.png"
        src = partial / folder / name
        (root / folder).mkdir(parents=True, exist_ok=True)
        os.replace(src, root / folder / name)


def render_sequence(sq: dict, seed: int, size: tuple[int, int], dt: float, gates: GateConfig,
                    randomize: bool, exact_noise: bool, root: Path,
                    progress: Callable[[], None] | None = None) -> list[str]:
    """Render one sequence (one drive) into ``root``; returns its sample ids in order."""
    from gatedepth_sim import Drive, render_frame_set
    from gatedepth_sim.lidar import scan

    partial = root / PARTIAL_DIR / f"{sq['sequence']:04d}"  # own staging: workers never collide
    staging = DatasetWriter(partial)
    drive = Drive(sq["drive_seed"], night=sq["night"], fog=sq["fog"], speed_mps=sq["speed_mps"],
                  size=size, randomize=randomize)
    ids = []
    for k in range(sq["frames"]):
        sample_id = f"sim{seed:04d}_{sq['sequence']:04d}_{k:05d}"
        scene = drive.scene_at(sq["t0"] + k * dt)
        rng = np.random.default_rng([seed, sq["sequence"], k])
        frames = render_frame_set(scene, gates, rng, exact_noise=exact_noise)
        lidar = scan(scene, rng)
        staging.write_sample(sample_id, frames, scene.depth, lidar)
        _move_sample(partial, root, sample_id)
        ids.append(sample_id)
        if progress is not None:
            progress()
    return ids


def _render_job(job: tuple) -> tuple[dict, list[str]]:
    return job[0], render_sequence(*job)


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.frames <= MAX_FRAMES:
        raise CommandError(f"--frames {args.frames}: must be within 1..{MAX_FRAMES} "
                           "(~3 MB and ~0.3 CPU-seconds per full-size frame)")
    if not (math.isfinite(args.dt) and 0.0 < args.dt <= MAX_DT_S):
        raise CommandError(f"--dt {args.dt}: seconds between frames must be > 0 and <= {MAX_DT_S:g}")
    if args.seq_len < 1:
        raise CommandError(f"--seq-len {args.seq_len}: must be >= 1")
    if args.workers < 1:
        raise CommandError(f"--workers {args.workers}: must be >= 1")
    for name in ("night_ratio", "fog_prob", "val_frac", "test_frac"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            raise CommandError(f"--{name.replace('_', '-')} {v}: must be within 0..1")
    if args.val_frac + args.test_frac > 1.0:
        raise CommandError("--val-frac + --test-frac must not exceed 1")
    size = parse_size(args.size)
    gates = default_gates()
    if args.gates is not None:
        try:
            gates = GateConfig.from_dict(json.loads(Path(args.gates).read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CommandError(f"{args.gates}: not a gate configuration ({exc})") from exc

    root: Path = args.out
    if root.exists() and not root.is_dir():
        raise CommandError(f"--out {root}: exists and is not a folder")
    root.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(root / PARTIAL_DIR, ignore_errors=True)  # leftovers of an interrupted run
    seqs = plan_sequences(args.frames, args.seed, args.seq_len, args.night_ratio, args.fog_prob,
                          args.val_frac, args.test_frac)
    jobs = [(sq, args.seed, size, args.dt, gates, not args.no_randomize, args.exact_noise, root)
            for sq in seqs]
    splits: dict[str, list[str]] = {name: [] for name in SPLIT_NAMES}
    done: dict[int, list[str]] = {}
    with tqdm(total=args.frames, desc="simulate", unit="frame") as bar:
        if args.workers == 1:
            for job in jobs:
                done[job[0]["sequence"]] = render_sequence(*job, progress=lambda: bar.update(1))
        else:
            # Sequences are independent and seeded on their own: any worker count, same dataset.
            with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
                for sq, ids in pool.imap_unordered(_render_job, jobs):
                    done[sq["sequence"]] = ids
                    bar.update(len(ids))
    for sq in seqs:
        splits[f"{sq['split']}_{'night' if sq['night'] else 'day'}"] += done[sq["sequence"]]
    DatasetWriter(root).write_splits(splits)
    meta = {"simulator": simulator_fingerprint(), "seed": args.seed, "frames": args.frames,
            "size": list(size), "dt": args.dt, "gates": gates.to_dict(), "randomize": not args.no_randomize,
            "sequences": seqs}
    (root / SIMULATION_META).write_text(json.dumps(meta, indent=1, default=str))
    shutil.rmtree(root / PARTIAL_DIR, ignore_errors=True)
    counts = ", ".join(f"{k} {len(v)}" for k, v in splits.items())
    print(f"simulate: wrote {args.frames} frames in {len(seqs)} sequences to {root} ({counts})")
    return 0
