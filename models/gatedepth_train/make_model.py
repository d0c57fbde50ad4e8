"""`make model`: simulate -> train (the real-time network by default; ``--variants paper,realtime``
for both; stages 1-2, then 3 where the schedule has steps for it) -> export -> INT8 -> evaluate
(simulated test split, HIL drive, real frames with lidar) -> model cards in models/quantized/.
Every step is skipped when its output exists (resumable).

Variants train side by side (one process each). The default schedule is the short CPU schedule
the shipped real-time model was trained with (~1 h 40 min, one thread); ``--schedule full`` is
the one to run on GPUs (paper-like iteration counts at full width and larger crops).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from gatedepth import MODELS_DIR, REPO_ROOT
from gatedepth.dataset import read_simulation_meta
from gatedepth_sim.fingerprint import simulator_fingerprint

# Per variant: architecture, width, crop, batch, the steps of stages 1, 2, 3, and wall-clock caps.
SCHEDULES: dict[str, dict[str, dict]] = {
    "short": {
        # Wall-clock caps (minutes for stages 1+2, stage 3); the steps actually done are in each run's
        # results.json and the model card. Full-height crops (720 rows): pixels without laser signal
        # (below the beam cut-off, beyond the last gate) are decided by image position, which a
        # network only learns when its crop borders are the image's borders. One torch thread per
        # model, both models at once on the 2 cores.
        "paper": {"arch": "paper", "width": 32, "crop": (720, 192), "batch": 2, "steps": (800, 500, 120),
                  "minutes": (95.0, 5.0), "lr": 4e-4, "disc_width": 16,
                  "p_drop_ambient": 0.5},
        # Stage 3 (self-supervised re-rendering on real frames) made both networks worse on the
        # real frames and the simulated split, so the short schedule skips it (steps 0).
        "realtime": {"arch": "realtime", "width": 24, "crop": (720, 384), "batch": 4,
                     "steps": (2400, 1300, 0), "minutes": (115.0, 0.0), "lr": 4e-4, "disc_width": 16,
                     "p_drop_ambient": 0.5},
    },
    "full": {
        "paper": {"arch": "paper", "width": 32, "crop": (720, 640), "batch": 8,
                  "steps": (60000, 40000, 10000), "minutes": (0.0, 0.0), "lr": 1e-4, "disc_width": 64},
        "realtime": {"arch": "realtime", "width": 24, "crop": (720, 640), "batch": 16,
                     "steps": (60000, 40000, 10000), "minutes": (0.0, 0.0), "lr": 1e-4, "disc_width": 64},
    },
}
# Unlabelled real night frame for stage 3 (the repository's copy of the public Gated2Gated example).
REAL_EXAMPLE = REPO_ROOT / "tests" / "data" / "real" / "gated2gated_example"
# Real day frame with projected lidar (the public Gated2Depth example): validation only.
REAL_LIDAR = REPO_ROOT / "tests" / "data" / "real" / "gated2depth_example_day"


def sh(cmd: list[str], log: Path | None = None) -> None:
    """Run ``cmd``; with ``log``, its output (tqdm progress included) goes there instead."""
    print("+", " ".join(cmd) + (f"  > {log}" if log else ""), flush=True)
    if log is None:
        subprocess.run(cmd, check=True)
        return
    with open(log, "a") as f:
        subprocess.run(cmd, check=True, stdout=f, stderr=subprocess.STDOUT)


def train_cmd(opts: argparse.Namespace, variant: dict, run_dir: Path, stages: str, init: Path | None,
              data: Path) -> list[str]:
    steps = variant["steps"]
    launcher = [sys.executable, "-m", "gatedepth_train.train"]
    if opts.nproc > 1:
        launcher = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={opts.nproc}",
                    "-m", "gatedepth_train.train"]
    cmd = [*launcher, "--data_path", str(data), "--run_dir", str(run_dir), "--arch", variant["arch"],
           "--width", str(variant["width"]), "--stages", stages, "--steps1", str(steps[0]),
           "--steps2", str(steps[1]), "--steps3", str(steps[2]), "--crop_h", str(variant["crop"][0]),
           "--crop_w", str(variant["crop"][1]), "--batch_size", str(variant["batch"]),
           "--seed", str(opts.seed), "--threads", str(opts.threads), "--real_path", str(opts.real)]
    minutes = variant["minutes"][0 if stages != "3" else 1]
    if stages != "3" and opts.minutes is not None:
        minutes = opts.minutes
    cmd += ["--max_minutes", str(minutes), "--lr", str(variant["lr"]),
            "--disc_width", str(variant["disc_width"])]
    if "p_drop_ambient" in variant:  # share of frames without the ambient exposure (dataset layout)
        cmd += ["--p_drop_ambient", str(variant["p_drop_ambient"])]
    return cmd + (["--init", str(init)] if init is not None else [])


def dataset_fingerprint(data: Path) -> str | None:
    """The simulator fingerprint recorded in ``data``; None if there is no dataset, "" if unrecorded."""
    meta = read_simulation_meta(data)
    return None if meta is None else str(meta.get("simulator", ""))


def train_variant(opts: argparse.Namespace, name: str, work: Path, data: Path) -> None:
    """Stages 1+2, then stage 3 from their generator; a finished run is skipped (resumable)."""
    v = SCHEDULES[opts.schedule][name]
    base, s3 = work / "runs" / name, work / "runs" / f"{name}_stage3"
    if not (base / "generator.pt").exists():
        sh(train_cmd(opts, v, base, "1,2", None, data), log=work / f"train_{name}.log")
    if v["steps"][2] > 0 and not (s3 / "generator.pt").exists():
        sh(train_cmd(opts, v, s3, "3", base / "generator.pt", data), log=work / f"train_{name}_stage3.log")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="example: PYTHONPATH=models python -m gatedepth_train.make_model "
                                       "--work .cache/model")
    p.add_argument("--work", type=Path, default=REPO_ROOT / ".cache" / "model", help="work folder")
    p.add_argument("--schedule", choices=sorted(SCHEDULES), default="short")
    p.add_argument("--variants", default="realtime",
                   help="shipped variants to train/ship (paper,realtime: both; the paper U-Net needs a GPU)")
    p.add_argument("--sim_frames", type=int, default=400)
    p.add_argument("--sim_seed", type=int, default=1)
    p.add_argument("--sim_seq_len", type=int, default=5,
                   help="frames per simulated drive (shorter: more drives, more camera mounts)")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads per process; 1 on a shared box (2 threads spin-waited 7x slower here)")
    p.add_argument("--nproc", type=int, default=1, help="processes per node (torchrun DDP) for training")
    p.add_argument("--real", type=Path, default=REAL_EXAMPLE, help="unlabelled real frames for stage 3")
    p.add_argument("--real_lidar", type=Path, default=REAL_LIDAR,
                   help="real frames with projected lidar, scored in the model cards (never trained on)")
    p.add_argument("--out", type=Path, default=MODELS_DIR, help="where the INT8 models and cards go")
    p.add_argument("--docs", type=Path, default=REPO_ROOT / "runtime" / "docs", help="README pictures")
    p.add_argument("--minutes", type=float, default=None,
                   help="wall-clock cap of stages 1+2 in minutes, shared by the stages in proportion "
                        "to their steps (default: the schedule's; the steps done go into the card)")
    p.add_argument("--eval_frames", type=int, default=20, help="frames per test split to evaluate (20: all)")
    p.add_argument("--steps", choices=["all", "train", "ship", "rescore"], default="all",
                   help="train: only simulate+train; ship: only export/quantise/evaluate/cards; rescore: "
                        "score the shipped --variants on the real frames with lidar, into their cards")
    opts = p.parse_args(argv)
    work = opts.work
    work.mkdir(parents=True, exist_ok=True)
    data = work / "sim"
    variants = [v for v in opts.variants.split(",") if v]
    if opts.steps in ("all", "train"):
        recorded, current = dataset_fingerprint(data), simulator_fingerprint()
        if recorded is not None and recorded != current:
            # Rendered by another simulator version: training on it teaches yesterday's camera.
            # Runs trained on it go too: a finished run would otherwise be skipped and shipped.
            print(f"{data}: rendered by simulator {recorded}, now {current}: re-rendering, retraining")
            shutil.rmtree(data)
            for stale in ("runs", "export"):
                shutil.rmtree(work / stale, ignore_errors=True)
        if read_simulation_meta(data) is None:
            sh([sys.executable, "-m", "gatedepth_sim", "simulate", "--out", str(data), "--frames",
                str(opts.sim_frames), "--seed", str(opts.sim_seed), "--seq-len", str(opts.sim_seq_len),
                "--workers", str(os.cpu_count() or 1)])
        # Variants train side by side, one process each with ``--threads`` torch threads, as many at
        # once as the cores allow (the shipped models: both at once, one thread each, on 2 cores).
        parallel = max(1, min(len(variants), (os.cpu_count() or 1) // max(1, opts.threads * opts.nproc)))
        with ThreadPoolExecutor(max_workers=parallel) as pool:
            for fut in [pool.submit(train_variant, opts, name, work, data) for name in variants]:
                fut.result()
    if opts.steps == "rescore":
        from .ship import rescore_shipped

        rescore_shipped(variants, opts)
        return 0
    if opts.steps in ("all", "ship"):
        from .ship import ship

        ship(work, data, variants, opts, SCHEDULES[opts.schedule])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
