"""The depth runtime as the rig runs it: the depth service's loop (:mod:`gatedepth.depth_service`,
the one `gatedepth serve` runs on the ECU) plus the rig's record of every result.

The loop copies the newest frame set out of gatedd's ring under its seqlock (whole or not at all),
picks the decoder from the configuration the set carries (the INT8 model bound to those gates, else
least squares with a warning), counts the frame sets it skipped (it is slower than 30 Hz on these
cores) and the torn copies it discarded, and with ``--depth-ring`` publishes depth there as the
service does. A separate process (``python -m gatedepth_rig.depth_runtime``) so that it can be
killed and restarted mid-run (scenario 7) and so its CPU use is its own.

Output (``--out DIR``): ``results.jsonl``, one line per decoded frame set (seq, session,
config id, decoder, skipped, torn, stage times, image digests, host CLOCK_MONOTONIC stamps);
``depth/<session>-<seq>.npy`` (float16 metres) for every ``--save-every``-th result, and
``confidence/<session>-<seq>.npy`` (float16, 0..1) beside it where the decoder reports one.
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
from typing import TextIO

import numpy as np
from gatedepth.decoders import DecoderChooser
from gatedepth.depth_ring import DepthRingWriter
from gatedepth.depth_service import Decoded, DepthService, open_reader, shipped_model

__all__ = ["digest", "main", "run", "shipped_model"]


def digest(images: np.ndarray) -> list[str]:
    return [hashlib.sha256(np.ascontiguousarray(im).tobytes()).hexdigest()[:16] for im in images]


class ResultLog:
    """The rig's record of each decoded frame set (results.jsonl, every save_every-th depth map)."""

    def __init__(self, out: Path, save_every: int, log: TextIO) -> None:
        self.out, self.save_every, self.log = out, save_every, log
        self.done = 0

    def __call__(self, r: Decoded) -> None:
        fs = r.fs
        rec = {
            "seq": fs.seq, "session": fs.session, "config_id": fs.config_id, "decoder": r.decoder,
            "skipped": r.skipped, "torn_total": r.torn_total, "flags": fs.flags,
            "vehicle_time_ns": fs.vehicle_time_ns, "read_host_ns": r.read_mono_ns,
            "done_host_ns": r.published_mono_ns, "read_s": r.read_s, "decode_s": r.decode_s,
            "valid_share": float(r.valid.mean()), "digest": digest(fs.images),
        }
        if r.depth_seq:
            rec["depth_seq"] = r.depth_seq
        if self.save_every > 0 and self.done % self.save_every == 0:
            np.save(self.out / "depth" / f"{fs.session}-{fs.seq}.npy", r.depth.astype(np.float16))
            rec["saved"] = True
            if r.confidence is not None:
                conf = r.confidence.astype(np.float16)
                np.save(self.out / "confidence" / f"{fs.session}-{fs.seq}.npy", conf)
                rec["confidence_saved"] = True
        self.log.write(json.dumps(rec) + "\n")
        self.done += 1


def run(ring: Path, out: Path, model_path: Path | None, save_every: int, duration: float,
        max_results: int, threads: int = 1, depth_ring: str | None = None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(exist_ok=True)
    (out / "confidence").mkdir(exist_ok=True)
    deadline = time.monotonic() + duration if duration > 0 else float("inf")
    reader = open_reader(ring, deadline)
    if reader is None:
        print(f"depth runtime: no frame ring at {ring}", file=sys.stderr)
        return 1
    chooser = DecoderChooser.for_model_file(model_path, threads)
    writer = DepthRingWriter(depth_ring) if depth_ring else None
    service = DepthService(reader, chooser, writer, poll_s=0.004)
    with (out / "results.jsonl").open("a", buffering=1) as log:
        log.write(json.dumps({"event": "start", "pid": os.getpid(), "host_ns": time.monotonic_ns(),
                              "model": chooser.model is not None,
                              "model_error": chooser.why_no_model if chooser.model is None else ""}) + "\n")
        service.run(lambda: time.monotonic() >= deadline, ResultLog(out, save_every, log), max_results)
    if writer is not None:
        writer.close()
    reader.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="decode depth from gatedd's frame ring (newest first)",
                                epilog="example: python -m gatedepth_rig.depth_runtime --ring "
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
    p.add_argument("--depth-ring", default=None,
                   help="also publish depth in this depth ring (shm name or file), as gatedepth serve does")
    a = p.parse_args(argv)
    if a.nice:
        os.nice(a.nice)
    warnings.simplefilter("always")
    warnings.showwarning = lambda msg, *_, **__: print(f"depth runtime: warning: {msg}", file=sys.stderr,
                                                       flush=True)
    return run(a.ring, a.out, a.model, a.save_every, a.duration, a.max_results, a.threads, a.depth_ring)


if __name__ == "__main__":
    sys.exit(main())
