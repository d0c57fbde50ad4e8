"""The rig's view of gatedd's frame ring (layout parsed from frame_ring.h), for checking it.

:class:`RingAuditor` polls every slot header (cheap: no pixels) often enough to see every
frame set the daemon publishes (8 slots = 266 ms of history at 30 Hz), so a test can assert
"every frame set, in order, no gap" independently of how slow the depth runtime is.
:meth:`RingView.copy_latest` is a seqlock read of the newest frame set's images (the protocol
of frame_ring.h), reporting torn reads instead of returning them.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatedepth import RING_HEADER
from gatedepth.rig.camera_proto import parse_defines


@dataclass(frozen=True)
class SlotMeta:
    seq: int
    vehicle_time_ns: int
    mono_time_ns: int
    config_id: int
    flags: int
    exposure_mono_ns: tuple[int, ...]
    gates: tuple[tuple[int, int, int, int], ...]
    session: int = 0


@dataclass
class FrameSetCopy:
    meta: SlotMeta
    images: np.ndarray  # (4, H, W) uint16
    read_host_ns: int = 0
    skipped: int = 0


class RingView:
    def __init__(self, path: Path, header: Path = RING_HEADER) -> None:
        self.d = parse_defines(header.read_text(), "GD_")
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_RDONLY)
        size = os.fstat(self._fd).st_size
        if size < self.d["GD_RING_TOTAL_SIZE"]:
            raise ValueError(f"{path}: {size} bytes, the ring needs {self.d['GD_RING_TOTAL_SIZE']}")
        self.map = mmap.mmap(self._fd, self.d["GD_RING_TOTAL_SIZE"], mmap.MAP_SHARED, mmap.PROT_READ)
        self.u64 = np.frombuffer(self.map, dtype="<u8")
        self.shape = (self.d["GD_RING_IMAGES"], self.d["GD_RING_HEIGHT"], self.d["GD_RING_WIDTH"])

    def _u64(self, off: int) -> int:
        return int(self.u64[off // 8])

    def ready(self) -> bool:
        return int.from_bytes(self.map[0:4], "little") == self.d["GD_RING_MAGIC"]

    @property
    def last_seq(self) -> int:
        return self._u64(self.d["GD_RING_OFF_LAST_SEQ"])

    @property
    def session(self) -> int:
        return self._u64(self.d["GD_RING_OFF_SESSION"])

    def slot_offset(self, n: int) -> int:
        d = self.d
        return d["GD_RING_HEADER_SIZE"] + ((n - 1) % d["GD_RING_SLOTS"]) * d["GD_RING_SLOT_SIZE"]

    def _meta(self, base: int) -> SlotMeta:
        d = self.d
        raw = bytes(self.map[base:base + d["GD_SLOT_OFF_GATES"] + 48])
        i64 = np.frombuffer(raw[:d["GD_SLOT_OFF_GATES"]], dtype="<i8")
        u32 = np.frombuffer(raw, dtype="<u4")
        g = u32[d["GD_SLOT_OFF_GATES"] // 4: d["GD_SLOT_OFF_GATES"] // 4 + 12].reshape(3, 4)
        e0 = d["GD_SLOT_OFF_EXPOSURE_MONO_NS"] // 8
        return SlotMeta(
            seq=int(i64[d["GD_SLOT_OFF_FRAME_SEQ"] // 8]),
            vehicle_time_ns=int(i64[d["GD_SLOT_OFF_VEHICLE_TIME_NS"] // 8]),
            mono_time_ns=int(i64[d["GD_SLOT_OFF_MONO_TIME_NS"] // 8]),
            config_id=int(u32[d["GD_SLOT_OFF_CONFIG_ID"] // 4]), flags=int(u32[d["GD_SLOT_OFF_FLAGS"] // 4]),
            exposure_mono_ns=tuple(int(x) for x in i64[e0:e0 + 4]),
            gates=tuple(tuple(int(v) for v in row) for row in g),  # type: ignore[misc]
        )

    def read_meta(self, n: int) -> SlotMeta | None:
        """The header of frame set n if its slot holds n, whole (seqlock), else None."""
        base = self.slot_offset(n)
        s1 = self._u64(base)
        if s1 != 2 * n:
            return None
        meta = self._meta(base)
        if self._u64(base) != s1:
            return None
        return meta

    def copy_latest(self, after: int = 0) -> tuple[FrameSetCopy | None, bool]:
        """(newest frame set newer than ``after`` or None, torn): copies its images under the seqlock."""
        n = self.last_seq
        if n <= after or n == 0:
            return None, False
        base = self.slot_offset(n)
        s1 = self._u64(base)
        if s1 != 2 * n:
            return None, True  # already being overwritten
        meta = self._meta(base)
        off = base + self.d["GD_SLOT_OFF_IMAGES"]
        count = int(np.prod(self.shape))
        images = np.frombuffer(self.map, dtype="<u2", count=count, offset=off).reshape(self.shape).copy()
        if self._u64(base) != s1:
            return None, True
        return FrameSetCopy(meta=meta, images=images, read_host_ns=time.monotonic_ns()), False

    def close(self) -> None:
        self.u64 = np.empty(0, dtype="<u8")
        with contextlib.suppress(BufferError):  # a numpy view still alive: the map goes with the process
            self.map.close()
        os.close(self._fd)


@dataclass
class AuditLog:
    metas: dict[tuple[int, int], SlotMeta] = field(default_factory=dict)  # (session, seq) -> meta
    first_seen_host_ns: dict[tuple[int, int], int] = field(default_factory=dict)
    sessions: list[int] = field(default_factory=list)
    regressions: list[tuple[int, int]] = field(default_factory=list)  # (previous last_seq, new) same session
    missed: int = 0  # announced by last_seq but never whole in their slot (see missed_detail)
    lapped: int = 0  # overwritten before the auditor polled (host hiccup > 7 frame periods)
    missed_detail: list[tuple[int, int, int]] = field(default_factory=list)  # (seq, slot seqlock, last_seq)


class RingAuditor:
    """Thread polling the ring's headers; see the module docstring."""

    def __init__(self, view: RingView, period_s: float = 0.01) -> None:
        self.view = view
        self.period = period_s
        self.log = AuditLog()
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ring-audit", daemon=True)

    def start(self) -> RingAuditor:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)

    def _run(self) -> None:
        v = self.view
        last = 0
        session = None
        slots = v.d["GD_RING_SLOTS"]
        while not self._stop.is_set():
            if v.ready():
                s = v.session
                n = v.last_seq
                now = time.monotonic_ns()
                with self.lock:
                    if s != session:
                        session = s
                        self.log.sessions.append(s)
                        # What was published before we looked is history, not a miss (and the
                        # oldest slot may already be being overwritten).
                        last = max(0, n - slots + 1)
                    elif n < last:
                        self.log.regressions.append((last, n))
                    for m in range(max(last + 1, n - slots + 1, 1), n + 1):
                        meta = v.read_meta(m)
                        if meta is None:
                            lock = v._u64(v.slot_offset(m))
                            if lock >= 2 * (m + slots) - 1:
                                self.log.lapped += 1  # overwritten before we looked: our miss
                            else:
                                self.log.missed += 1  # never published whole: the daemon's gap
                                self.log.missed_detail.append((m, lock, n))
                            continue
                        if (s, m) not in self.log.metas:
                            self.log.metas[(s, m)] = SlotMeta(**{**meta.__dict__, "session": s})
                            self.log.first_seen_host_ns[(s, m)] = now
                    if n - last > slots:
                        self.log.missed += n - last - slots
                    last = max(last, n)
            self._stop.wait(self.period)

    def seqs(self, session: int | None = None) -> list[int]:
        """Frame-set numbers seen in ``session`` (default: the latest)."""
        with self.lock:
            if session is None:
                session = self.log.sessions[-1] if self.log.sessions else 0
            return sorted(n for (s, n) in self.log.metas if s == session)

    def meta(self, n: int, session: int | None = None) -> SlotMeta | None:
        with self.lock:
            if session is None:
                session = self.log.sessions[-1] if self.log.sessions else 0
            return self.log.metas.get((session, n))
