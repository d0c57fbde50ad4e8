"""Depth from the shipped INT8 Gated2Depth generator with onnxruntime (no torch needed).

The ONNX file is only trusted together with its model card (``<model>.json`` beside it): the card
names the file's sha256, the gate configuration and calibration id the network was trained for,
and the preprocessing. A missing or corrupt file is refused; frames taken with other gate settings
raise :class:`GateMismatchError` so that callers fall back to least squares instead of producing
plausible-looking wrong depth. The preprocessing functions here are the ones training uses.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from gatedepth import MODELS_DIR
from gatedepth.card_file import card_mismatch, card_path_for
from gatedepth.depth_confidence import DEPTH_CONFIDENCE, DepthConfidence, DepthConfidenceError
from gatedepth.depth_refine import DEPTH_REFINE, DepthRefineError, DepthRefiner, RefineParams, load_params
from gatedepth.gated_input import (
    INPUT_NAME,
    LIB_NAME,
    GatedInputError,
    NativeInput,
    find_library,
    read_tables,
)
from gatedepth.gates import GateConfig
from gatedepth.range_prior import RANGE_PRIOR, RangePrior, RangePriorError, unlit

FULL_SCALE_DN = 1023.0
PAPER_MODEL = MODELS_DIR / "gated2depth_paper_int8.onnx"
REALTIME_MODEL = MODELS_DIR / "gated2depth_realtime_int8.onnx"
DEFAULT_MODEL = REALTIME_MODEL  # the best on the real frame with lidar (with the range prior)
# The probe frame set a running system decodes once before it calls a model ready: small (a few
# seconds on an emulated ECU, milliseconds on the real one) and a multiple of every model's stride.
PROBE_SHAPE = (64, 128)


class ModelError(RuntimeError):
    """The model cannot be used (base class of the specific errors below)."""


class ModelIntegrityError(ModelError):
    """Model file or card missing, unreadable, or not the file the card describes (sha256)."""


class GateMismatchError(ModelError):
    """The frames' gate settings are not the ones the model was trained for."""


def ambient_dark_level(dark: np.ndarray) -> float:
    """The ambient exposure's dark level from dark levels of slices 0..2 and the ambient exposure
    (a 3-vector: the ambient exposure shares slice 0's)."""
    return float(dark[3] if dark.size == 4 else dark[0])


def normalise(slices: np.ndarray, ambient: np.ndarray | None, dark_levels: np.ndarray) -> np.ndarray:
    """(3,H,W) uint16 slices -> (3,H,W) float32 network input.

    ``dark_levels``: slices 0..2 and the ambient exposure (a 3-vector means the ambient exposure
    shares slice 0's). Each slice loses its dark level; with an ambient exposure (laser off) the
    ambient light above its own dark level is subtracted too. Then /1023 (10-bit full scale), as in
    the paper. Small negative values from noise are kept (clipping them would bias dark regions).
    """
    s = np.asarray(slices)
    if s.ndim != 3 or s.shape[0] != 3:
        raise ValueError(f"slices must be (3, H, W), got shape {s.shape}")
    dark = np.asarray(dark_levels, dtype=np.float32).ravel()
    if dark.size not in (3, 4):
        raise ValueError(f"dark_levels must hold 3 or 4 values, got {dark.size}")
    # In place into one float32 buffer (the same float32 operations as (s - dark) - (a - dark_a)):
    # this runs on every frame set of the depth service.
    x = np.subtract(s, dark[:3].reshape(3, 1, 1), dtype=np.float32)
    if ambient is not None:
        a = np.asarray(ambient)
        if a.shape != s.shape[1:]:
            raise ValueError(f"ambient must be {s.shape[1:]} like the slices, got {a.shape}")
        x -= np.subtract(a, np.float32(ambient_dark_level(dark)), dtype=np.float32)[None]
    x /= FULL_SCALE_DN
    return np.clip(x, -0.1, 1.0, out=x)


