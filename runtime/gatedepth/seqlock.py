"""Acquire/release access to the shared-memory rings' seqlocks (``firmware/include/gatedepth/seqlock.h``).

Python has no atomics, so reads of a ring that another process writes need the memory ordering
from somewhere. :class:`CSeqlock` calls ``libgdseqlock.so`` (``firmware/src/seqlock.c``, built by
``make firmware``, loaded with ctypes): acquire loads of the lock and header words, the slot copy
between two lock loads with an acquire fence before the second, release stores for a writer. That
is what makes the readers correct on the ECU's aarch64, where loads may be reordered.

:class:`X86Seqlock` is a pure-Python path, used only where the library is missing and only on
x86-64: there the CPU keeps loads in order with older loads and stores in order with older stores
(TSO), an aligned 8-byte access (``memoryview.cast("Q")``) is one instruction and so single-copy
atomic, and no compiler sees across the interpreter's calls. On any other CPU without the library
:func:`for_buffer` raises :class:`SeqlockUnavailable`.

The library is looked up in ``$GATEDEPTH_SEQLOCK_LIB``, then ``<root>/lib/libgdseqlock.so`` (an
installed slot), then ``<root>/build/firmware/<machine>/libgdseqlock.so`` (a source tree).
``GATEDEPTH_SEQLOCK_LIB=python`` forces the pure-Python path (x86-64 only; tests).
"""

from __future__ import annotations

import ctypes
import errno
import mmap
import os
import platform
from functools import lru_cache
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from gatedepth import native

LIB_NAME = "libgdseqlock.so"
ENV = "GATEDEPTH_SEQLOCK_LIB"
X86_64 = ("x86_64", "AMD64")

ReadResult = Literal["ok", "moved", "torn"]  # whole copy | slot not holding item n | lapped during the copy
Mapping = mmap.mmap | np.ndarray  # a ring's shared mapping (or, in tests, any 8-aligned buffer)


class SeqlockUnavailable(RuntimeError):
    """No libgdseqlock.so and a CPU where the pure-Python path would not be correct."""


class Seqlock(Protocol):
    backend: str

    def load(self, off: int) -> int:
        """Acquire load of the u64 at byte offset ``off`` (8-aligned)."""
        ...

    def store(self, off: int, value: int) -> None:
        """Release store of the u64 at ``off`` (writable mappings only)."""
        ...

    def read(self, lock_off: int, n: int, dst: np.ndarray, src_off: int, length: int) -> ReadResult:
        """Copy ``length`` bytes at ``src_off`` into ``dst`` (uint8, C-contiguous) under the lock."""
        ...

    def check(self, lock_off: int, n: int) -> bool:
        """The slot still holds item n, after every read of it made before this call."""
        ...

    def write_begin(self, lock_off: int, n: int) -> None:
        ...

    def write_end(self, lock_off: int, n: int, last_off: int | None) -> None:
        ...

    def close(self) -> None:
        """Drop the references to the mapping (it can only be closed after this)."""
        ...


def library_candidates() -> list[Path]:
    return native.library_candidates(LIB_NAME, ENV)


@lru_cache(maxsize=4)
def _load_library(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path), use_errno=True)
    u64, vp = ctypes.c_uint64, ctypes.c_void_p
    lib.gd_seqlock_load.argtypes, lib.gd_seqlock_load.restype = [vp], u64
    lib.gd_seqlock_store.argtypes, lib.gd_seqlock_store.restype = [vp, u64], None
    lib.gd_seqlock_read.argtypes = [vp, u64, vp, vp, ctypes.c_size_t]
    lib.gd_seqlock_read.restype = ctypes.c_int
    lib.gd_seqlock_check.argtypes, lib.gd_seqlock_check.restype = [vp, u64], ctypes.c_int
    lib.gd_seqlock_write_begin.argtypes, lib.gd_seqlock_write_begin.restype = [vp, u64], None
    lib.gd_seqlock_write_end.argtypes, lib.gd_seqlock_write_end.restype = [vp, u64, vp], None
    return lib


def find_library() -> Path | None:
    return native.find_library(LIB_NAME, ENV)


