"""The depth ring: the depth service's depth maps in POSIX shared memory, one writer, many readers.

The layout is the one of ``firmware/include/gatedepth/depth_ring.h`` (``gatedepth.DEPTH_RING_HEADER``),
parsed at import like the frame ring's (``FALLBACK_LAYOUT`` where the header is not installed; a test
keeps the two equal). C consumers read it with ``depth_ring_reader.h``; tests check the two sides
against the same vectors. Publication is the per-slot seqlock of :mod:`gatedepth.seqlock` (release
stores from libgdseqlock.so on the ECU).

    writer = DepthRingWriter("/gatedepth-depth")   # creates /dev/shm/gatedepth-depth, new session
    n = writer.publish(depth_m, DepthMeta(frame_set_seq=..., ...), confidence=None)
    reader = DepthRingReader("/gatedepth-depth")
    frame = reader.wait(after_seq=0)               # DepthFrame | None: a whole private copy
"""

from __future__ import annotations

import contextlib
import dataclasses
import mmap
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatedepth import DEPTH_RING_HEADER, c_header, seqlock
from gatedepth.ring import resolve_path

# Values of depth_ring.h, used only where the header is not installed.
FALLBACK_LAYOUT: dict[str, int] = {
    "GD_DRING_MAGIC": 0x50444447, "GD_DRING_VERSION": 1, "GD_DRING_SLOTS": 4, "GD_DRING_WIDTH": 1280,
    "GD_DRING_HEIGHT": 720, "GD_DRING_HEADER_SIZE": 4096, "GD_DSLOT_HEADER_SIZE": 4096,
    "GD_DRING_DEPTH_SIZE": 3686400, "GD_DRING_CONF_SIZE": 921600, "GD_DRING_SLOT_SIZE": 4612096,
    "GD_DRING_TOTAL_SIZE": 18452480, "GD_DRING_OFF_MAGIC": 0, "GD_DRING_OFF_VERSION": 4,
    "GD_DRING_OFF_HEADER_SIZE": 8, "GD_DRING_OFF_SLOT_COUNT": 12, "GD_DRING_OFF_SLOT_SIZE": 16,
    "GD_DRING_OFF_WIDTH": 20, "GD_DRING_OFF_HEIGHT": 24, "GD_DRING_OFF_PRODUCER_PID": 28,
    "GD_DRING_OFF_LAST_SEQ": 32, "GD_DRING_OFF_SESSION": 40, "GD_DSLOT_OFF_SEQLOCK": 0, "GD_DSLOT_OFF_SEQ": 8,
    "GD_DSLOT_OFF_FRAME_SET_SEQ": 16, "GD_DSLOT_OFF_FRAME_SESSION": 24, "GD_DSLOT_OFF_VEHICLE_TIME_NS": 32,
    "GD_DSLOT_OFF_EXPOSURE_MONO_NS": 40, "GD_DSLOT_OFF_LAST_EXPOSURE_MONO_NS": 48,
    "GD_DSLOT_OFF_READ_MONO_NS": 56, "GD_DSLOT_OFF_DONE_MONO_NS": 64, "GD_DSLOT_OFF_MODEL_ID": 72,
    "GD_DSLOT_OFF_CONFIG_ID": 76, "GD_DSLOT_OFF_FALLBACK": 80, "GD_DSLOT_OFF_FLAGS": 84,
    "GD_DSLOT_OFF_VALID_PIXELS": 88, "GD_DSLOT_OFF_RESERVED0": 92, "GD_DSLOT_OFF_DEPTH": 4096,
    "GD_DSLOT_OFF_CONF": 3690496, "GD_DEPTH_FLAG_SYNCED": 1, "GD_DEPTH_FLAG_LASER_ON": 2,
    "GD_DEPTH_FLAG_CONFIDENCE": 4, "GD_DEPTH_FLAG_CAMERA_ERROR": 8, "GD_DEPTH_CONF_NONE": 0,
    "GD_DEPTH_CONF_UNKNOWN": 255,
    "GD_DEPTH_CONF_SCALE": 253,
}
DEFAULT_NAME = "/gatedepth-depth"


