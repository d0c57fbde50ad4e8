"""Every training knob, with help text (monodepth2 style). ``python -m gatedepth_train.train --help``."""

from __future__ import annotations

import argparse
from pathlib import Path

from .datasets.gated_dataset import AMBIENT_GAIN_RANGE


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gatedepth_train.train",
        description="Train the Gated2Depth generator: stage 1 dense simulated depth (G+D), stage 2 sparse "
                    "lidar-like depth (D frozen), stage 3 self-supervised re-rendering on unlabelled frames.",
        epilog="example: PYTHONPATH=models python -m gatedepth_train.train --data_path out/sim "
               "--run_dir runs/paper --arch paper --stages 1,2 --steps1 2000 --steps2 2000",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    g = p.add_argument_group("data")
    g.add_argument("--data_path", type=Path, required=True,
                   help="simulated dataset root (Gated2Depth layout, from `gatedepth-sim simulate`)")
    g.add_argument("--real_path", type=Path, default=None,
                   help="unlabelled gated frames (Gated2Depth layout, no depth) for stage 3")
    g.add_argument("--train_split", default="train_day,train_night",
                   help="split names for training (comma-separated)")
    g.add_argument("--val_split", default="val_day,val_night", help="split names for validation")
    g.add_argument("--crop_h", type=int, default=256, help="training crop height (full-resolution pixels)")
    g.add_argument("--crop_w", type=int, default=512, help="training crop width")
    g.add_argument("--p_drop_ambient", type=float, default=0.3,
                   help="probability of ignoring the ambient exposure (subtract the dark level only)")
    g.add_argument("--no_cache", action="store_true",
                   help="decode frames from disk every time (default: keep decoded frames in memory)")
    g.add_argument("--gain_jitter", type=float, default=0.15, help="relative signal gain jitter (uniform +-)")
    g.add_argument("--p_dim_laser", type=float, default=0.0,
                   help="probability of weakening a frame's laser return by a smooth random field (0-1 "
                        "kept; frames with an ambient exposure), so that unlit regions occur at any range")
    g.add_argument("--p_ambient_gain", type=float, default=0.0,
                   help="probability of scaling each slice's ambient light by its own gain, drawn from "
                        "--ambient_gain_range (frames with an ambient exposure): real slices collect "
                        "ambient light unequally")
    g.add_argument("--ambient_gain_range", type=float, nargs=2, default=list(AMBIENT_GAIN_RANGE),
                   metavar=("LO", "HI"),
                   help="range the per-slice ambient gains of --p_ambient_gain are drawn from")
    g.add_argument("--workers", type=int, default=0,
                   help="data-loader worker processes (0: crops are cut in the training process); with "
                        "the frame cache, frames are decoded once before the workers start and shared")
    g = p.add_argument_group("network")
    g.add_argument("--arch", choices=["paper", "realtime"], default="paper",
                   help="paper: U-Net 32-64-128-256-512 (at width 32); realtime: our embedded variant")
    g.add_argument("--width", type=int, default=32, help="base channel width (paper: 32; realtime: 16)")
    g.add_argument("--disc_width", type=int, default=64,
                   help="PatchGAN base width (paper: 64; the short CPU schedule narrows it: the GAN term has "
                        "weight 1e-3 but a full-width D costs more than the real-time generator)")
    g = p.add_argument_group("optimisation")
    g.add_argument("--stages", default="1,2", help="comma-separated stages to run, in order (1, 2, 3)")
    g.add_argument("--steps1", type=int, default=20000, help="iterations of stage 1 (dense, G+D)")
    g.add_argument("--steps2", type=int, default=20000, help="iterations of stage 2 (sparse, D frozen)")
    g.add_argument("--steps3", type=int, default=5000, help="iterations of stage 3 (self-supervised)")
    g.add_argument("--batch_size", type=int, default=4, help="per-process batch size")
    g.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (paper: 1e-4)")
    g.add_argument("--lr_decay", choices=["none", "cosine"], default="none",
                   help="cosine: each stage's rate falls from --lr to 0 along the stage's progress, the "
                        "larger of its share of steps done and of its time budget used, so that a stage "
                        "the wall-clock cap ends still ends at a low rate")
    g.add_argument("--lambda_tv", type=float, default=1e-4, help="weight of the gradient-weighted TV")
    g.add_argument("--lambda_gan", type=float, default=1e-3, help="weight of the LSGAN generator term")
    g.add_argument("--tv_vertical", type=float, default=1.0, help="TV weight of vertical gradients")
    g.add_argument("--tv_horizontal", type=float, default=0.5, help="TV weight of horizontal gradients")
    g.add_argument("--lambda_render", type=float, default=1.0, help="stage 3: re-rendering L1 weight")
    g.add_argument("--lambda_sup3", type=float, default=1.0,
                   help="stage 3: weight of the sparse supervised loss on simulated frames kept alongside")
    g.add_argument("--albedo_scale", type=float, default=2.0,
                   help="stage 3: sensor scale between albedo and profile DN (the camera model's 2x)")
    g = p.add_argument_group("run")
    g.add_argument("--run_dir", type=Path, required=True, help="config, metrics, checkpoints go here")
    g.add_argument("--init", type=Path, default=None, help="start from this generator.pt (e.g. for stage 3)")
    g.add_argument("--seed", type=int, default=0, help="seed of torch, numpy and the data order")
    g.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    g.add_argument("--log_every", type=int, default=20, help="write a metrics line every N steps")
    g.add_argument("--ckpt_every", type=int, default=100, help="checkpoint every N steps")
    g.add_argument("--val_frames", type=int, default=4, help="validation frames scored after each stage")
    g.add_argument("--max_minutes", type=float, default=0.0,
                   help="wall-clock cap for this run (0: none), shared by its stages in proportion to their "
                        "steps; a stage that hits its share ends early and records the steps it did")
    g.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint in run_dir")
    g.add_argument("--device", default="auto", help="auto | cpu | cuda")
    return p


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    opts = build_parser().parse_args(argv)
    opts.stage_list = [int(s) for s in str(opts.stages).split(",") if s.strip()]
    if not opts.stage_list or any(s not in (1, 2, 3) for s in opts.stage_list):
        raise SystemExit(f"--stages must list 1, 2 and/or 3, got {opts.stages!r}")
    if 3 in opts.stage_list and opts.real_path is None:
        raise SystemExit("stage 3 needs --real_path (unlabelled gated frames)")
    return opts
