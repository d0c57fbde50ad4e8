"""The depth runtime as the rig runs it: frame ring -> newest frame set -> decoder -> depth.

It reads through the project's ring reader (:class:`gatedepth.ring.RingReader`), copies the
images out of the slot and keeps them only if the slot's seqlock still holds afterwards.
A separate process (``python -m gatedepth.rig.depth_runtime``) so that it can be killed and
restarted mid-run (scenario 7) and so its CPU use is its own. It always takes the newest
frame set (it is slower than 30 Hz on these cores), counts the ones it skipped and the torn
reads it discarded, and picks the decoder per frame set from the configuration the set
carries: the INT8 model bound to those gates, else least squares with a warning.

Output (``--out DIR``): ``results.jsonl``, one line per decoded frame set (seq, session,
config id, decoder, skipped, torn, stage times, image digests, host CLOCK_MONOTONIC stamps);
``depth/<session>-<seq>.npy`` (float16 metres) for every ``--save-every``-th result.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from gatedepth.decoders import DecoderChooser
from gatedepth.gates import GateConfig
from gatedepth.ring import RingError, RingReader


def shipped_model() -> Path | None:
    """The INT8 model the on-vehicle runtime uses by default: the real-time variant (it keeps up with
    the camera on the ECU's cores; the paper U-Net decodes ~1.4 frames/s), else the paper generator."""
    from gatedepth.model_runtime import PAPER_MODEL, REALTIME_MODEL

    return next((p for p in (REALTIME_MODEL, PAPER_MODEL) if p.exists()), None)


def digest(images: np.ndarray) -> list[str]:
    return [hashlib.sha256(np.ascontiguousarray(im).tobytes()).hexdigest()[:16] for im in images]


def open_reader(ring: Path, deadline: float) -> RingReader | None:
    """gatedd's ring through the project's reader, once the daemon has created it."""
    while True:
        try:
            return RingReader(ring)
        except RingError:
            if time.monotonic() > deadline:
                return None
            time.sleep(0.05)


def run(ring: Path, out: Path, model_path: Path | None, save_every: int, duration: float,
        max_results: int, threads: int = 1) -> int:
    out.mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(exist_ok=True)
    deadline = time.monotonic() + duration if duration > 0 else float("inf")
    reader = open_reader(ring, deadline)
    if reader is None:
        print(f"depth runtime: no frame ring at {ring}", file=sys.stderr)
        return 1
    chooser = DecoderChooser.for_model_file(model_path, threads)
    last, session, torn, done = 0, None, 0, 0
    log = (out / "results.jsonl").open("a", buffering=1)
    log.write(json.dumps({"event": "start", "pid": os.getpid(), "host_ns": time.monotonic_ns(),
                          "model": chooser.model is not None,
                          "model_error": chooser.why_no_model if chooser.model is None else ""}) + "\n")
    while time.monotonic() < deadline and (max_results <= 0 or done < max_results):
        fs = reader.wait(timeout_s=0.5, poll_s=0.004)  # the newest frame set not yet returned
        if fs is None:
            continue
        t0 = time.perf_counter()
        if fs.session != session:  # a restarted daemon: its numbering starts again
            session, last = fs.session, 0
        images = fs.images.copy()
        if not fs.valid():  # the producer lapped the slot while we copied: never use it
            torn += 1
            continue
        read_ns = time.monotonic_ns()
        t_read = time.perf_counter()
        skipped = fs.seq - last - 1 if last else 0
        gates = GateConfig.from_ring_fields(fs.gates.tolist(), fs.config_id)
        name, dec = chooser.choose(gates)
        depth, valid = dec.decode(images[:3], images[3], gates)
        t_dec = time.perf_counter()
        depth = np.where(valid, depth, 0.0).astype(np.float32)
        rec = {
            "seq": fs.seq, "session": session, "config_id": fs.config_id, "decoder": name,
            "skipped": skipped, "torn_total": torn + reader.torn, "flags": fs.flags,
            "vehicle_time_ns": fs.vehicle_time_ns, "read_host_ns": read_ns,
            "done_host_ns": time.monotonic_ns(), "read_s": t_read - t0, "decode_s": t_dec - t_read,
            "valid_share": float(valid.mean()), "digest": digest(images),
        }
        if save_every > 0 and done % save_every == 0:
            np.save(out / "depth" / f"{session}-{fs.seq}.npy", depth.astype(np.float16))
            rec["saved"] = True
        log.write(json.dumps(rec) + "\n")
        last = fs.seq
        done += 1
    log.close()
    reader.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="decode depth from gatedd's frame ring (newest first)",
                                epilog="example: python -m gatedepth.rig.depth_runtime --ring "
                                       "/dev/shm/gatedepth-ring --out out/rt --save-every 10")
    p.add_argument("--ring", type=Path, required=True, help="ring file (/dev/shm/NAME)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--model", type=Path, default=None, help="INT8 ONNX model (its .json card beside it)")
    p.add_argument("--save-every", type=int, default=10, help="save every Nth depth map (0: none)")
    p.add_argument("--duration", type=float, default=0.0, help="seconds (0: until killed)")
    p.add_argument("--max-results", type=int, default=0)
    p.add_argument("--nice", type=int, default=10, help="lower priority than the capture path")
    p.add_argument("--threads", type=int, default=1,
                   help="onnxruntime threads (1: leave the other core to capture on a 2-core host)")
    a = p.parse_args(argv)
    if a.nice:
        os.nice(a.nice)
    warnings.simplefilter("always")
    warnings.showwarning = lambda msg, *_, **__: print(f"depth runtime: warning: {msg}", file=sys.stderr,
                                                       flush=True)
    return run(a.ring, a.out, a.model, a.save_every, a.duration, a.max_results, a.threads)


if __name__ == "__main__":
    sys.exit(main())