def load_layout() -> dict[str, int]:
    return c_header.load_layout(DEPTH_RING_HEADER, FALLBACK_LAYOUT)


D = load_layout()

# Slot header fields after the seqlock, in offset order (struct format, name).
_SLOT_FIELDS = (
    ("GD_DSLOT_OFF_SEQ", "Q", "seq"), ("GD_DSLOT_OFF_FRAME_SET_SEQ", "Q", "frame_set_seq"),
    ("GD_DSLOT_OFF_FRAME_SESSION", "Q", "frame_session"),
    ("GD_DSLOT_OFF_VEHICLE_TIME_NS", "q", "vehicle_time_ns"),
    ("GD_DSLOT_OFF_EXPOSURE_MONO_NS", "q", "exposure_mono_ns"),
    ("GD_DSLOT_OFF_LAST_EXPOSURE_MONO_NS", "q", "last_exposure_mono_ns"),
    ("GD_DSLOT_OFF_READ_MONO_NS", "q", "read_mono_ns"), ("GD_DSLOT_OFF_DONE_MONO_NS", "q", "done_mono_ns"),
    ("GD_DSLOT_OFF_MODEL_ID", "I", "model_id"), ("GD_DSLOT_OFF_CONFIG_ID", "I", "config_id"),
    ("GD_DSLOT_OFF_FALLBACK", "I", "fallback"), ("GD_DSLOT_OFF_FLAGS", "I", "flags"),
    ("GD_DSLOT_OFF_VALID_PIXELS", "I", "valid_pixels"), ("GD_DSLOT_OFF_RESERVED0", "I", "reserved0"),
)


def _check_field_order() -> str:
    pos = D["GD_DSLOT_OFF_SEQ"]
    for off, fmt, name in _SLOT_FIELDS:
        if D[off] != pos:
            raise RuntimeError(f"depth_ring.h: {name} at {D[off]}, expected {pos} "
                               "(the slot fields must follow each other in this order)")
        pos += struct.calcsize(fmt)
    return "<" + "".join(fmt for _, fmt, _ in _SLOT_FIELDS)


_SLOT_FORMAT = _check_field_order()


class DepthRingError(Exception):
    """The depth ring is missing, or not the layout of depth_ring.h (message names the field)."""


@dataclass(frozen=True)
class DepthMeta:
    """What the producer says about one depth map (depth_ring.h slot header; times CLOCK_MONOTONIC ns)."""

    frame_set_seq: int
    frame_session: int
    vehicle_time_ns: int
    exposure_mono_ns: int
    last_exposure_mono_ns: int
    read_mono_ns: int
    done_mono_ns: int
    model_id: int
    config_id: int
    fallback: int = 0  # DepthStatus.Fallback of the DBC (GD_DEPTH_FALLBACK_*)
    flags: int = 0  # GD_DEPTH_FLAG_SYNCED | _LASER_ON | _CAMERA_ERROR (CONFIDENCE is set by the writer)


@dataclass
class DepthFrame:
    """One whole depth frame copied out of the ring: its slot, what the producer said, the planes."""

    seq: int
    session: int
    meta: DepthMeta
    valid_pixels: int
    depth: np.ndarray  # (H, W) float32 metres, 0 = no estimate
    confidence: np.ndarray  # (H, W) uint8, GD_DEPTH_CONF_* (depth_ring.h)

    @property
    def has_confidence(self) -> bool:
        return bool(self.meta.flags & D["GD_DEPTH_FLAG_CONFIDENCE"])


_META_FIELDS = tuple(f.name for f in dataclasses.fields(DepthMeta))


