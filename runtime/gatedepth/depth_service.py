"""The depth service's loop: gatedd's frame ring -> newest whole frame set -> decoder -> depth ring.

One implementation for the ECU (``gatedepth serve``) and the HIL rig's depth runtime (tests/hil,
``gatedepth_rig.depth_runtime``, which adds its own record of every result). Per frame set:

1. copy the newest frame set not yet decoded out of the frame ring under its seqlock (whole or not
   at all: :meth:`gatedepth.ring.RingReader.wait` with ``copy=True``); it always takes the newest and
   counts the ones it was too slow for;
2. choose the decoder from the gates the set carries (:class:`gatedepth.decoders.DecoderChooser`: the
   INT8 model bound to them, else least squares with a warning);
3. publish depth (0 where there is no estimate), the confidence plane when the decoder gives one
   (a decoder may implement ``decode_with_confidence(slices, ambient, gates) -> (depth, valid,
   confidence in [0, 1])``), times, model id and fallback reason in the depth ring. A set gatedd
   flags with a camera error (an exposure failed; its image is blank, frame_ring.h) is not decoded:
   its depth frame holds no estimate and GD_DEPTH_FLAG_CAMERA_ERROR, so that no reader takes depth
   read from a blank image for a measurement. A set taken with the laser off for a gated slice is
   decoded, without GD_DEPTH_FLAG_LASER_ON and with the confidence "unknown" (:func:`described`);
4. count it in :class:`gatedepth.depth_stats.DepthStats` (what DepthStatus reports on CAN).

With ``lanes`` > 1, :meth:`DepthService.run` decodes that many frame sets at once, one per thread,
each into its own copy buffer, and publishes them in the order they were read. On a few cores this
beats one decode spread over all of them: onnxruntime gains little from a second intra-op thread on
this network (its full-resolution element-wise steps run on one), while two single-threaded runs
keep both cores busy. Each decode takes longer, throughput grows: 1.2-1.3x on 2 cores (``make bench``).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatedepth.can import dbc
from gatedepth.decoders import Decoder, DecoderChooser
from gatedepth.depth_ring import D, DepthMeta, DepthRingWriter
from gatedepth.depth_stats import DepthStats
from gatedepth.gates import GateConfig
from gatedepth.ring import FrameSet, L, RingError, RingReader

FALLBACK_CODE = dbc.choices("DepthStatus", "Fallback")  # the depth ring carries the DBC's codes
NOT_DECODED = "none"  # Decoded.decoder of a frame set with a camera error: published without an estimate


def shipped_model() -> Path | None:
    """The INT8 model the on-vehicle runtime uses by default: the real-time variant (it keeps up with
    the camera on the ECU's cores; the paper U-Net decodes ~1.4 frames/s), else the paper generator."""
    from gatedepth.model_runtime import PAPER_MODEL, REALTIME_MODEL

    return next((p for p in (REALTIME_MODEL, PAPER_MODEL) if p.exists()), None)


def model_id_of(chooser: DecoderChooser) -> int:
    """First 4 bytes of the loaded model file's sha256 (as its card names it); 0 = no model."""
    card = getattr(chooser.model, "card", None)
    return int(card.sha256[:8], 16) if card is not None else 0


def open_reader(ring: str | Path, deadline: float, poll_s: float = 0.05) -> RingReader | None:
    """gatedd's ring through the project's reader, once the daemon has created it (None at deadline)."""
    while True:
        try:
            return RingReader(ring)
        except RingError:
            if time.monotonic() > deadline:
                return None
            time.sleep(poll_s)


@dataclass
class Decoded:
    """One decoded frame set. ``fs.images`` is the service's copy buffer: valid until the next step."""

    fs: FrameSet
    gates: GateConfig
    decoder: str  # "model" | "lsq" | NOT_DECODED (camera error: no estimate)
    fallback: str  # none | no_model | gate_mismatch
    depth: np.ndarray  # (H, W) float32 metres, 0 = no estimate
    valid: np.ndarray  # (H, W) bool
    confidence: np.ndarray | None
    skipped: int  # frame sets published since the previous decoded one and never decoded
    torn_total: int  # copies discarded because gatedd lapped them, since the start
    read_mono_ns: int
    done_mono_ns: int
    published_mono_ns: int
    read_s: float
    decode_s: float
    depth_seq: int  # number in the depth ring, 0 if not published

    @property
    def latency_ns(self) -> int:
        """Exposure -> depth-in-ring: from the start of the set's last exposure to its publication."""
        return self.published_mono_ns - int(self.fs.exposure_mono_ns[L["GD_RING_IMAGES"] - 1])


def decode(dec: Decoder, images: np.ndarray,
           gates: GateConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Depth (float32, 0 = none), validity and the decoder's confidence (or None) of one frame set."""
    with_conf = getattr(dec, "decode_with_confidence", None)
    if callable(with_conf):
        depth, valid, conf = with_conf(images[:3], images[3], gates)
    else:
        (depth, valid), conf = dec.decode(images[:3], images[3], gates), None
    if valid.all() and depth.dtype == np.float32:
        return depth, valid, conf
    return np.where(valid, depth, np.float32(0)).astype(np.float32, copy=False), valid, conf


@dataclass
class _Read:
    """A frame set copied out of the ring, with the decoder chosen for it (a lane's input)."""

    fs: FrameSet
    gates: GateConfig
    name: str
    decoder: Decoder
    fallback: str
    skipped: int
    read_mono_ns: int
    read_s: float
    t_read: float


def described(flags: int, confidence: np.ndarray | None) -> np.ndarray | None:
    """The decoder's confidence where it describes a frame set with these GD_FRAME_FLAG_*, else None
    ("unknown"). The confidence was measured on frame sets whose gated slices all saw the laser;
    without it (an interlock: standstill, a stall, a fault) the network answers from position and
    ambient light alone, far worse than it says: on the simulated test split delta1 69-71 % against
    96 %, and 15 % of the pixels within 5 % where its mean confidence is 33 %."""
    return confidence if flags & L["GD_FRAME_FLAG_LASER_ON"] else None


def _decode_read(r: _Read) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`decode` of a frame set read from the ring; no estimate at all where it has a camera error."""
    if r.name == NOT_DECODED:
        shape = r.fs.images.shape[1:]
        return np.zeros(shape, np.float32), np.zeros(shape, bool), None
    depth, valid, conf = decode(r.decoder, r.fs.images, r.gates)
    return depth, valid, described(r.fs.flags, conf)


class DepthService:
    def __init__(self, reader: RingReader, chooser: DecoderChooser, writer: DepthRingWriter | None = None,
                 stats: DepthStats | None = None, poll_s: float = 0.002, lanes: int = 1) -> None:
        """``lanes``: frame sets decoded at once by :meth:`run` (1 = one after the other; the decoder
        must then be safe to call from several threads, as onnxruntime sessions and least squares are)."""
        if lanes < 1:
            raise ValueError(f"lanes must be >= 1, got {lanes}")
        self.reader, self.chooser, self.writer = reader, chooser, writer
        self.model_id = model_id_of(chooser)
        self.stats = stats if stats is not None else DepthStats(model_id=self.model_id)
        self.poll_s = poll_s
        self.lanes = lanes
        self._buf = reader.new_copy_buffer()
        self._last: tuple[int, int] = (0, 0)  # (session, seq) of the last decoded frame set
        self.decoded = 0

    def _read(self, buf: np.ndarray, timeout_s: float) -> _Read | None:
        """Copy the newest frame set not yet read into ``buf`` and choose its decoder."""
        t0 = time.perf_counter()
        fs = self.reader.wait(timeout_s=timeout_s, poll_s=self.poll_s, copy=True, out=buf)
        if fs is None:
            return None
        read_ns = time.monotonic_ns()
        t_read = time.perf_counter()
        session, last = self._last
        skipped = fs.seq - last - 1 if fs.session == session and last else 0
        self._last = (fs.session, fs.seq)
        gates = GateConfig.from_ring_fields(fs.gates.tolist(), fs.config_id)
        name, dec = self.chooser.choose(gates)
        fallback = ("none" if name == "model"
                    else "no_model" if self.chooser.model is None else "gate_mismatch")
        if fs.camera_error:
            name, fallback = NOT_DECODED, "none"
        return _Read(fs, gates, name, dec, fallback, skipped, read_ns, t_read - t0, t_read)

    def _publish(self, r: _Read, depth: np.ndarray, valid: np.ndarray, conf: np.ndarray | None,
                 done_ns: int, decode_s: float) -> Decoded:
        fs = r.fs
        depth_seq = 0
        if self.writer is not None:
            flags = ((D["GD_DEPTH_FLAG_SYNCED"] if fs.synced else 0)
                     | (D["GD_DEPTH_FLAG_LASER_ON"] if fs.laser_on else 0)
                     | (D["GD_DEPTH_FLAG_CAMERA_ERROR"] if fs.camera_error else 0))
            meta = DepthMeta(frame_set_seq=fs.seq, frame_session=fs.session,
                             vehicle_time_ns=fs.vehicle_time_ns, exposure_mono_ns=int(fs.exposure_mono_ns[0]),
                             last_exposure_mono_ns=int(fs.exposure_mono_ns[-1]), read_mono_ns=r.read_mono_ns,
                             done_mono_ns=done_ns, model_id=self.model_id, config_id=fs.config_id,
                             fallback=FALLBACK_CODE[r.fallback], flags=flags)
            depth_seq = self.writer.publish(depth, meta, conf)
        result = Decoded(fs=fs, gates=r.gates, decoder=r.name, fallback=r.fallback, depth=depth, valid=valid,
                         confidence=conf, skipped=r.skipped, torn_total=self.reader.torn,
                         read_mono_ns=r.read_mono_ns, done_mono_ns=done_ns,
                         published_mono_ns=time.monotonic_ns(), read_s=r.read_s, decode_s=decode_s,
                         depth_seq=depth_seq)
        self.stats.add(result.published_mono_ns, result.latency_ns, r.fallback)
        self.decoded += 1
        return result

    def step(self, timeout_s: float = 0.5) -> Decoded | None:
        """Decode and publish the newest frame set not yet decoded; None if none came in timeout_s."""
        r = self._read(self._buf, timeout_s)
        if r is None:
            return None
        depth, valid, conf = _decode_read(r)
        done_ns = time.monotonic_ns()
        return self._publish(r, depth, valid, conf, done_ns, time.perf_counter() - r.t_read)

    def run(self, until: Callable[[], bool], on_result: Callable[[Decoded], None] | None = None,
            max_results: int = 0, timeout_s: float = 0.5) -> int:
        """Step until ``until()`` or ``max_results`` decoded (0 = no limit); returns how many.
        With several lanes the frame sets already read when ``until()`` turns true are still
        decoded and published; ``on_result`` is called in publication order, from a lane's thread."""
        if self.lanes > 1:
            return self._run_lanes(until, on_result, max_results, timeout_s)
        done = 0
        while not until() and (max_results <= 0 or done < max_results):
            result = self.step(timeout_s)
            if result is None:
                continue
            if on_result is not None:
                on_result(result)
            done += 1
        return done

    def _run_lanes(self, until: Callable[[], bool], on_result: Callable[[Decoded], None] | None,
                   max_results: int, timeout_s: float) -> int:
        free: queue.Queue[np.ndarray] = queue.Queue()
        free.put(self._buf)
        for _ in range(self.lanes - 1):
            free.put(self.reader.new_copy_buffer())
        turn = threading.Condition()
        state = {"next": 0, "published": 0}
        failed: list[BaseException] = []

        def lane(r: _Read, ticket: int, buf: np.ndarray) -> None:
            out: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
            try:
                out = _decode_read(r)
            except BaseException as exc:  # reported by run(); the lanes after it must not wait forever
                failed.append(exc)
            done_ns, decode_s = time.monotonic_ns(), time.perf_counter() - r.t_read
            with turn:
                turn.wait_for(lambda: state["next"] == ticket)
                try:
                    if out is not None and not failed:
                        result = self._publish(r, *out, done_ns, decode_s)
                        state["published"] += 1
                        if on_result is not None:
                            on_result(result)
                except BaseException as exc:
                    failed.append(exc)
                finally:
                    state["next"] += 1
                    turn.notify_all()
                    free.put(buf)  # the result's images live in buf: reused only after on_result

        read = 0
        with ThreadPoolExecutor(max_workers=self.lanes, thread_name_prefix="depth-lane") as pool:
            while not failed and not until() and (max_results <= 0 or read < max_results):
                try:
                    buf = free.get(timeout=timeout_s)
                except queue.Empty:
                    continue
                r = self._read(buf, timeout_s)
                if r is None:
                    free.put(buf)
                    continue
                pool.submit(lane, r, read, buf)
                read += 1
        if failed:
            raise failed[0]
        return state["published"]
