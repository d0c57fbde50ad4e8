"""Range-intensity profiles C_i(r): the response of gated slice i to a unit-albedo target at range r,
in digital numbers (DN) per unit albedo, without the released model's 2x albedo scale and without the
dark level (both live in :class:`gatedepth.measurement.SensorModel`).

Two implementations of :class:`Profiles`:

* :class:`ChebyshevProfiles` -- the real camera's calibration (degree-6 Chebyshev series in metres,
  shipped in ``hw/profiles/calibration.json``). The series is only trustworthy inside its valid
  range (about 3-95 m; it blows up beyond ~100 m), so above that it hands over smoothly to the
  analytic model fitted to it (a matched analytic tail).
* :class:`AnalyticProfiles` -- rectangular laser pulse convolved with a rectangular gate (a
  trapezoid in round-trip time), times pulse count, atmospheric attenuation and 1/r^2; with
  :meth:`AnalyticProfiles.chebyshev_coefficients` giving the paper's degree-6 Chebyshev fit.

A gate delay shift by d_xi moves a profile in range by c*d_xi/2 while the 1/r^2 fall-off stays with
the range (:class:`ShiftedProfiles`); :func:`profiles_for` picks the right model for a gate config.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.polynomial import chebyshev

from gatedepth import HW_DIR
from gatedepth.gates import (
    NUM_SLICES,
    SPEED_OF_LIGHT_M_PER_NS,
    GateConfig,
    SliceGate,
    delay_to_range_m,
)

CALIBRATION_PATH = HW_DIR / "profiles" / "calibration.json"
R_NEAR_M = 1.0  # 1/r^2 is held constant below this range so that profiles stay finite at r = 0


@runtime_checkable
class Profiles(Protocol):
    gates: GateConfig
    calibration_id: str

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """DN per unit albedo, shape ``r.shape + (3,)``, finite and >= 0 for any r >= 0."""
        ...


def _falloff(r: np.ndarray) -> np.ndarray:
    return 1.0 / np.maximum(r, R_NEAR_M) ** 2


def overlap_ns(round_trip_ns: np.ndarray, gate: SliceGate) -> np.ndarray:
    """Overlap in ns of the returned pulse [t, t + pulse] with the gate [delay, delay + width]."""
    t = round_trip_ns
    hi = np.minimum(t + gate.pulse_width_ns, gate.delay_ns + gate.gate_width_ns)
    lo = np.maximum(t, gate.delay_ns)
    return np.clip(hi - lo, 0.0, None)


def _hash_id(payload: object) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def calibration_id_of(coefficients: np.ndarray, gates: GateConfig, dark_levels: list[float]) -> str:
    """Stable id: hash of the coefficients (as printed with 17 significant digits), gates and darks."""
    payload = {
        "coefficients": [[float(f"{v:.17g}") for v in row] for row in np.asarray(coefficients).tolist()],
        "gates": gates.as_ring_fields(),
        "dark_levels": [float(d) for d in dark_levels],
    }
    return _hash_id(payload)


@dataclass
class AnalyticProfiles:
    """C_i(r) = k * N_i * overlap_i(2r/c) [ns] * exp(-2 beta r) / max(r, 1 m)^2.

    ``system_gain`` k is DN * m^2 per ns of pulse-gate overlap per pulse for a unit-albedo target
    (fitted to the real calibration); ``beta`` the clear-air extinction in 1/m (0 by default; fog
    is applied by the renderer as a separate attenuation).
    """

    gates: GateConfig
    system_gain: float
    beta_per_m: float = 0.0
    calibration_id: str = field(default="")

    def __post_init__(self) -> None:
        if not self.calibration_id:
            self.calibration_id = "analytic-" + _hash_id(
                {"gates": self.gates.as_ring_fields(), "k": self.system_gain, "beta": self.beta_per_m})

    def __call__(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=np.float64)
        t = 2.0 * r / SPEED_OF_LIGHT_M_PER_NS
        geom = _falloff(r) * np.exp(-2.0 * self.beta_per_m * r)
        out = [self.system_gain * g.pulse_count * overlap_ns(t, g) * geom for g in self.gates.slices]
        return np.stack(out, axis=-1)

    def chebyshev_coefficients(self, r_min: float = 3.0, r_max: float = 100.0,
                               degree: int = 6) -> np.ndarray:
        """The paper's approximation: a degree-6 Chebyshev series in r [m] per slice, (degree+1, 3)."""
        r = np.linspace(r_min, r_max, 2000)
        return np.stack([chebyshev.chebfit(r, self(r)[:, i], degree) for i in range(NUM_SLICES)], axis=1)

    def as_chebyshev(self, r_min: float = 3.0, r_max: float = 100.0, degree: int = 6,
                     dark_levels: tuple[float, float, float] = (87.0, 70.0, 87.0)) -> ChebyshevProfiles:
        """Designed profiles in the calibration's form: the Chebyshev fit inside [r_min, r_max],
        this analytic model outside (blended over the first and last 5 m of the range)."""
        return ChebyshevProfiles(coefficients=self.chebyshev_coefficients(r_min, r_max, degree),
                                 gates=self.gates, tail=self, dark_levels=dark_levels,
                                 valid_range_m=(r_min, r_max), blend_m=5.0, tail_below=True)


