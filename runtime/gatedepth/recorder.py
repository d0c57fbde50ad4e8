"""Record frame sets from gatedd's ring as a Gated2Depth-layout dataset, never slowing capture.

A reader thread takes the newest frame set from the ring (a reader cannot slow gatedd, but it
can fall behind); a writer thread encodes PNGs. Between them a small bounded queue: when the
writer is behind, frame sets are dropped, not queued, and counted. Frame sets the reader never
saw (published while it was busy) are counted as dropped too, so
``recorded + dropped == frame sets published while recording``.

Per sample: ``gated{0,1,2}_10bit/``, ``gated_passive_10bit/`` (ambient), optionally the decoded
depth in ``depth_compressed/`` with the decoder's confidence in ``confidence/`` where it gives one
(--decode) and RGB in ``rgb_left_8bit/``; ``frames.jsonl`` holds each sample's frame-set number,
vehicle time, sync flag, configuration id and decoder; ``can.log`` the CAN traffic in candump
format; ``splits/all.txt`` the ids.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from gatedepth.can.candump import LogFrame, write_log
from gatedepth.dataset import DatasetWriter
from gatedepth.rgb import RGB_DIR, RgbCamera
from gatedepth.ringview import FrameSetCopy, RingView


@dataclass(frozen=True)
class DecodedDepth:
    """What a recording stores of one frame set's decode."""

    depth: np.ndarray  # float32 (H, W) metres, 0 = no estimate
    confidence: np.ndarray | None  # float32 (H, W) in 0..1, None where the decoder gives none
    decoder: str  # "model", "lsq" or depth_service.NOT_DECODED (camera error: no estimate)


@dataclass
class RecordStats:
    recorded: int = 0
    dropped_queue: int = 0  # read but the writer was behind
    dropped_unread: int = 0  # published while the reader was busy
    first_seq: int = 0
    last_seq: int = 0
    rgb: int = 0
    can_frames: int = 0
    seconds: float = 0.0
    ids: list[str] = field(default_factory=list)

    @property
    def dropped(self) -> int:
        return self.dropped_queue + self.dropped_unread


def record(view: RingView, out: Path, seconds: float,
           can_frames: Callable[[], list[can.Message]] | None = None, rgb: RgbCamera | None = None,
           decoder: Callable[[FrameSetCopy], DecodedDepth] | None = None, queue_size: int = 4,
           progress: Callable[[RecordStats], None] | None = None) -> RecordStats:
    out.mkdir(parents=True, exist_ok=True)
    writer = DatasetWriter(out)
    stats = RecordStats()
    q: queue.Queue[tuple[FrameSetCopy, object] | None] = queue.Queue(maxsize=queue_size)
    meta_log = (out / "frames.jsonl").open("a", buffering=1)
    t_wall0 = time.time()
    errors: list[BaseException] = []

    def write() -> None:
        while True:
            item = q.get()
            if item is None:
                return
            fs, rgb_frame = item
            sid = f"{fs.meta.session & 0xFFFFFFFF:08x}_{fs.meta.seq:08d}"
            try:
                dec = decoder(fs) if decoder is not None else None
                writer.write_sample(sid, fs.images, dense_depth=None if dec is None else dec.depth,
                                    confidence=None if dec is None else dec.confidence)
                rec = {"id": sid, "seq": fs.meta.seq, "session": fs.meta.session,
                       "vehicle_time_ns": fs.meta.vehicle_time_ns, "mono_time_ns": fs.meta.mono_time_ns,
                       "synced": bool(fs.meta.flags & 1), "flags": fs.meta.flags,
                       "config_id": fs.meta.config_id, "gates": fs.meta.gates, "host_ns": fs.read_host_ns}
                if dec is not None:
                    rec["decoder"] = dec.decoder
                if rgb_frame is not None:
                    import cv2

                    path = out / RGB_DIR / f"{sid}.png"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    cv2.imwrite(str(path), rgb_frame.image)  # type: ignore[attr-defined]
                    rec["rgb_host_ns"] = rgb_frame.host_ns  # type: ignore[attr-defined]
                    stats.rgb += 1
                meta_log.write(json.dumps(rec) + "\n")
                stats.ids.append(sid)
                stats.recorded += 1
            except Exception as exc:  # a full disk must stop the recording loudly
                errors.append(exc)
                return

    wt = threading.Thread(target=write, name="record-writer", daemon=True)
    wt.start()
    last, session = 0, None
    t0 = time.monotonic()
    next_progress = t0 + 1.0
    while time.monotonic() - t0 < seconds and not errors:
        if not view.ready():
            time.sleep(0.01)
            continue
        if view.session != session:
            session, last = view.session, 0
        fs, torn = view.copy_latest(after=last)
        if fs is None:
            time.sleep(0.002 if not torn else 0.0)
            continue
        fs.meta = type(fs.meta)(**{**fs.meta.__dict__, "session": session})
        if last:
            stats.dropped_unread += fs.meta.seq - last - 1
        else:
            stats.first_seq = fs.meta.seq
        last = stats.last_seq = fs.meta.seq
        rgb_frame = rgb.latest() if rgb is not None else None
        try:
            q.put_nowait((fs, rgb_frame))
        except queue.Full:
            stats.dropped_queue += 1
        if progress is not None and time.monotonic() >= next_progress:
            progress(stats)
            next_progress += 1.0
    q.put(None)
    wt.join()
    meta_log.close()
    stats.seconds = time.monotonic() - t0
    if errors:
        raise errors[0]
    if can_frames is not None:
        frames = [m for m in can_frames() if m.timestamp >= t_wall0]
        stats.can_frames = write_log(out / "can.log", (
            LogFrame(int(round(m.timestamp * 1e6)), "can0", m.arbitration_id, bytes(m.data), m.is_extended_id)
            for m in frames))
    writer.write_splits({"all": stats.ids})
    return stats