def encode_confidence(valid: np.ndarray, confidence: np.ndarray | None, out: np.ndarray) -> None:
    """The confidence plane into ``out`` (uint8): 0 where no estimate, else 1 + round(253 c) for
    the decoder's c in [0, 1], or GD_DEPTH_CONF_UNKNOWN where the decoder gives none."""
    if confidence is None:
        np.multiply(valid, np.uint8(D["GD_DEPTH_CONF_UNKNOWN"]), out=out, casting="unsafe")
        return
    c = np.clip(np.asarray(confidence, dtype=np.float32), 0.0, 1.0)
    code = np.rint(c * np.float32(D["GD_DEPTH_CONF_SCALE"])) + np.float32(1.0)
    np.multiply(code, valid, out=out, casting="unsafe")


def _slot_offset(n: int) -> int:
    return D["GD_DRING_HEADER_SIZE"] + ((n - 1) % D["GD_DRING_SLOTS"]) * D["GD_DRING_SLOT_SIZE"]


def _new_session(old: int) -> int:
    session = int.from_bytes(os.urandom(8), "little") or 1
    return session + 1 if session == old else session


class DepthRingWriter:
    """Creates (or takes over) the depth ring and publishes depth frames 1, 2, ... of a new session."""

    def __init__(self, path_or_name: str | os.PathLike[str] = DEFAULT_NAME) -> None:
        self.path = resolve_path(path_or_name)
        size = D["GD_DRING_TOTAL_SIZE"]
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise DepthRingError(f"{self.path}: cannot create the depth ring: {exc.strerror}") from exc
        try:
            if os.fstat(fd).st_size < size:
                os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        except OSError as exc:
            raise DepthRingError(f"{self.path}: cannot size or map the depth ring: {exc.strerror}") from exc
        finally:
            os.close(fd)
        try:
            self._sync = seqlock.for_buffer(self._map)
        except seqlock.SeqlockUnavailable as exc:
            self._map.close()
            raise DepthRingError(f"{self.path}: {exc}") from exc
        self._arr = np.frombuffer(self._map, np.uint8)
        h, w = D["GD_DRING_HEIGHT"], D["GD_DRING_WIDTH"]
        self.shape = (h, w)
        self._valid = np.empty((h, w), bool)
        self.last_seq = 0
        self.session = self._fill_header()

    def _fill_header(self) -> int:
        m, d = self._map, D
        old = self._sync.load(d["GD_DRING_OFF_SESSION"])
        struct.pack_into("<I", m, d["GD_DRING_OFF_MAGIC"], 0)
        struct.pack_into("<IIIIIII", m, d["GD_DRING_OFF_VERSION"], d["GD_DRING_VERSION"],
                         d["GD_DRING_HEADER_SIZE"], d["GD_DRING_SLOTS"], d["GD_DRING_SLOT_SIZE"],
                         d["GD_DRING_WIDTH"], d["GD_DRING_HEIGHT"], os.getpid() & 0xFFFFFFFF)
        # clear every slot now: the page faults of a fresh mapping happen here, not per frame
        self._arr[d["GD_DRING_HEADER_SIZE"]:] = 0
        self._sync.store(d["GD_DRING_OFF_LAST_SEQ"], 0)
        session = _new_session(old)
        self._sync.store(d["GD_DRING_OFF_SESSION"], session)
        # magic and version share the first 8 bytes: one release store publishes the header
        self._sync.store(d["GD_DRING_OFF_MAGIC"], d["GD_DRING_MAGIC"] | d["GD_DRING_VERSION"] << 32)
        return session

    def _plane(self, n: int, off: str, dtype: type, size: str) -> np.ndarray:
        start = _slot_offset(n) + D[off]
        return self._arr[start:start + D[size]].view(dtype).reshape(self.shape)

    def publish(self, depth: np.ndarray, meta: DepthMeta, confidence: np.ndarray | None = None) -> int:
        """Write depth frame ``last_seq + 1`` and publish it; returns its number. ``depth``: (H, W)
        metres, where > 0 and finite is an estimate (anything else is stored as 0 = none);
        ``confidence``: (H, W) in [0, 1] from the decoder, or None (stored as "unknown")."""
        depth = np.asarray(depth)
        if depth.shape != self.shape or depth.dtype.kind != "f":
            raise ValueError(f"depth must be a float array of shape {self.shape}, "
                             f"got {depth.dtype} {depth.shape}")
        if confidence is not None and np.shape(confidence) != self.shape:
            raise ValueError(f"confidence must have shape {self.shape}, got {np.shape(confidence)}")
        n = self.last_seq + 1
        base = _slot_offset(n)
        valid = self._valid
        np.greater(depth, 0, out=valid)
        valid &= np.less(depth, np.inf)
        flags = meta.flags & ~D["GD_DEPTH_FLAG_CONFIDENCE"]
        if confidence is not None:
            flags |= D["GD_DEPTH_FLAG_CONFIDENCE"]
        self._sync.write_begin(base + D["GD_DSLOT_OFF_SEQLOCK"], n)
        plane = self._plane(n, "GD_DSLOT_OFF_DEPTH", np.float32, "GD_DRING_DEPTH_SIZE")
        plane[...] = 0
        np.copyto(plane, depth, where=valid, casting="same_kind")
        conf_plane = self._plane(n, "GD_DSLOT_OFF_CONF", np.uint8, "GD_DRING_CONF_SIZE")
        encode_confidence(valid, confidence, conf_plane)
        struct.pack_into(_SLOT_FORMAT, self._map, base + D["GD_DSLOT_OFF_SEQ"], n, meta.frame_set_seq,
                         meta.frame_session, meta.vehicle_time_ns, meta.exposure_mono_ns,
                         meta.last_exposure_mono_ns, meta.read_mono_ns, meta.done_mono_ns,
                         meta.model_id & 0xFFFFFFFF, meta.config_id & 0xFFFFFFFF, meta.fallback, flags,
                         int(np.count_nonzero(valid)), 0)
        self._sync.write_end(base + D["GD_DSLOT_OFF_SEQLOCK"], n, D["GD_DRING_OFF_LAST_SEQ"])
        self.last_seq = n
        return n

    def close(self) -> None:
        self._sync.close()
        del self._arr
        with contextlib.suppress(BufferError):  # frames viewing the map keep it until they are gone
            self._map.close()

    def __enter__(self) -> DepthRingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DepthRingReader:
    """Maps the depth ring read-only; every frame it returns is a whole private copy."""

    def __init__(self, path_or_name: str | os.PathLike[str] = DEFAULT_NAME, retries: int = 3) -> None:
        self.path = resolve_path(path_or_name)
        self.retries = retries
        size = D["GD_DRING_TOTAL_SIZE"]
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError as exc:
            raise DepthRingError(f"{self.path}: cannot open the depth ring: {exc.strerror}") from exc
        try:
            got = os.fstat(fd).st_size
            if got < size:
                raise DepthRingError(f"{self.path}: {got} bytes, the depth ring needs {size}")
            self._map = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ)
        finally:
            os.close(fd)
        try:
            self._sync = seqlock.for_buffer(self._map)
        except seqlock.SeqlockUnavailable as exc:
            self._map.close()
            raise DepthRingError(f"{self.path}: {exc}") from exc
        self._check_header()
        self.session = self.header_session()
        self.torn = 0

    def _check_header(self) -> None:
        word0 = self._sync.load(D["GD_DRING_OFF_MAGIC"])
        got = {"magic": word0 & 0xFFFFFFFF, "version": word0 >> 32}
        for key, off in (("header_size", "GD_DRING_OFF_HEADER_SIZE"),
                         ("slot_count", "GD_DRING_OFF_SLOT_COUNT"), ("slot_size", "GD_DRING_OFF_SLOT_SIZE"),
                         ("width", "GD_DRING_OFF_WIDTH"), ("height", "GD_DRING_OFF_HEIGHT")):
            got[key] = struct.unpack_from("<I", self._map, D[off])[0]
        want = {"magic": D["GD_DRING_MAGIC"], "version": D["GD_DRING_VERSION"],
                "header_size": D["GD_DRING_HEADER_SIZE"], "slot_count": D["GD_DRING_SLOTS"],
                "slot_size": D["GD_DRING_SLOT_SIZE"], "width": D["GD_DRING_WIDTH"],
                "height": D["GD_DRING_HEIGHT"]}
        bad = c_header.header_mismatch(got, want)
        if bad is not None:
            self.close()
            key, have, value = bad
            hint = " (no depth service has written it yet?)" if key == "magic" else ""
            raise DepthRingError(f"{self.path}: depth ring header {key} is {have:#x}, "
                                 f"depth_ring.h says {value:#x}{hint}")

    def last_seq(self) -> int:
        return self._sync.load(D["GD_DRING_OFF_LAST_SEQ"])

    def header_session(self) -> int:
        return self._sync.load(D["GD_DRING_OFF_SESSION"])

    def producer_pid(self) -> int:
        return int(struct.unpack_from("<I", self._map, D["GD_DRING_OFF_PRODUCER_PID"])[0])

    def _copy(self, n: int, session: int) -> DepthFrame | None:
        base = _slot_offset(n)
        size = D["GD_DRING_SLOT_SIZE"]
        buf = np.empty(size, np.uint8)
        result = self._sync.read(base + D["GD_DSLOT_OFF_SEQLOCK"], n, buf, base, size)
        if result == "torn":
            self.torn += 1
        if result != "ok" or self.header_session() != session:
            return None
        fields = dict(zip([f[2] for f in _SLOT_FIELDS],
                          struct.unpack_from(_SLOT_FORMAT, buf, D["GD_DSLOT_OFF_SEQ"]), strict=True))
        if fields["seq"] != n:
            return None
        fields.pop("reserved0")
        self.session = session  # the session of the last frame returned (wait() compares with it)
        h, w = D["GD_DRING_HEIGHT"], D["GD_DRING_WIDTH"]
        d0 = D["GD_DSLOT_OFF_DEPTH"]
        depth = buf[d0:d0 + D["GD_DRING_DEPTH_SIZE"]].view(np.float32)
        conf = buf[D["GD_DSLOT_OFF_CONF"]:D["GD_DSLOT_OFF_CONF"] + D["GD_DRING_CONF_SIZE"]]
        meta = DepthMeta(**{k: fields.pop(k) for k in _META_FIELDS})
        return DepthFrame(seq=fields["seq"], session=session, meta=meta, valid_pixels=fields["valid_pixels"],
                          depth=depth.reshape(h, w), confidence=conf.reshape(h, w))

    def read(self, seq: int) -> DepthFrame | None:
        """Depth frame ``seq`` of the current session, or None (not published yet, overwritten, torn)."""
        session = self.header_session()
        last = self.last_seq()
        if seq < 1 or seq > last or last - seq >= D["GD_DRING_SLOTS"]:
            return None
        return self._copy(seq, session)

    def latest(self) -> DepthFrame | None:
        """The newest whole depth frame, or None (none published yet, or torn on every retry)."""
        for _ in range(self.retries):
            session = self.header_session()
            n = self.last_seq()
            if n == 0:
                return None
            frame = self._copy(n, session)
            if frame is not None:
                return frame
        return None

    def wait(self, after_seq: int = 0, timeout_s: float = 1.0, poll_s: float = 0.001) -> DepthFrame | None:
        """The newest depth frame newer than ``after_seq`` (or of a new producer session), else None."""
        session0 = self.session
        deadline = time.monotonic() + timeout_s
        while True:
            last = self.last_seq()
            if last > 0 and (last > after_seq or self.header_session() != session0):
                frame = self.latest()
                if frame is not None:
                    return frame
            if time.monotonic() >= deadline:
                return None
            time.sleep(poll_s)

    def close(self) -> None:
        self._sync.close()
        with contextlib.suppress(BufferError):
            self._map.close()

    def __enter__(self) -> DepthRingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def unlink(path_or_name: str | os.PathLike[str] = DEFAULT_NAME) -> None:
    """Remove the ring's shared-memory object (tests; the service leaves it for its readers)."""
    Path(resolve_path(path_or_name)).unlink(missing_ok=True)