@dataclass
class ChebyshevProfiles:
    """Calibrated Chebyshev profiles, continued physically outside the valid range.

    Below ``valid_range_m[0]`` the series is used as is (the real one stays smooth and bounded down
    to 0 m) unless ``tail_below``.
    Over the last ``blend_m`` metres of the valid range it is blended (smoothstep) into the fitted
    analytic model ``tail``, which alone answers beyond the valid range.
    """

    coefficients: np.ndarray  # (7, 3): c_k,i as in cheb_coef_real_degree6.txt
    gates: GateConfig
    tail: AnalyticProfiles
    dark_levels: tuple[float, float, float] = (87.0, 70.0, 87.0)
    valid_range_m: tuple[float, float] = (3.0, 95.0)
    blend_m: float = 10.0
    tail_below: bool = False  # also hand over to the tail below the valid range (designed profiles)
    calibration_id: str = field(default="")

    def __post_init__(self) -> None:
        self.coefficients = np.asarray(self.coefficients, dtype=np.float64)
        if self.coefficients.ndim != 2 or self.coefficients.shape[1] != NUM_SLICES:
            raise ValueError(f"coefficients must be (degree+1, 3), got {self.coefficients.shape}")
        if not self.calibration_id:
            self.calibration_id = calibration_id_of(self.coefficients, self.gates, list(self.dark_levels))

    def series(self, r: np.ndarray) -> np.ndarray:
        """The raw Chebyshev series (no continuation, no clipping)."""
        r = np.asarray(r, dtype=np.float64)
        return np.stack([chebyshev.chebval(r, self.coefficients[:, i]) for i in range(NUM_SLICES)], -1)

    def __call__(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=np.float64)
        lo, hi = self.valid_range_m
        x = np.clip((r - (hi - self.blend_m)) / self.blend_m, 0.0, 1.0)
        if self.tail_below:
            x = np.maximum(x, np.clip(((lo + self.blend_m) - r) / self.blend_m, 0.0, 1.0))
        w = (x * x * (3.0 - 2.0 * x))[..., None]  # 0 inside, 1 beyond the valid range
        inside = self.series(np.clip(r, lo if self.tail_below else 0.0, hi))
        out = (1.0 - w) * inside + w * self.tail(r)
        return np.clip(out, 0.0, None)


@dataclass
class ShiftedProfiles:
    """``base`` with slice i's gate delayed by d_xi_i: C'_i(r) = C_i(r - c d_xi_i / 2) * g(r - s) / g(r).

    The 1/r^2 fall-off belongs to the range, not to the gate, so it is taken out before the shift
    and put back after it. Ranges shifted below 0 take the base response at 0.
    """

    base: Profiles
    gates: GateConfig
    calibration_id: str = field(default="")

    def __post_init__(self) -> None:
        self.shifts_m = np.array([
            delay_to_range_m(new.delay_ns - old.delay_ns)
            for new, old in zip(self.gates.slices, self.base.gates.slices, strict=True)])
        if not self.calibration_id:
            self.calibration_id = self.base.calibration_id + "+shift-" + _hash_id(self.shifts_m.tolist())

    def __call__(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=np.float64)
        out = np.empty(r.shape + (NUM_SLICES,))
        for i, s in enumerate(self.shifts_m):
            rs = np.maximum(r - s, 0.0)
            out[..., i] = self.base(rs)[..., i] * _falloff(r) / _falloff(rs)
        return out


def tabulate(profiles: Profiles, r_max_m: float = 200.0,
             step_m: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """(r grid, C on the grid (n, 3)) for fast np.interp lookups (renderer, least squares)."""
    r = np.arange(0.0, r_max_m + step_m / 2, step_m)
    return r, profiles(r)


@lru_cache(maxsize=2)
def _load_calibration(path: Path) -> ChebyshevProfiles:
    try:
        with open(path) as f:
            cal = json.load(f)
        gates = GateConfig.from_dict(cal["gates"])
        coef = np.asarray(cal["chebyshev"]["coefficients"], dtype=np.float64)
        tail = AnalyticProfiles(gates=gates, system_gain=float(cal["analytic"]["system_gain"]),
                                calibration_id=cal["calibration_id"] + "-tail")
        profiles = ChebyshevProfiles(
            coefficients=coef, gates=gates, tail=tail,
            dark_levels=tuple(float(d) for d in cal["dark_levels"][:3]),  # type: ignore[arg-type]
            valid_range_m=tuple(cal["chebyshev"]["valid_range_m"]),  # type: ignore[arg-type]
            blend_m=float(cal["chebyshev"]["blend_m"]),
        )
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"{path}: not a valid gatedepth calibration ({exc})") from exc
    if profiles.calibration_id != cal["calibration_id"]:
        raise ValueError(f"{path}: calibration_id {cal['calibration_id']} does not match its contents "
                         f"(hash {profiles.calibration_id})")
    return profiles


def load_default_profiles(path: Path = CALIBRATION_PATH) -> ChebyshevProfiles:
    """The shipped calibration of the real camera (``hw/profiles/calibration.json``)."""
    return _load_calibration(Path(path))


def profiles_for(gates: GateConfig, calibration: ChebyshevProfiles | None = None) -> Profiles:
    """Calibrated profiles if the gates equal the calibration's; shifted ones if only the delays
    differ; otherwise the analytic model with the calibration's system gain."""
    cal = calibration if calibration is not None else load_default_profiles()
    if gates.same_settings(cal.gates):
        return cal
    if gates.only_delays_differ(cal.gates):
        return ShiftedProfiles(base=cal, gates=gates)
    return AnalyticProfiles(gates=gates, system_gain=cal.tail.system_gain)