class CSeqlock:
    """The seqlock through libgdseqlock.so on one mapping (kept alive by ``self._arr``)."""

    backend = "c"

    def __init__(self, buf: Mapping, lib_path: Path) -> None:
        self._lib = _load_library(lib_path)
        self.lib_path = lib_path
        self._arr = np.frombuffer(buf, np.uint8)
        self._base = int(self._arr.ctypes.data)
        self._size = self._arr.size

    def _addr(self, off: int, length: int = 8) -> int:
        if off < 0 or off + length > self._size:
            raise IndexError(f"offset {off}+{length} outside the {self._size}-byte mapping")
        return self._base + off

    def load(self, off: int) -> int:
        return int(self._lib.gd_seqlock_load(self._addr(off)))

    def store(self, off: int, value: int) -> None:
        self._lib.gd_seqlock_store(self._addr(off), value)

    def read(self, lock_off: int, n: int, dst: np.ndarray, src_off: int, length: int) -> ReadResult:
        if dst.dtype != np.uint8 or not dst.flags.c_contiguous or dst.size < length:
            raise ValueError("dst must be a C-contiguous uint8 array of at least length bytes")
        src = self._addr(src_off, length)
        rc = self._lib.gd_seqlock_read(self._addr(lock_off), n, dst.ctypes.data, src, length)
        if rc == 0:
            return "ok"
        err = ctypes.get_errno()
        if err == errno.ESTALE:
            return "torn"
        if err == errno.EAGAIN:
            return "moved"
        raise OSError(err, f"gd_seqlock_read: {os.strerror(err)}")

    def check(self, lock_off: int, n: int) -> bool:
        return bool(self._lib.gd_seqlock_check(self._addr(lock_off), n))

    def write_begin(self, lock_off: int, n: int) -> None:
        self._lib.gd_seqlock_write_begin(self._addr(lock_off), n)

    def write_end(self, lock_off: int, n: int, last_off: int | None) -> None:
        last = None if last_off is None else self._addr(last_off)
        self._lib.gd_seqlock_write_end(self._addr(lock_off), n, last)

    def close(self) -> None:
        self._arr = np.empty(0, np.uint8)
        self._base, self._size = 0, 0


class X86Seqlock:
    """Pure-Python seqlock, correct on x86-64 only (module docstring): plain aligned 8-byte accesses."""

    backend = "python-x86"

    def __init__(self, buf: Mapping) -> None:
        if platform.machine() not in X86_64:
            raise SeqlockUnavailable(f"the pure-Python seqlock relies on x86 store ordering; this CPU is "
                                     f"{platform.machine()}: build {LIB_NAME} (make firmware) or set ${ENV}")
        self._arr = np.frombuffer(buf, np.uint8)
        self._q = memoryview(buf).cast("B").cast("Q")

    def load(self, off: int) -> int:
        return int(self._q[off // 8])

    def store(self, off: int, value: int) -> None:
        self._q[off // 8] = value

    def read(self, lock_off: int, n: int, dst: np.ndarray, src_off: int, length: int) -> ReadResult:
        s1 = self._q[lock_off // 8]
        if n == 0 or s1 != 2 * n:
            return "moved"
        np.copyto(dst[:length], self._arr[src_off:src_off + length])
        return "ok" if self._q[lock_off // 8] == s1 else "torn"

    def check(self, lock_off: int, n: int) -> bool:
        return n != 0 and self._q[lock_off // 8] == 2 * n

    def write_begin(self, lock_off: int, n: int) -> None:
        self._q[lock_off // 8] = 2 * n - 1

    def write_end(self, lock_off: int, n: int, last_off: int | None) -> None:
        self._q[lock_off // 8] = 2 * n
        if last_off is not None:
            self._q[last_off // 8] = n

    def close(self) -> None:
        self._q.release()
        self._arr = np.empty(0, np.uint8)


def for_buffer(buf: Mapping) -> CSeqlock | X86Seqlock:
    """The seqlock for one mapping: the C library where found, else the x86-64 pure-Python path."""
    lib = find_library()
    if lib is not None:
        return CSeqlock(buf, lib)
    if os.environ.get(ENV) not in (None, "", "python"):
        raise SeqlockUnavailable(f"${ENV}={os.environ[ENV]}: no such file")
    return X86Seqlock(buf)
