"""Build the range prior per image position (:mod:`gatedepth.range_prior`) from a simulated dataset
and choose its quantile on the simulated validation split.

    PYTHONPATH=runtime:models python -m gatedepth_train.range_prior --data DATASET \\
        --model models/quantized/gated2depth_realtime_int8.onnx --out models/quantized/range_prior.npz

The bounds come from the dense depth of the training split (``train_day``, ``train_night``). Each
candidate quantile is scored on the validation split with the given network, every frame twice:
with its ambient exposure (gatedd's layout) and without (the dataset layout, where the ambient light
stays in the slices). The quantile with the best delta1 ships; where several are within 0.1 point of
it, the smallest of them (the widest range: the prior overrides the network least). Simulated frames
only: real frames never choose anything here.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np
from gatedepth.dataset import Dataset, read_simulation_meta
from gatedepth.gates import default_gates
from gatedepth.metrics import aggregate, compute_metrics
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder
from gatedepth.range_prior import RANGE_PRIOR, RangePrior, cell_samples, unlit
from tqdm import tqdm

from .datasets import read_ids

QUANTILES = (0.02, 0.05, 0.10, 0.20)
# Quantiles whose delta1 is this close to the best count as tied; the smallest of them (the widest
# range, i.e. the least the prior overrides the network) ships.
TIE_D1 = 0.1
CELL = 4
SIM_CLIP = (3.0, 150.0)


# A network as the runtime runs it: (raw slices, ambient exposure or None) -> depth (H, W) metres.
Network = Callable[[np.ndarray, np.ndarray | None], np.ndarray]


def runtime_network(model_path: Path) -> tuple[Network, ModelDecoder]:
    dec, gates = ModelDecoder(model_path, range_prior=None), default_gates()
    return (lambda slices, ambient: dec.decode(slices, ambient, gates)[0]), dec


def score(data: Path, split: str, network: Network, priors: dict[str, RangePrior | None],
          max_frames: int = 0) -> dict[str, dict]:
    """Metrics per prior (None = the network alone) on every frame of ``split``, with and without
    its ambient exposure; also on the pixels without laser signal only (``<key>@unlit``)."""
    ds = Dataset(data)
    ids = read_ids(data, split)
    ids = ids[:max_frames] if max_frames else ids
    per: dict[str, list] = {}
    for fid in tqdm(ids, desc=f"range prior: {split}", unit="frame"):
        slices, ambient, gt = ds.read_slices(fid), ds.read_ambient(fid), ds.read_dense(fid)
        no_signal = unlit(slices)
        for amb in (ambient, None) if ambient is not None else (None,):
            net = network(slices, amb)
            for key, prior in priors.items():
                depth = prior.apply(net, slices) if prior is not None else net
                per.setdefault(key, []).append(compute_metrics(depth, gt, clip=SIM_CLIP))
                per.setdefault(f"{key}@unlit", []).append(
                    compute_metrics(depth, np.where(no_signal, gt, 0.0), clip=SIM_CLIP))
    return {k: aggregate(v) for k, v in per.items()}


def build(data: Path, network: Network, network_name: str, calibration_id: str, out: Path,
          max_depth_m: float = 150.0, min_depth_m: float = 1.0, quantiles: tuple[float, ...] = QUANTILES,
          max_frames: int = 0, command: str = "") -> RangePrior:
    """Bounds from the training split, the quantile chosen by ``network`` on the validation split;
    writes ``out`` and its card, returns the prior (its card in ``.card``)."""
    ds = Dataset(data)
    train = read_ids(data, "train_day,train_night")
    train = train[:max_frames] if max_frames else train
    depths = [ds.read_dense(fid) for fid in tqdm(train, desc="range prior: training depth", unit="frame")]
    samples = cell_samples(depths, CELL, max_depth_m, min_depth_m)
    del depths
    shape = (samples.shape[0] * CELL, samples.shape[1] * CELL)
    priors = dict(zip((f"q{q:g}" for q in quantiles),
                      RangePrior.from_samples(samples, list(quantiles), shape, CELL), strict=True))
    del samples
    table = score(data, "val_day,val_night", network, {"network": None, **priors}, max_frames)
    top = max(table[k]["delta1"] for k in priors)
    best = min((k for k in priors if table[k]["delta1"] >= top - TIE_D1), key=lambda k: priors[k].quantile)
    sim = read_simulation_meta(Path(data)) or {}
    card = {
        "name": "range-prior",
        "calibration_id": calibration_id,
        "data": {"simulator": sim.get("simulator"), "seed": sim.get("seed"), "frames": sim.get("frames"),
                 "training_frames": len(train), "splits": "train_day,train_night"},
        "command": command or ("PYTHONPATH=runtime:models python -m gatedepth_train.range_prior --data "
                               f"DATASET --out models/quantized/{Path(out).name}"),
        "chosen_by": (f"delta1 of {network_name} on the simulated validation split (val_day, val_night; "
                      f"every frame with and without its ambient exposure); within {TIE_D1} point of the "
                      "best, the smallest quantile"),
        "validation": {k: {m: round(float(v[m]), 4) for m in ("rmse", "mae", "delta1")}
                       for k, v in table.items()},
    }
    priors[best].save(out, card)
    return priors[best]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="simulated dataset (gatedepth-sim simulate)")
    ap.add_argument("--model", type=Path, default=REALTIME_MODEL, help="network that chooses the quantile")
    ap.add_argument("--out", type=Path, default=RANGE_PRIOR)
    ap.add_argument("--max-frames", type=int, default=0, help="frames per split at most (0 = all; tests)")
    args = ap.parse_args(argv)
    network, dec = runtime_network(args.model)
    command = ("PYTHONPATH=runtime:models python -m gatedepth_train.range_prior --data DATASET --model "
               f"models/quantized/{args.model.name} --out models/quantized/{args.out.name}")
    card = build(args.data, network, dec.card.name, dec.card.calibration_id, args.out, dec.card.max_depth_m,
                 dec.card.min_depth_m, max_frames=args.max_frames, command=command).card
    print(f"range prior: quantile {card['quantile']:g} -> {args.out}")
    for key, m in card["validation"].items():
        print(f"  {key:16s} RMSE {m['rmse']:6.2f} m  MAE {m['mae']:6.2f} m  delta1 {m['delta1']:6.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
