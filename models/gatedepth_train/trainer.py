"""The training loop: stages 1-3, DDP (gloo on CPU, nccl on GPU), resumable checkpoints."""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler
from tqdm import tqdm

from . import layers
from .datasets import GatedDataset
from .networks import AuxHead, PatchDiscriminator, build_generator
from .networks.generator import MAX_DEPTH_M
from .render import ProfileRenderer


def cosine_lr(lr: float, step_share: float, time_share: float) -> float:
    """The cosine-decayed rate at a stage's progress: the larger of its shares of steps and time."""
    progress = min(1.0, max(step_share, time_share))
    return lr * 0.5 * (1.0 + math.cos(math.pi * progress))


class GenWithAux(nn.Module):
    """Generator plus the stage-3 albedo/ambient head, trained as one module (one DDP wrapper)."""

    def __init__(self, arch: str, width: int) -> None:
        super().__init__()
        self.gen = build_generator(arch, width)
        self.aux = AuxHead(self.gen.feat_ch)

    def forward(self, x: torch.Tensor, with_aux: bool = False) -> tuple[list[torch.Tensor], tuple | None]:
        depths, feats = self.gen(x)
        return depths, (self.aux(feats, x) if with_aux else None)


def _bound_profiles() -> tuple[object, tuple[float, ...]]:
    """The calibrated profiles of the default gates the model is bound to, and the sensor's dark
    levels (slices 0..2, ambient) that preprocessing subtracts."""
    from gatedepth.gates import default_gates
    from gatedepth.measurement import default_sensor
    from gatedepth.profiles import profiles_for

    return profiles_for(default_gates()), tuple(default_sensor().dark_levels)


def reseed_worker(worker_id: int) -> None:
    """Each data-loader worker draws its own crops: the forked dataset's numpy generator would
    otherwise repeat the same augmentations in every worker."""
    info = torch.utils.data.get_worker_info()
    if info is not None:
        info.dataset.rng = np.random.default_rng(info.seed)


def cycle(loader: DataLoader, sampler: DistributedSampler | None) -> Iterator[dict[str, torch.Tensor]]:
    epoch = 0
    while True:
        if sampler is not None:
            sampler.set_epoch(epoch)
        yield from loader
        epoch += 1