def pad_to_stride(x: np.ndarray, stride: int, axes: tuple[int, int] = (-2, -1)) -> np.ndarray:
    """Pad the H and W ``axes`` (default (..., H, W)) at the bottom/right by edge replication to a
    multiple of ``stride``."""
    pad = [(0, 0)] * x.ndim
    for a in axes:
        pad[a] = (0, (-x.shape[a]) % stride)
    if not any(after for _, after in pad):
        return x
    return np.pad(x, pad, mode="edge")


@dataclass(frozen=True)
class ModelCard:
    """The machine-readable part of a model card (``<model>.json``)."""

    name: str
    sha256: str
    calibration_id: str
    gates: GateConfig
    dark_levels: tuple[float, ...]  # slices 0..2 and the ambient exposure
    stride: int
    min_depth_m: float
    max_depth_m: float
    raw: dict

    @classmethod
    def load(cls, path: Path) -> ModelCard:
        try:
            raw = json.loads(Path(path).read_text())
            return cls(
                name=str(raw["name"]), sha256=str(raw["sha256"]).lower(),
                calibration_id=str(raw["calibration_id"]), gates=GateConfig.from_dict(raw["gates"]),
                dark_levels=tuple(float(d) for d in raw["dark_levels"]),  # type: ignore[arg-type]
                stride=int(raw["stride"]), min_depth_m=float(raw["output"]["min_depth_m"]),
                max_depth_m=float(raw["output"]["max_depth_m"]), raw=raw)
        except FileNotFoundError as exc:
            raise ModelIntegrityError(f"{path}: model card missing") from exc
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ModelIntegrityError(f"{path}: not a valid model card ({exc!r})") from exc


T = TypeVar("T")


def load_beside(path: Path | str, load: Callable[[Path], T], error: type[Exception],
                missing: str) -> tuple[T | None, str]:
    """A file that shapes the model's decode (range prior, refinement card, confidence card):
    (what ``load`` reads, "") where it is there; (None, "PATH: missing, ``missing``") where it is
    not, so that the decode goes on without it; ModelIntegrityError where ``load`` refuses it
    (``error``): a damaged file is never taken for a missing one."""
    path = Path(path)
    if not path.exists():
        return None, f"{path}: missing, {missing}"
    try:
        return load(path), ""
    except error as exc:
        raise ModelIntegrityError(str(exc)) from exc


def check_frame_sets(dark_levels: tuple[float, ...],
                     shape: tuple[int, int] = PROBE_SHAPE) -> list[np.ndarray]:
    """(4, H, W) uint16 frame sets on which a faster path must equal the full graph: the probe, and
    random levels from 0 to full scale in each slice and the ambient exposure (some all dark, some
    all saturated)."""
    rng = np.random.default_rng(20261223)
    levels = rng.integers(0, 1024, size=(4, *shape))
    levels[:, :4] = 0  # all dark: the ratios' 0 / 0
    levels[:, 4:8] = 1023
    return [probe_frame_set(dark_levels, shape), levels.astype(np.uint16)]


class ModelSelfTestError(ModelError):
    """The model loads but does not produce valid depth on the probe frame set."""


def probe_frame_set(dark_levels: tuple[float, ...], shape: tuple[int, int] = PROBE_SHAPE) -> np.ndarray:
    """(4, H, W) uint16: three slices with laser return whose balance moves from slice 0 (left) to
    slice 2 (right) and grows from top to bottom, over an ambient exposure at its dark level."""
    h, w = shape
    col = np.linspace(0.0, 1.0, w)[None, :]
    row = np.linspace(40.0, 400.0, h)[:, None]
    weights = (np.clip(1 - 2 * col, 0, 1), 1 - np.abs(2 * col - 1), np.clip(2 * col - 1, 0, 1))
    dark = list(dark_levels) + [dark_levels[0]] * (4 - len(dark_levels))
    planes = [dark[i] + row * (0.1 + wt) for i, wt in enumerate(weights)] + [np.full((h, w), dark[3])]
    return np.rint(np.stack(planes)).clip(0, 1023).astype(np.uint16)


