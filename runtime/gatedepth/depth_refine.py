"""Depth edges moved onto the slices' edges: a guided weighted median of the network's depth.

A network's depth crosses an object's outline over several pixels, in values that belong to neither
side. The slices show the outline sharply: the object's ambient light and laser return differ from
the background's. So each pixel's depth becomes the weighted median of the depths in a
``(2 radius / step + 1)``-square around it, every neighbour weighted by a Gaussian of the
distance between its three raw slice values and the pixel's own (width ``sigma_dn``). Neighbours
that look like the pixel decide, and the answer is always one of their depths: no new values are
made up across the edge. Where the neighbours' depths are all within ``flat_ratio`` of each other
(a smooth surface) the depth is kept as it is; that is most pixels, and the cost is the rest's.

A refinement is one or more such passes, applied in turn: a coarse window first moves wide blurred
outlines, a fine one then settles them. The passes are chosen on the simulated validation split by
``gatedepth_train.depth_refine`` and ship as a card (``models/quantized/depth_refine.json``: the
passes, the validation table they were chosen by, the test and real-frame rows).
``libgdrefine.so`` (``firmware/src/depth_refine.c``) computes a pass; :func:`refine_numpy` is the
same computation in NumPy (integer weights from one table, so both give the same depth bit for
bit), used where the library is missing.
"""

from __future__ import annotations

import ctypes
import errno
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from gatedepth import MODELS_DIR, native
from gatedepth.card_file import read_card

DEPTH_REFINE = MODELS_DIR / "depth_refine.json"
LIB_NAME = "libgdrefine.so"
ENV = "GATEDEPTH_REFINE_LIB"
MAX_TAPS = 289  # GD_REFINE_MAX_TAPS (depth_refine.h; a test keeps them equal)
MAX_THREADS = 16  # GD_REFINE_MAX_THREADS
WEIGHT_ONE = 1 << 16  # a neighbour that looks exactly like the pixel (at most GD_REFINE_WEIGHT_MAX)
MAX_WEIGHTS = 1024  # table entries: the squared DN distance is binned so the Gaussian's tail fits
MAX_PASSES = 4  # a card asking for more is refused rather than run for seconds per frame


class DepthRefineError(ValueError):
    """Bad refinement parameters or card, bad input, or an unusable library; the message says which."""