class Trainer:
    def __init__(self, opts: argparse.Namespace) -> None:
        self.opts = opts
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        use_cuda = opts.device == "cuda" or (opts.device == "auto" and torch.cuda.is_available())
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group(backend="nccl" if use_cuda else "gloo")
        if use_cuda:
            local = int(os.environ.get("LOCAL_RANK", "0"))
            torch.cuda.set_device(local)
            self.device = torch.device("cuda", local)
        else:
            self.device = torch.device("cpu")
        if opts.threads:
            torch.set_num_threads(opts.threads)
        torch.manual_seed(opts.seed + self.rank)
        np.random.seed(opts.seed + self.rank)
        if use_cuda:
            # Fixed crop shapes: let cuDNN pick its fastest kernels; a GPU run is timed, not replayed.
            torch.backends.cudnn.benchmark = True
            torch.set_float32_matmul_precision("high")
        else:
            torch.use_deterministic_algorithms(True, warn_only=True)

        self.profiles, self.dark_levels = _bound_profiles()
        self.model = GenWithAux(opts.arch, opts.width).to(self.device)
        if opts.init is not None:
            self.model.gen.load_state_dict(torch.load(opts.init, map_location="cpu")["state_dict"])
        self.disc = PatchDiscriminator(base=opts.disc_width).to(self.device)
        self.renderer = ProfileRenderer(self.profiles).to(self.device)
        self.opt_g = torch.optim.Adam(self.model.parameters(), lr=opts.lr)
        self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=opts.lr)
        self.model_ddp: nn.Module = self.model
        self.disc_ddp: nn.Module = self.disc
        if self.world > 1:
            ids = [self.device.index] if use_cuda else None
            self.model_ddp = DistributedDataParallel(self.model, device_ids=ids, find_unused_parameters=True)
            self.disc_ddp = DistributedDataParallel(self.disc, device_ids=ids)

        self.run_dir = Path(opts.run_dir)
        self.ckpt_path = self.run_dir / "checkpoints" / "last.pt"
        self.stage_idx, self.step = 0, 0
        self.stage_results: dict[str, dict] = {}
        if self.rank == 0:
            (self.run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
            cfg = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(opts).items()}
            cfg.update(world_size=self.world, device=str(self.device), torch=torch.__version__,
                       gpu=torch.cuda.get_device_name(self.device) if use_cuda else None,
                       calibration_id=self.profiles.calibration_id, dark_levels=list(self.dark_levels))
            (self.run_dir / "config.json").write_text(json.dumps(cfg, indent=2))
        if self.ckpt_path.exists() and not opts.fresh:
            self.load_checkpoint()

    # ---------------------------------------------------------------- data
    def loader(self, root: Path, split: str | None, target: str,
               salt: int) -> Iterator[dict[str, torch.Tensor]]:
        o = self.opts
        ds = GatedDataset(root, split, target, self.dark_levels, crop=(o.crop_h, o.crop_w), augment=True,
                          seed=o.seed * 1000 + salt * 100 + self.rank + self.step,
                          p_drop_ambient=o.p_drop_ambient, gain_jitter=o.gain_jitter,
                          cache_frames=not o.no_cache, p_dim_laser=o.p_dim_laser,
                          p_ambient_gain=o.p_ambient_gain, ambient_gain_range=tuple(o.ambient_gain_range))
        sampler = DistributedSampler(ds, seed=o.seed + salt) if self.world > 1 else None
        gen = torch.Generator().manual_seed(o.seed + salt + self.step)
        sampler_ = sampler or RandomSampler(ds, replacement=True, num_samples=10**7, generator=gen)
        workers = {}
        if o.workers > 0:
            if ds.cache_frames:
                ds.preload(threads=o.workers)  # before the fork: the workers share the decoded pages
            workers = {"num_workers": o.workers, "persistent_workers": True, "worker_init_fn": reseed_worker,
                       "multiprocessing_context": "fork", "generator": gen,
                       "pin_memory": self.device.type == "cuda"}
        dl = DataLoader(ds, batch_size=o.batch_size, drop_last=len(ds) >= o.batch_size, sampler=sampler_,
                        **workers)
        return cycle(dl, sampler)

    # ---------------------------------------------------------------- losses
    def supervised(self, batch: dict[str, torch.Tensor], train_d: bool) -> dict[str, torch.Tensor]:
        """Stages 1/2: multi-scale masked L1 + TV + LSGAN (D updated in stage 1 only)."""
        o = self.opts
        x, depth, mask = batch["x"], batch["depth"], batch["mask"]
        preds, _ = self.model_ddp(x)
        l1 = layers.multiscale_l1(preds, depth, mask)
        tv = layers.gradient_weighted_tv(preds[0], x, o.tv_vertical, o.tv_horizontal)
        disc = self.disc_ddp if train_d else self.disc
        gan = layers.lsgan_g_loss(disc(x, preds[0]))
        out = {"l1": l1, "tv": tv, "gan_g": gan, "loss_g": l1 + o.lambda_tv * tv + o.lambda_gan * gan,
               "fake": preds[0].detach()}
        return out

    def self_supervised(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Stage 3: re-render the slices from (depth, albedo, ambient) and compare to the input."""
        o = self.opts
        x = batch["x"]
        preds, (albedo, ambient) = self.model_ddp(x, with_aux=True)
        depth = preds[0].clamp(0.0, 1.0)
        rendered = self.renderer(depth, albedo * o.albedo_scale, ambient)
        render = layers.rerender_l1(rendered, x, batch["render_ok"])
        tv = layers.gradient_weighted_tv(preds[0], x, o.tv_vertical, o.tv_horizontal)
        return {"render": render, "tv_real": tv, "loss_r": o.lambda_render * render + o.lambda_tv * tv}

    # ---------------------------------------------------------------- loop
    def train(self) -> dict[str, dict]:
        o = self.opts
        steps = {1: o.steps1, 2: o.steps2, 3: o.steps3}
        total = sum(steps[s] for s in o.stage_list) or 1
        while self.stage_idx < len(o.stage_list):
            stage = o.stage_list[self.stage_idx]
            budget_s = o.max_minutes * 60.0 * steps[stage] / total if o.max_minutes > 0 else float("inf")
            done = self.run_stage(stage, steps[stage], budget_s)
            if self.rank == 0:
                self.stage_results[str(stage)] = {"steps_done": done, "steps_planned": steps[stage],
                                                  **self.validate()}
                self.write_metrics({"stage": stage, "event": "stage_done", **self.stage_results[str(stage)]})
            self.stage_idx += 1
            self.step = 0
            self.save_checkpoint()
        if self.rank == 0:
            self.save_generator(self.run_dir / "generator.pt")
            (self.run_dir / "results.json").write_text(json.dumps(self.stage_results, indent=2))
        return self.stage_results

    def batches(self, stage: int) -> tuple[Iterator, Iterator | None]:
        o = self.opts
        target = "dense" if stage == 1 else "sparse"
        sim = self.loader(o.data_path, o.train_split, target, salt=stage)
        real = self.loader(o.real_path, None, "none", salt=10 + stage) if stage == 3 else None
        return sim, real

    def run_stage(self, stage: int, n_steps: int, budget_s: float = float("inf")) -> int:
        """Train ``stage`` up to ``n_steps`` (or until ``budget_s`` wall seconds); returns steps done."""
        o = self.opts
        t_start = time.time()
        sim, real = self.batches(stage)
        self.model.train()
        train_d = stage == 1
        self.disc.train(train_d)
        for p in self.disc.parameters():
            p.requires_grad_(train_d)
        bar = tqdm(range(self.step, n_steps), desc=f"stage {stage}", initial=self.step, total=n_steps,
                   disable=self.rank != 0, dynamic_ncols=True)
        t0 = time.time()
        for _ in bar:
            if o.lr_decay == "cosine":
                time_share = self.from_rank0((time.time() - t_start) / budget_s)  # one rate on all ranks
                self.set_lr(cosine_lr(o.lr, self.step / max(1, n_steps), time_share))
            batch = {k: v.to(self.device, non_blocking=True) for k, v in next(sim).items()}
            out = self.supervised(batch, train_d)
            loss = out["loss_g"] if stage != 3 else o.lambda_sup3 * out["loss_g"]
            logs = {k: float(v.detach()) for k, v in out.items() if k != "fake"}
            logs["lr"] = self.opt_g.param_groups[0]["lr"]
            if stage == 3:
                rbatch = {k: v.to(self.device) for k, v in next(real).items()}
                rout = self.self_supervised(rbatch)
                loss = loss + rout["loss_r"]
                logs.update({k: float(v.detach()) for k, v in rout.items()})
            self.opt_g.zero_grad(set_to_none=True)
            loss.backward()
            self.opt_g.step()
            if train_d:
                d_loss = layers.lsgan_d_loss(self.disc_ddp(batch["x"], batch["depth"]),
                                             self.disc_ddp(batch["x"], out["fake"]))
                self.opt_d.zero_grad(set_to_none=True)
                d_loss.backward()
                self.opt_d.step()
                logs["loss_d"] = float(d_loss.detach())
            self.step += 1
            bar.set_postfix({k: f"{v:.4f}" for k, v in logs.items() if k in ("l1", "render", "loss_d")})
            if self.rank == 0 and (self.step % o.log_every == 0 or self.step == n_steps):
                self.write_metrics({"stage": stage, "step": self.step, "s_per_step": (time.time() - t0) /
                                    max(1, self.step % o.log_every or o.log_every), **logs})
                t0 = time.time()
            if self.step % o.ckpt_every == 0:
                self.save_checkpoint()
            if self.stop_now(time.time() - t_start > budget_s):
                if self.rank == 0:
                    print(f"stage {stage}: time budget {budget_s / 60:.1f} min reached at step {self.step}")
                break
        bar.close()
        return self.step

    def set_lr(self, lr: float) -> None:
        for opt in (self.opt_g, self.opt_d):
            for group in opt.param_groups:
                group["lr"] = lr

    def stop_now(self, local: bool) -> bool:
        """All ranks stop together (rank 0 decides), so DDP collectives stay matched."""
        return bool(self.from_rank0(1.0 if local else 0.0))

    def from_rank0(self, value: float) -> float:
        """Rank 0's ``value`` on every rank (itself without DDP)."""
        if self.world == 1:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        dist.broadcast(t, src=0)
        return float(t.item())

    # ---------------------------------------------------------------- evaluation
    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Full-frame depth on the first val frames against the dense ground truth (metres)."""
        o = self.opts
        ds = GatedDataset(o.data_path, o.val_split, "dense", self.dark_levels)
        self.model.eval()
        errs, ratios = [], []
        picks = np.linspace(0, len(ds) - 1, min(o.val_frames, len(ds))).round().astype(int)
        for i in sorted(set(picks.tolist())):
            item = ds[i]
            x = item["x"][None].to(self.device)
            pred = predict_full(self.model.gen, x)[0, 0].cpu().numpy() * MAX_DEPTH_M
            gt = item["depth"][0].numpy() * MAX_DEPTH_M
            m = gt > 0
            p = np.clip(pred[m], 3.0, MAX_DEPTH_M)
            g = np.clip(gt[m], 3.0, MAX_DEPTH_M)
            errs.append(p - g)
            ratios.append(np.maximum(p / g, g / p))
        self.model.train()
        if not errs:
            return {}
        e, r = np.concatenate(errs), np.concatenate(ratios)
        return {"val_rmse_m": float(np.sqrt(np.mean(e**2))), "val_mae_m": float(np.mean(np.abs(e))),
                "val_delta1": float(np.mean(r < 1.25) * 100)}

    # ---------------------------------------------------------------- state
    def write_metrics(self, row: dict) -> None:
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps({"time": time.time(), **row}) + "\n")

    def save_checkpoint(self) -> None:
        if self.rank != 0:
            return
        state = {"model": self.model.state_dict(), "disc": self.disc.state_dict(),
                 "opt_g": self.opt_g.state_dict(), "opt_d": self.opt_d.state_dict(),
                 "stage_idx": self.stage_idx, "step": self.step, "stage_results": self.stage_results,
                 "torch_rng": torch.get_rng_state(), "np_rng": np.random.get_state()}
        tmp = self.ckpt_path.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.ckpt_path)

    def load_checkpoint(self) -> None:
        state = torch.load(self.ckpt_path, map_location=self.device, weights_only=False)
        self.model.load_state_dict(state["model"])
        self.disc.load_state_dict(state["disc"])
        self.opt_g.load_state_dict(state["opt_g"])
        self.opt_d.load_state_dict(state["opt_d"])
        self.stage_idx, self.step = int(state["stage_idx"]), int(state["step"])
        self.stage_results = state.get("stage_results", {})
        torch.set_rng_state(state["torch_rng"])
        np.random.set_state(state["np_rng"])
        if self.rank == 0:
            print(f"resumed from {self.ckpt_path}: stage index {self.stage_idx}, step {self.step}")

    def save_generator(self, path: Path) -> None:
        torch.save({"arch": self.opts.arch, "width": self.opts.width,
                    "state_dict": self.model.gen.state_dict(),
                    "calibration_id": self.profiles.calibration_id, "dark_levels": list(self.dark_levels)},
                   path)


def predict_full(gen: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """Full-resolution depth (units of MAX_DEPTH_M) for any H, W: pad to the stride, crop back."""
    h, w = x.shape[-2:]
    s = gen.stride
    xp = torch.nn.functional.pad(x, (0, (-w) % s, 0, (-h) % s), mode="replicate")
    return gen(xp)[0][0][..., :h, :w]