class ModelDecoder:
    """Decode depth with an INT8 (or FP32) ONNX generator bound to one gate configuration."""

    name = "model"

    def __init__(self, model_path: Path | None = None, threads: int = 0, spin: bool = True,
                 range_prior: RangePrior | Path | None = RANGE_PRIOR, fast_graph: str = "now",
                 on_fast_graph: Callable[[str], None] | None = None,
                 refine: RefineParams | Sequence[RefineParams] | Path | None = DEPTH_REFINE,
                 confidence: Path | None = DEPTH_CONFIDENCE) -> None:
        """``threads``: onnxruntime intra-op threads (0 = all cores). ``spin``: let them busy-wait
        between runs (onnxruntime's default); turn it off when other work shares the cores right
        after each run (the fused decoder's per-pixel fit), or the waiting threads steal their time.
        ``range_prior``: clips the depth of pixels without laser signal into their position's range
        (:mod:`gatedepth.range_prior`; default the shipped one, None = the network's answer alone).
        A corrupt prior is refused; a missing one, or one built for another calibration, means the
        network alone (``range_prior_note`` says why).
        ``refine``: then moves depth edges onto the slices' edges (:mod:`gatedepth.depth_refine`;
        a card, one pass or several; default the shipped card, None = not), on ``threads`` threads;
        onnxruntime's then do not spin. A corrupt card is refused, a missing one means no refinement
        (``refine_note``).
        ``confidence``: the card :meth:`decode_with_confidence` reads its per-pixel confidence from
        (:mod:`gatedepth.depth_confidence`; None = no confidence). A corrupt card is refused; a
        missing one, or one counted for another model or refinement, means no confidence
        (``confidence_note``).
        ``fast_graph``: build the faster equivalent graph (:meth:`network_depth`) "now", in the
        "background" (it decodes on the graph as shipped until the faster one is checked; importing
        onnx alone takes 0.6 s on the host, far longer on an emulated ECU), "deferred" (in the
        background once :meth:`start_fast_graph` is called: a service answers with its first depth
        frame before it spends a core on this), or "off". ``on_fast_graph`` is called with
        ``graph_note`` once that is settled."""
        import onnxruntime as ort

        from gatedepth.ort_options import session_options

        if fast_graph not in ("now", "background", "deferred", "off"):
            raise ValueError(f"fast_graph must be now, background, deferred or off, got {fast_graph!r}")

        self.model_path = Path(model_path) if model_path is not None else DEFAULT_MODEL
        self.card = ModelCard.load(card_path_for(self.model_path))
        try:
            data = self.model_path.read_bytes()
        except OSError as exc:
            raise ModelIntegrityError(f"{self.model_path}: cannot read model file ({exc.strerror})") from exc
        why = card_mismatch(self.model_path, data, self.card.sha256, card="model card")
        if why is not None:
            raise ModelIntegrityError(f"{why}; the file is corrupt or was replaced without a new card — "
                                      "refusing to load it")
        self.refiner, self.refine_note = self._refiner(refine, threads)
        self.confidence, self.confidence_note = self._confidence(confidence)
        # exact INT8 on every CPU (gatedepth.ort_options); the refinement's threads run right after
        # each network run, so onnxruntime's must not spin then
        opts = session_options(threads, spin and self.refiner is None, model=data)
        try:
            self.session = ort.InferenceSession(data, sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ModelIntegrityError(f"{self.model_path}: onnxruntime cannot load it ({exc})") from exc
        self.input_name = self.session.get_inputs()[0].name
        self.range_prior, self.range_prior_note = self._range_prior(range_prior)
        # (session, C input or None), set once and whole: lanes read it without a lock
        self._fast_pair: tuple[object, NativeInput | None] | None = None
        self.graph_note = "the graph as shipped (" + ("faster graph off)" if fast_graph == "off" else
                                                       "the faster graph is not built yet)")
        self.fast_graph_settled = threading.Event()

        def settle() -> None:
            try:
                native, fast, note = self._fast_graph(data, opts, ort)
                self._fast_pair = (fast, native) if fast is not None else None
            except Exception as exc:  # a check frame failing on the graph itself: the self-test's to report
                note = f"the graph as shipped (the faster one not checked: {exc})"
            self.graph_note = note
            self.fast_graph_settled.set()
            if on_fast_graph is not None:
                on_fast_graph(note)

        self._settle: Callable[[], None] | None = settle if fast_graph in ("background", "deferred") else None
        if fast_graph == "now":
            settle()
        elif fast_graph == "background":
            self.start_fast_graph()
        elif fast_graph == "off":
            self.fast_graph_settled.set()

    def start_fast_graph(self) -> None:
        """Start building and checking the faster graph in a background thread (once; a no-op when
        it was built at load, is off, or has started)."""
        settle, self._settle = self._settle, None
        if settle is not None:
            threading.Thread(target=settle, name="fast-graph", daemon=True).start()

    @property
    def native_input(self) -> NativeInput | None:
        """The C input transform the faster graph runs on (None: the graph's own, or no faster graph)."""
        pair = self._fast_pair
        return pair[1] if pair is not None else None

    @property
    def fast_session(self) -> object | None:
        pair = self._fast_pair
        return pair[0] if pair is not None else None

    def _fast_graph(self, data: bytes, opts: object,
                    ort: object) -> tuple[NativeInput | None, object | None, str]:
        """The faster equivalent of the graph (:mod:`gatedepth.fast_graph`), derived here where the
        onnx package is installed, else the one prepared beside the model; used only where its
        depth equals the graph's bit for bit on the check frame sets. Returns (the C input or None,
        the session or None, what runs and why)."""
        from gatedepth import fast_graph

        lib = find_library()
        try:
            try:
                fg = fast_graph.derive(data, cut_input=lib is not None)
                source = ""
            except ImportError:  # the ECU's slot: no onnx package, the graph prepared by `make dist`
                fg = fast_graph.load(fast_graph.folder_for(self.model_path), self.card.sha256)
                source = f" (prepared in {fast_graph.folder_for(self.model_path).name}/)"
            native = None
            if fg.cut is not None:
                if lib is None:
                    raise fast_graph.FastGraphError(f"{LIB_NAME} not found for the prepared input cut")
                native = NativeInput(read_tables(fg.cut, opts), self.card.dark_levels, lib)
            fast = ort.InferenceSession(fg.graph, sess_options=opts,  # type: ignore[attr-defined]
                                        providers=["CPUExecutionProvider"])
        except (fast_graph.FastGraphError, GatedInputError) as exc:
            return None, None, f"the graph as shipped ({exc})"
        except Exception as exc:  # onnx / onnxruntime raise their own types
            return None, None, f"the graph as shipped (the faster one does not load: {exc})"
        done = [f"input transform in {lib}" if d == fast_graph.INPUT_CUT else d for d in fg.done]
        own_input = f"; {LIB_NAME} not found: the graph's own input transform" if lib is None else ""
        for images in check_frame_sets(self.card.dark_levels):
            for ambient in (images[3], None):
                full = self.run_network(self.preprocess(images[:3], ambient))
                same = self._run_fast(fast, native, images[:3], ambient)
                if not np.array_equal(full, same, equal_nan=True):
                    return None, None, ("the graph as shipped (" + ", ".join(done)
                                        + " differs from it on a check frame set)")
        return native, fast, (", ".join(done) + source + " (equal to the graph's on the check frame sets)"
                              + own_input)

    def _run_fast(self, session: object, native: NativeInput | None, slices: np.ndarray,
                  ambient: np.ndarray | None) -> np.ndarray:
        if native is None:
            x = self.preprocess(slices, ambient)
        else:  # (1, H', W', 4) uint8, padded like preprocess() (edge; the transform is per pixel)
            x = pad_to_stride(native(slices, ambient), self.stride, axes=(0, 1))[None]
        name = INPUT_NAME if native is not None else self.input_name
        return session.run(None, {name: x})[0]  # type: ignore[attr-defined]

    def _range_prior(self, prior: RangePrior | Path | None) -> tuple[RangePrior | None, str]:
        if prior is None:
            return None, "not used"
        if not isinstance(prior, RangePrior):
            loaded, note = load_beside(prior, RangePrior.load, RangePriorError, "the network's answer alone")
            if loaded is None:
                return None, note
            prior = loaded
        calib = prior.card.get("calibration_id")
        if calib is not None and calib != self.card.calibration_id:
            return None, (f"built for calibration {calib}, the model is bound to {self.card.calibration_id}: "
                          "the network's answer alone")
        return prior, f"{prior.card.get('file', 'range prior')} (quantile {prior.quantile:g})"

    @staticmethod
    def _refiner(refine: RefineParams | Sequence[RefineParams] | Path | None, threads: int
                 ) -> tuple[DepthRefiner | None, str]:
        if refine is None:
            return None, "not used"
        if isinstance(refine, (str, os.PathLike)):
            passes, note = load_beside(refine, lambda p: load_params(p)[0], DepthRefineError,
                                       "the depth is not refined")
            if passes is None:
                return None, note
            refine = passes
        try:
            refiner = DepthRefiner(refine, threads=threads)
        except DepthRefineError as exc:
            raise ModelIntegrityError(str(exc)) from exc
        return refiner, refiner.note

    def _confidence(self, path: Path | None) -> tuple[DepthConfidence | None, str]:
        if path is None:
            return None, "not used"
        conf, note = load_beside(path, DepthConfidence.load, DepthConfidenceError, "no confidence")
        if conf is None:
            return None, note
        passes = [p.as_dict() for p in self.refiner.passes] if self.refiner is not None else []
        why = conf.binding_mismatch(self.card.sha256, passes)
        if why is not None:
            return None, f"{why}: no confidence"
        return conf, f"{Path(path).name} (P(|error| < {conf.tolerance:.0%} of depth))"

    @property
    def calibration_id(self) -> str:
        return self.card.calibration_id

    @property
    def gates(self) -> GateConfig:
        return self.card.gates

    @property
    def stride(self) -> int:
        return self.card.stride

    def matches(self, gates: GateConfig) -> bool:
        """True if frames taken with ``gates`` are what this model was trained on: same gate timing
        and pulse counts, and the calibration the runtime would use for them is the model's."""
        if not gates.same_settings(self.card.gates):
            return False
        from gatedepth.profiles import profiles_for

        return profiles_for(gates).calibration_id == self.card.calibration_id

    def check(self, gates: GateConfig) -> None:
        if not self.matches(gates):
            raise GateMismatchError(
                f"model {self.card.name} is bound to gates {self.card.gates.as_ring_fields()} "
                f"(calibration {self.card.calibration_id}), frames have {gates.as_ring_fields()} "
                f"(config id {gates.config_id}); use least squares for these frames")

    def preprocess(self, slices: np.ndarray, ambient: np.ndarray | None) -> np.ndarray:
        """(3,H,W) uint16 -> (1,3,H',W') float32, padded to the network's stride."""
        x = normalise(slices, ambient, np.asarray(self.card.dark_levels))
        return pad_to_stride(x, self.stride)[None]

    def run_network(self, x: np.ndarray) -> np.ndarray:
        """Raw network call on preprocessed input (N,3,H',W') -> depth metres (N,1,H',W')."""
        return self.session.run(None, {self.input_name: x})[0]

    def network_depth(self, slices: np.ndarray, ambient: np.ndarray | None) -> np.ndarray:
        """(3,H,W) uint16 (+ ambient) -> depth metres (1,1,H',W'): through the faster equivalent
        graph where it was found equal at load (``graph_note``), else the graph as shipped."""
        pair = self._fast_pair
        if pair is None:
            return self.run_network(self.preprocess(slices, ambient))
        return self._run_fast(pair[0], pair[1], slices, ambient)

    def self_test(self) -> None:
        """Decode the probe frame set once; ModelSelfTestError unless every pixel gets a finite depth
        within the card's range and the slice-0 side reads nearer than the slice-2 side. A file can
        match its card and load, yet fail, answer NaN or read its slices in the wrong order (a
        diverged or wrongly exported network): a service must not report it ready."""
        probe = probe_frame_set(self.card.dark_levels)
        try:
            out = np.asarray(self.network_depth(probe[:3], probe[3]))
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ModelSelfTestError(f"{self.model_path}: fails on the probe frame set ({exc})") from exc
        h, w = probe.shape[1:]
        if out.ndim != 4 or out.shape[:2] != (1, 1) or out.shape[2] < h or out.shape[3] < w:
            raise ModelSelfTestError(f"{self.model_path}: output shape {out.shape} for a (1, 3, {h}, {w}) "
                                     "probe, expected (1, 1, H, W)")
        depth = out[0, 0, :h, :w]
        bad = ~np.isfinite(depth) | (depth < self.card.min_depth_m) | (depth > self.card.max_depth_m)
        if bad.any():
            raise ModelSelfTestError(
                f"{self.model_path}: {int(bad.sum())} of {bad.size} probe pixels without a finite depth in "
                f"[{self.card.min_depth_m:g}, {self.card.max_depth_m:g}] m (first: {depth[bad][0]!r})")
        q = w // 4  # slice 0 alone is a near return, slice 2 alone a far one: any gated decoder agrees
        near, far = float(np.median(depth[:, :q])), float(np.median(depth[:, -q:]))
        if not near < far:
            raise ModelSelfTestError(
                f"{self.model_path}: reads the probe's slice-0 return at {near:.1f} m and its slice-2 return "
                f"at {far:.1f} m: the near one must come out nearer")

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H,W) float32 metres and validity (H,W) bool; GateMismatchError if not bound to ``gates``."""
        depth, valid, _ = self._decode(slices, ambient, gates, False)
        return depth, valid

    def _decode(self, slices: np.ndarray, ambient: np.ndarray | None, gates: GateConfig,
                for_confidence: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:meth:`decode`, and the pixels without laser signal where the range prior or (with
        ``for_confidence``) the confidence needs them: computed once for both."""
        self.check(gates)
        h, w = np.asarray(slices).shape[1:]
        out = self.network_depth(slices, ambient)
        depth = np.ascontiguousarray(out[0, 0, :h, :w], dtype=np.float32)  # a view when nothing was padded
        np.clip(depth, self.card.min_depth_m, self.card.max_depth_m, out=depth)  # the output is ours
        valid = np.isfinite(depth)
        if not valid.all():  # a broken answer stays visible as such: prior and refinement shape finite depth
            return np.where(valid, depth, np.float32(0.0)), valid, None
        prior_applies = self.range_prior is not None and self.range_prior.applies_to((h, w))
        no_signal = unlit(slices) if prior_applies or for_confidence else None
        if self.range_prior is not None:
            depth = self.range_prior.apply(depth, slices, no_signal)
        if self.refiner is not None:
            depth = self.refiner.refine(depth, slices)
        return depth, valid, no_signal

    def decode_with_confidence(self, slices: np.ndarray, ambient: np.ndarray | None, gates: GateConfig
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:meth:`decode` and the per-pixel confidence (float32 in [0, 1], 0 where there is no
        estimate), or None without a confidence card for this decode (``confidence_note``)."""
        depth, valid, no_signal = self._decode(slices, ambient, gates, self.confidence is not None)
        if self.confidence is None:
            return depth, valid, None
        conf = self.confidence.confidence(depth, slices, no_signal)
        if not valid.all():
            conf[~valid] = 0.0
        return depth, valid, conf
