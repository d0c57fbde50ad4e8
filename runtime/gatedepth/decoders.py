"""Depth decoders behind one interface, chosen by name (``gatedepth infer --method NAME``).

``get_decoder("lsq")`` is per-pixel least squares over the profiles of the frame's gate settings;
``get_decoder("model", model_path=...)`` is the INT8 Gated2Depth generator
(:class:`gatedepth.model_runtime.ModelDecoder`, imported only when asked for);
``get_decoder("fused", model_path=...)`` refines the network's depth with the slices' likelihood and
reports a confidence (:class:`gatedepth.fused.FusedDecoder`, real-time network by default);
:class:`DecoderChooser` puts the model where its gate binding holds and least squares elsewhere.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from gatedepth.gates import GateConfig
from gatedepth.lsq import LeastSquares
from gatedepth.measurement import SensorModel, default_sensor
from gatedepth.profiles import Profiles, profiles_for


@runtime_checkable
class Decoder(Protocol):
    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        """(depth float32 (H, W) metres, 0 = no estimate; valid bool (H, W)) for uint16 (3, H, W)."""
        ...


class DecoderUnavailable(RuntimeError):
    """The named decoder cannot be built here (missing module or model file); message says why."""


_LSQ_CACHE: dict[str, LeastSquares] = {}
_LSQ_CACHE_SIZE = 8


def least_squares_for(profiles: Profiles, r_min: float = 3.0, r_max: float = 150.0) -> LeastSquares:
    """Tables take 1-2 s to build: keep one solver per calibration id and range."""
    key = f"{profiles.calibration_id}:{r_min}:{r_max}"
    if key not in _LSQ_CACHE:
        if len(_LSQ_CACHE) >= _LSQ_CACHE_SIZE:  # ~6 MB each; gate changes keep only recent ones
            _LSQ_CACHE.pop(next(iter(_LSQ_CACHE)))
        _LSQ_CACHE[key] = LeastSquares(profiles, r_min=r_min, r_max=r_max)
    return _LSQ_CACHE[key]


class LsqDecoder:
    """Paper baseline: ambient and dark subtracted, per-pixel fit, validity max - min >= 55 and no
    exposure at or above the sensor's saturation level. Without an ambient exposure the ambient
    level is fitted as an offset common to the slices (``ambient_offset=False``: taken as zero, as
    the paper's baseline does)."""

    def __init__(self, sensor: SensorModel | None = None, r_min: float = 3.0, r_max: float = 150.0,
                 profiles: Profiles | None = None, ambient_offset: bool = True) -> None:
        self.sensor = sensor if sensor is not None else default_sensor()
        self.r_min, self.r_max = r_min, r_max
        self.fixed_profiles = profiles
        self.ambient_offset = ambient_offset

    def solver(self, gates: GateConfig) -> LeastSquares:
        profiles = self.fixed_profiles if self.fixed_profiles is not None else profiles_for(gates)
        return least_squares_for(profiles, self.r_min, self.r_max)

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        if slices.ndim != 3 or slices.shape[0] != 3:
            raise ValueError(f"slices must be (3, H, W), got {slices.shape}")
        dark = self.sensor.dark()
        return self.solver(gates).fit(slices, dark[:3], ambient, ambient_dark=float(dark[3]),
                                      ambient_offset=self.ambient_offset,
                                      saturation_dn=self.sensor.saturation_dn)


def _import_decoder(method: str, module_name: str, class_name: str, **kw: object) -> Decoder:
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name not in (module_name, "onnxruntime", "gatedepth.model_runtime"):
            raise
        raise DecoderUnavailable(f"--method {method} needs {module_name} ({exc})") from exc
    return getattr(module, class_name)(**kw)


def _model_decoder(**kw: object) -> Decoder:
    return _import_decoder("model", "gatedepth.model_runtime", "ModelDecoder", **kw)


def _fused_decoder(**kw: object) -> Decoder:
    return _import_decoder("fused", "gatedepth.fused", "FusedDecoder", **kw)


DECODERS: dict[str, Callable[..., Decoder]] = {
    "lsq": LsqDecoder,
    "model": _model_decoder,
    "fused": _fused_decoder,
}


def get_decoder(name: str, **kw: object) -> Decoder:
    """Decoder by name; keyword arguments go to its constructor (e.g. ``model_path`` for "model")."""
    if name not in DECODERS:
        raise DecoderUnavailable(f"unknown decoder {name!r} (known: {', '.join(sorted(DECODERS))})")
    return DECODERS[name](**kw)


class DecoderChooser:
    """The model for the gates it is bound to, least squares (with a warning, once per configuration
    id) for any other: a model never decodes frames taken with gate settings it was not trained for."""

    def __init__(self, model: Decoder | None, why_no_model: str = "no model given",
                 lsq: Decoder | None = None) -> None:
        self.model = model
        self.why_no_model = why_no_model
        self.lsq = lsq if lsq is not None else LsqDecoder()
        self.warned: set[int] = set()

    @classmethod
    def for_model_file(cls, model_path: Path | None, threads: int = 1, **model_kw: object) -> DecoderChooser:
        """For a running system: a missing or corrupt model, or one that fails its self-test on the
        probe frame set, means least squares, with the reason. ``model_kw`` go to the ModelDecoder."""
        if model_path is None:
            return cls(None, "no model file given")
        try:
            model = get_decoder("model", model_path=model_path, threads=threads, **model_kw)
            model.self_test()  # type: ignore[attr-defined]
            return cls(model)
        except Exception as exc:  # missing file, integrity, onnxruntime, self-test: all mean "no model"
            return cls(None, str(exc))

    def choose(self, gates: GateConfig) -> tuple[str, Decoder]:
        m = self.model
        if m is not None and m.matches(gates):  # type: ignore[attr-defined]
            return "model", m
        if gates.config_id not in self.warned:
            self.warned.add(gates.config_id)
            why = self.why_no_model if m is None else "the model is bound to other gates"
            warnings.warn(f"config id {gates.config_id}: no INT8 model for gates {gates.as_ring_fields()} "
                          f"({why}); falling back to least squares", stacklevel=2)
        return "lsq", self.lsq

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        return self.choose(gates)[1].decode(slices, ambient, gates)