@dataclass(frozen=True)
class RefineParams:
    radius: int = 8
    step: int = 2
    sigma_dn: float = 20.0
    flat_ratio: float = 1.05

    def __post_init__(self) -> None:
        if self.step < 1 or self.radius < 0 or self.radius % self.step:
            raise DepthRefineError(f"depth refine: step {self.step} must be >= 1 and divide radius "
                                   f"{self.radius}")
        if (2 * (self.radius // self.step) + 1) ** 2 > MAX_TAPS:
            raise DepthRefineError(f"depth refine: radius {self.radius} / step {self.step} gives more than "
                                   f"{MAX_TAPS} neighbours")
        if not (self.sigma_dn > 0 and math.isfinite(self.sigma_dn)):
            raise DepthRefineError(f"depth refine: sigma_dn {self.sigma_dn} must be finite and > 0")
        if not self.flat_ratio >= 1.0:
            raise DepthRefineError(f"depth refine: flat_ratio {self.flat_ratio} must be >= 1")

    def offsets(self) -> list[int]:
        return list(range(-self.radius, self.radius + 1, self.step))

    def weight_table(self) -> tuple[np.ndarray, int]:
        """(weights uint32, shift): a neighbour at squared DN distance d2 weighs ``weights[d2 >> shift]``
        (0 beyond the table), ``round(WEIGHT_ONE * exp(-d2' / (2 sigma^2)))`` at its bin's start d2'."""
        two_s2 = 2.0 * self.sigma_dn * self.sigma_dn
        zero_from = two_s2 * math.log(2.0 * WEIGHT_ONE)  # where the weight rounds to 0
        shift = max(0, math.ceil(math.log2(max(zero_from / MAX_WEIGHTS, 1.0))))
        n = min(MAX_WEIGHTS, int(zero_from) // (1 << shift) + 1)
        start = np.arange(n, dtype=np.float64) * (1 << shift)
        weights = np.rint(WEIGHT_ONE * np.exp(-start / two_s2)).astype(np.uint32)
        return weights, shift

    def as_dict(self) -> dict:
        return {"radius": self.radius, "step": self.step, "sigma_dn": self.sigma_dn,
                "flat_ratio": self.flat_ratio}


Passes = tuple[RefineParams, ...]


def passes_of(params: RefineParams | Sequence[RefineParams]) -> Passes:
    """One pass or several, as a non-empty tuple."""
    out = (params,) if isinstance(params, RefineParams) else tuple(params)
    if not out or not all(isinstance(p, RefineParams) for p in out):
        raise DepthRefineError(f"depth refine: passes must be one or more RefineParams, got {params!r}")
    if len(out) > MAX_PASSES:
        raise DepthRefineError(f"depth refine: {len(out)} passes, at most {MAX_PASSES}")
    return out


def describe(passes: Passes) -> str:
    """``16/8 then 8/4 px, sigma 20 DN``: each pass's radius / step, and the Gaussian widths."""
    sigmas = sorted({p.sigma_dn for p in passes})
    return (" then ".join(f"{p.radius}/{p.step}" for p in passes) + " px, sigma "
            + "/".join(f"{s:g}" for s in sigmas) + " DN")


def _check(depth: np.ndarray, slices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.ascontiguousarray(depth, dtype=np.float32)
    s = np.ascontiguousarray(slices, dtype=np.uint16)
    if d.ndim != 2 or d.size == 0:
        raise DepthRefineError(f"depth refine: depth must be (H, W), got shape {d.shape}")
    if s.shape != (3, *d.shape):
        raise DepthRefineError(f"depth refine: slices must be (3, {d.shape[0]}, {d.shape[1]}), got {s.shape}")
    if not (np.isfinite(d).all() and (d > 0).all()):
        raise DepthRefineError("depth refine: depth must be finite and positive everywhere")
    return d, s


def refine_numpy(depth: np.ndarray, slices: np.ndarray, params: RefineParams) -> np.ndarray:
    """The guided weighted median (module docstring) in NumPy: the reference for the C library."""
    d, s = _check(depth, slices)
    h, w = d.shape
    r = params.radius
    offs = params.offsets()
    pad_d = np.pad(d, r, mode="edge")
    lo, hi = d.copy(), d.copy()
    for dy in offs:
        for dx in offs:
            nb = pad_d[r + dy:r + dy + h, r + dx:r + dx + w]
            np.minimum(lo, nb, out=lo)
            np.maximum(hi, nb, out=hi)
    ys, xs = np.nonzero(hi > lo * np.float32(params.flat_ratio))
    out = d.copy()
    if ys.size == 0:
        return out
    weights, shift = params.weight_table()
    table = np.concatenate([weights.astype(np.uint64), np.zeros(1, np.uint64)])  # last: beyond the table
    g = s[:, ys, xs].astype(np.int64)
    taps_d = np.empty((ys.size, len(offs) ** 2), np.float32)
    taps_w = np.empty(taps_d.shape, np.uint64)
    k = 0
    for dy in offs:
        yy = np.clip(ys + dy, 0, h - 1)
        for dx in offs:
            xx = np.clip(xs + dx, 0, w - 1)
            taps_d[:, k] = d[yy, xx]
            d2 = ((s[:, yy, xx].astype(np.int64) - g) ** 2).sum(axis=0) >> shift
            taps_w[:, k] = table[np.minimum(d2, len(weights))]
            k += 1
    order = np.argsort(taps_d, axis=1, kind="stable")
    sd = np.take_along_axis(taps_d, order, axis=1)
    cum = np.cumsum(np.take_along_axis(taps_w, order, axis=1), axis=1)
    first = np.argmax(2 * cum >= cum[:, -1:], axis=1)
    out[ys, xs] = sd[np.arange(ys.size), first]
    return out


class _Params(ctypes.Structure):
    """Mirror of ``struct gd_refine_params`` (depth_refine.h); its size is checked against the C one."""

    _fields_ = [("radius", ctypes.c_int32), ("step", ctypes.c_int32), ("shift", ctypes.c_int32),
                ("n_weights", ctypes.c_int32), ("flat_ratio", ctypes.c_float), ("threads", ctypes.c_int32)]


def find_library() -> Path | None:
    return native.find_library(LIB_NAME, ENV)


@lru_cache(maxsize=4)
def _load_library(path: Path) -> ctypes.CDLL:
    vp = ctypes.c_void_p
    return native.load_checked(
        path, LIB_NAME,
        {"gd_refine_depth": ([vp, vp, ctypes.c_size_t, ctypes.c_size_t, vp, vp, vp], ctypes.c_int)},
        "gd_refine_params_size", "struct gd_refine_params", _Params, DepthRefineError)


def load_params(path: Path = DEPTH_REFINE) -> tuple[Passes, dict]:
    """The passes (in order) and the whole card; DepthRefineError naming the file if it is missing or bad."""
    path = Path(path)
    card = read_card(path, "depth refinement card", DepthRefineError)
    try:
        passes = passes_of([RefineParams(int(p["radius"]), int(p["step"]), float(p["sigma_dn"]),
                                         float(p["flat_ratio"])) for p in card["passes"]])
    except (KeyError, TypeError, ValueError) as exc:
        raise DepthRefineError(f"{path}: not a valid depth refinement card ({exc!r})") from exc
    return passes, card


class DepthRefiner:
    """``refine(depth, slices)``: every pass in turn, through ``libgdrefine.so`` where it is found, else
    :func:`refine_numpy`."""

    def __init__(self, passes: RefineParams | Sequence[RefineParams], threads: int = 1,
                 lib_path: Path | None = None, use_library: bool = True) -> None:
        """``threads``: rows shared out over this many (0 = all cores); the depth does not depend on it."""
        self.passes = passes_of(passes)
        self.threads = max(1, min((os.cpu_count() or 1) if threads == 0 else threads, MAX_THREADS))
        tables = [p.weight_table() for p in self.passes]
        path = (lib_path or find_library()) if use_library else None
        self.lib = _load_library(path) if path is not None else None
        self.note = (f"guided median {describe(self.passes)}, "
                     + (f"in {path}" if path is not None else f"in NumPy ({LIB_NAME} not found)"))
        # per pass: its weight table and the C struct that describes it
        self._c = [(weights, _Params(p.radius, p.step, shift, len(weights), p.flat_ratio, self.threads))
                   for p, (weights, shift) in zip(self.passes, tables, strict=True)]

    def refine(self, depth: np.ndarray, slices: np.ndarray) -> np.ndarray:
        d, s = _check(depth, slices)
        for p, (weights, c_params) in zip(self.passes, self._c, strict=True):
            d = refine_numpy(d, s, p) if self.lib is None else self._refine_c(d, s, weights, c_params)
        return d

    def _refine_c(self, d: np.ndarray, s: np.ndarray, weights: np.ndarray, c_params: _Params) -> np.ndarray:
        out = np.empty_like(d)
        assert self.lib is not None
        rc = self.lib.gd_refine_depth(d.ctypes.data, s.ctypes.data, d.shape[0], d.shape[1],
                                      ctypes.addressof(c_params), weights.ctypes.data, out.ctypes.data)
        if rc != 0:
            err = ctypes.get_errno()
            why = " (parameters or weights not valid)" if err == errno.EINVAL else ""
            raise DepthRefineError(f"gd_refine_depth: {os.strerror(err) if err else 'failed'}{why}")
        return out
