"""How far each pixel of the network's depth is to be trusted: a per-pixel confidence for
``--method model``, the same quantity the fused decoder reports (:mod:`gatedepth.fused`).

confidence = P(|true - depth| < ``tolerance`` x depth), read from a table over two facts the runtime
knows at every pixel:

* whether the slices show laser signal there (max - min >= 55 DN, least squares' test): with it the
  network reads a measurement, without it only the ambient appearance and the range prior;
* how far the depth varies around the pixel: max / min over a ``window_px`` square, in bins of its
  log. Depth edges are where the network's answer is least sure; but a depth that does not vary at
  all is often the range prior's bound or the sky's far end, which are not sure either.

The table is counted on the simulated validation split with the network as the runtime decodes it
(range prior and refinement included): per cell, the fraction of pixels within the tolerance of
the dense ground truth, shrunk towards the overall fraction by ``prior_weight`` pixels. It ships as a
card (``models/quantized/depth_confidence.json``, built by ``gatedepth_train.depth_confidence``) bound
to one model file and one refinement: another decode (another network, ``--refine off``) gets no
confidence rather than a wrong one. Frames of another size than the range prior's are decoded
without the prior; there the table is only an approximation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gatedepth import MODELS_DIR
from gatedepth.card_file import read_card
from gatedepth.range_prior import unlit

DEPTH_CONFIDENCE = MODELS_DIR / "depth_confidence.json"
SIGNAL_ROWS = ("laser", "no laser")  # the table's rows
MAX_BINS = 127  # a cell index fits a uint8


class DepthConfidenceError(ValueError):
    """The confidence card is missing, corrupt or inconsistent; the message names the file and why."""


def window_extremes(depth: np.ndarray, window_px: int) -> tuple[np.ndarray, np.ndarray]:
    """(max, min) of a float32 image over the ``window_px`` square around each pixel, the border
    repeated (opencv's dilate and erode give the same values): separably, in NumPy alone, because
    the ECU's depth service has no opencv (release/gdflash/wheels.py)."""
    d = np.ascontiguousarray(depth, dtype=np.float32)
    r, (h, w) = window_px // 2, d.shape
    padded = np.pad(d, r, mode="edge")
    hi, lo = padded[:, :w].copy(), padded[:, :w].copy()  # along rows first, then along columns
    for i in range(1, window_px):
        np.maximum(hi, padded[:, i:i + w], out=hi)
        np.minimum(lo, padded[:, i:i + w], out=lo)
    top, bottom = hi[:h].copy(), lo[:h].copy()
    for i in range(1, window_px):
        np.maximum(top, hi[i:i + h], out=top)
        np.minimum(bottom, lo[i:i + h], out=bottom)
    return top, bottom


def edge_bins(depth: np.ndarray, window_px: int, edges_log: np.ndarray) -> np.ndarray:
    """(H, W) uint8: the bin of log(max / min) of the depth over the ``window_px`` square around each
    pixel (border repeated), ``edges_log`` the bins' inner edges (increasing): the number of edges
    at or below it. Depth must be > 0."""
    ratio, lo = window_extremes(depth, window_px)
    ratio /= lo
    out = np.zeros(ratio.shape, np.uint8)
    for edge in np.exp(edges_log).astype(np.float32):  # a few compares: faster than a search per pixel
        out += ratio >= edge
    return out


def cells(depth: np.ndarray, slices: np.ndarray, window_px: int, edges_log: np.ndarray,
          no_signal: np.ndarray | None = None) -> np.ndarray:
    """(H, W) uint8: each pixel's table cell, row (laser signal or not) x (len(edges_log) + 1) + edge
    bin. ``no_signal``: :func:`unlit` of the slices where the caller has it already."""
    out = edge_bins(depth, window_px, edges_log)
    row1 = unlit(slices) if no_signal is None else no_signal  # row 1: no laser signal
    np.add(out, np.uint8(len(edges_log) + 1), out=out, where=row1)
    return out


def shrunk_table(counts: np.ndarray, hits: np.ndarray, prior_weight: float) -> np.ndarray:
    """Per cell (hits + w p) / (counts + w), p the fraction over all cells: a cell with few pixels
    reads close to the overall fraction instead of 0 or 1."""
    counts, hits = np.asarray(counts, np.float64), np.asarray(hits, np.float64)
    p = hits.sum() / max(counts.sum(), 1.0)
    return (hits + prior_weight * p) / (counts + prior_weight)


class DepthConfidence:
    """``confidence(depth, slices)`` from a card; :meth:`load` checks it."""

    def __init__(self, card: dict, path: Path | str = "depth confidence card") -> None:
        self.card, self.path = card, Path(path)
        try:
            self.tolerance = float(card["tolerance"])
            self.window_px = int(card["window_px"])
            self.edges_log = np.asarray(card["edge_log_ratio"], dtype=np.float64)
            table = np.asarray(card["table"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise DepthConfidenceError(f"{self.path}: not a valid depth confidence card ({exc!r})") from exc
        n_bins = len(self.edges_log) + 1
        if self.edges_log.ndim != 1 or not np.all(np.isfinite(self.edges_log)) or \
                np.any(np.diff(self.edges_log) <= 0) or (self.edges_log.size and self.edges_log[0] <= 0):
            raise DepthConfidenceError(f"{self.path}: edge_log_ratio must be positive and increasing, "
                                       f"got {card['edge_log_ratio']}")
        if n_bins > MAX_BINS:
            raise DepthConfidenceError(f"{self.path}: {n_bins} edge bins, at most {MAX_BINS}")
        if list(card.get("rows", SIGNAL_ROWS)) != list(SIGNAL_ROWS):
            raise DepthConfidenceError(f"{self.path}: rows {card.get('rows')}, expected {list(SIGNAL_ROWS)}")
        if table.shape != (len(SIGNAL_ROWS), n_bins):
            raise DepthConfidenceError(f"{self.path}: table has shape {table.shape}, expected "
                                       f"({len(SIGNAL_ROWS)}, {n_bins}) (signal x edge bins)")
        if not (np.all(np.isfinite(table)) and table.min() >= 0.0 and table.max() <= 1.0):
            raise DepthConfidenceError(f"{self.path}: table entries must be probabilities in [0, 1]")
        if not (self.window_px >= 3 and self.window_px % 2 == 1):
            raise DepthConfidenceError(f"{self.path}: window_px must be odd and at least 3, "
                                       f"got {self.window_px}")
        if not (0.0 < self.tolerance < 1.0 and math.isfinite(self.tolerance)):
            raise DepthConfidenceError(f"{self.path}: tolerance must be in (0, 1), got {self.tolerance}")
        self.table = table.astype(np.float32).ravel()

    @classmethod
    def load(cls, path: Path = DEPTH_CONFIDENCE) -> DepthConfidence:
        path = Path(path)
        card = read_card(path, "depth confidence card", DepthConfidenceError)
        if not isinstance(card, dict):
            raise DepthConfidenceError(f"{path}: not a valid depth confidence card (not an object)")
        return cls(card, path)

    def binding_mismatch(self, model_sha256: str, refine_passes: list[dict]) -> str | None:
        """Why this table does not describe that decode (None if it does): ``refine_passes`` the
        decode's refinement passes (``RefineParams.as_dict``), [] for none."""
        if self.card.get("model_sha256") != model_sha256:
            return f"{self.path.name}: counted for another model file"
        if self.card.get("refine_passes") != refine_passes:
            return f"{self.path.name}: counted with another depth refinement than the decode's"
        return None

    def confidence(self, depth: np.ndarray, slices: np.ndarray, no_signal: np.ndarray | None = None
                   ) -> np.ndarray:
        """(H, W) float32 in [0, 1] for a finite, positive depth and its (3, H, W) raw slices
        (``no_signal``: :func:`unlit` of them where the caller has it already)."""
        d = np.asarray(depth)
        if d.ndim != 2 or np.shape(slices) != (3, *d.shape):
            raise DepthConfidenceError(f"depth confidence: depth {d.shape} and slices {np.shape(slices)} "
                                       "must be (H, W) and (3, H, W)")
        with np.errstate(divide="ignore", invalid="ignore"):  # a 0 (no estimate) lands in the top bin
            return np.take(self.table, cells(d, slices, self.window_px, self.edges_log, no_signal))
