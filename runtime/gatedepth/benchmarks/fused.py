"""Fused decoding speed on 1280x720 frame sets, side by side in one run on the same frames (given:
``gatedepth bench --frames FILE``): the real-time INT8 network alone (onnxruntime's default
busy-waiting threads, and with them sleeping between runs as the fused decoder runs it), least
squares, and the fused decode (network prior + per-pixel MAP over the slices), each end to end on
raw uint16 frames, on ``THREADS`` threads; also the fusion step alone (network depth given).
Target: fused >= ``TARGET_FPS`` frames/s. Wall time counts whatever else runs on the machine:
the load average is printed."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gatedepth.decoders import LsqDecoder
from gatedepth.fused import FusedDecoder
from gatedepth.gates import default_gates
from gatedepth.lsq import VALID_MIN_SPREAD
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder

NEEDS_FRAME_SETS = True  # run(out_dir, frame_sets)
THREADS = 2
TARGET_FPS = 10.0
REPEATS = 15


def _time(fn: Callable[[np.ndarray], object], frame_sets: list[np.ndarray]) -> dict:
    """Median wall and process CPU milliseconds per call over REPEATS calls (after a warm-up)."""
    fn(frame_sets[0])
    wall, cpu = [], []
    for k in range(REPEATS):
        z = frame_sets[k % len(frame_sets)]
        t0, c0 = time.perf_counter(), time.process_time()
        fn(z)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    ms = 1e3 * float(np.median(wall))
    return {"ms": ms, "fps": 1e3 / ms, "cpu_ms": 1e3 * float(np.median(cpu))}


def run(out_dir: Path, frame_sets: list[np.ndarray]) -> dict:
    out_dir = Path(out_dir)
    if not REALTIME_MODEL.exists():
        return {"skipped": f"{REALTIME_MODEL} missing (make model)"}
    gates = default_gates()
    net = ModelDecoder(REALTIME_MODEL, threads=THREADS)  # as the runtime runs it alone, refinement included
    fused = FusedDecoder(REALTIME_MODEL, threads=THREADS)  # its own session: no refinement, no spinning
    lsq = LsqDecoder()
    lsq.solver(gates)  # build the tables outside the timing
    priors = {id(z): fused.network_depth(z[:3], z[3], gates) for z in frame_sets}
    solver = fused.solver(gates)
    spread = [z[:3].max(0).astype(np.int32) - z[:3].min(0) for z in frame_sets]
    r = {
        "frame": f"{frame_sets[0].shape[2]}x{frame_sets[0].shape[1]}", "threads": THREADS,
        "cpus_online": os.cpu_count(), "load_average_1min_before": os.getloadavg()[0],
        "lit_share": float(np.mean([np.mean(s >= VALID_MIN_SPREAD) for s in spread])),
        "network": _time(lambda z: net.decode(z[:3], z[3], gates), frame_sets),
        "network_no_spin": _time(lambda z: fused.model.decode(z[:3], z[3], gates), frame_sets),
        "lsq": _time(lambda z: lsq.decode(z[:3], z[3], gates), frame_sets),
        "fused": _time(lambda z: fused.decode_full(z[:3], z[3], gates), frame_sets),
        "fusion_only": _time(lambda z: solver.fuse(z[:3], z[3], priors[id(z)], fused.pool, THREADS),
                             frame_sets),
        "target_fps": TARGET_FPS,
    }
    r["fused_meets_target"] = r["fused"]["fps"] >= TARGET_FPS
    print(summary_text(r))
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "fused_speed.json").write_text(json.dumps(r, indent=2) + "\n")
    return r


def summary_text(r: dict) -> str:
    lines = [f"decode {r['frame']} raw frame sets -> metres, {r['threads']} threads, median of {REPEATS} "
             f"({100 * r['lit_share']:.0f} % of pixels lit; load average {r['load_average_1min_before']:.2f} "
             f"on {r['cpus_online']} CPUs before)"]
    for key, what in (("network", "real-time INT8 network"),
                      ("network_no_spin", "  its network: no refinement"), ("lsq", "least squares"),
                      ("fused", "fused (network + MAP)"), ("fusion_only", "  of which the MAP fusion")):
        m = r[key]
        lines.append(f"  {what:28s} {m['ms']:6.1f} ms  {m['fps']:5.1f} frames/s  ({m['cpu_ms']:.0f} ms CPU)")
    lines.append(f"  fused / network time {r['fused']['ms'] / r['network']['ms']:.2f}x; target "
                 f">= {r['target_fps']:.0f} frames/s: {'met' if r['fused_meets_target'] else 'NOT met'}")
    return "\n".join(lines)
