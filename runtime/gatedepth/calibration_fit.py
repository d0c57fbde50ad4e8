"""How ``hw/profiles/calibration.json`` was made from the released Gated2Gated profiles: fit the
analytic model (rectangular pulse (x) rectangular gate / r^2) to each calibrated slice to recover
integer gate settings, and estimate the sensor noise from the real frame.

Run: ``python -m gatedepth.calibration_fit SHARED_DATA_DIR hw/profiles/calibration.json``
"""

from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import numpy as np
from numpy.polynomial import chebyshev
from scipy.optimize import least_squares

from gatedepth.gates import SPEED_OF_LIGHT_M_PER_NS, GateConfig, SliceGate
from gatedepth.profiles import AnalyticProfiles, calibration_id_of, overlap_ns

FIT_RANGE_M = (3.0, 95.0)
NOMINAL_PULSES_SLICE0 = 500  # nominal; the other slices' counts follow from their relative gains


def _slice_model(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    delay, width, pulse, amp = x
    t = 2.0 * r / SPEED_OF_LIGHT_M_PER_NS
    gate = SliceGate(delay, max(width, 1e-3), max(pulse, 1e-3), 1)
    return amp * overlap_ns(t, gate) / np.maximum(r, 1.0) ** 2


def fit_slice(r: np.ndarray, y: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Best (delay, gate width, pulse width, amplitude) over a multistart grid; pulse <= gate."""
    best = None
    for start, ramp, plateau in itertools.product([-50, 0, 20, 100, 200, 300], [50, 150, 300, 500],
                                                  [0, 50, 200, 400]):
        x0 = [start + ramp, ramp + plateau, ramp, 1000.0]
        sol = least_squares(lambda x: weights * (_slice_model(x, r) - y), x0, x_scale=[50, 50, 50, 1000],
                            loss="soft_l1", f_scale=3.0,
                            bounds=([-500, 1, 1, 1], [2000, 2000, 2000, 1e6]))
        if best is None or sol.cost < best.cost:
            best = sol
    delay, width, pulse, amp = best.x
    if pulse > width:  # the trapezoid is symmetric in (pulse, gate): keep the shorter as the pulse
        delay, width, pulse = delay - pulse + width, pulse, width
    return np.array([delay, width, pulse, amp])


def fit_gates(coefficients: np.ndarray) -> tuple[GateConfig, float]:
    """Integer gate settings and the system gain k that make the analytic model match the series."""
    r = np.linspace(*FIT_RANGE_M, 600)
    timings, amps = [], []
    for i in range(3):
        y = chebyshev.chebval(r, coefficients[:, i])
        # The far end is where the analytic model takes over from the series: weigh it more.
        w = np.where(r > 60.0, 3.0, 1.0)
        delay, width, pulse, amp = fit_slice(r, y, w)
        timings.append((round(delay), round(width), round(pulse)))
        amps.append(amp)
    k0 = amps[0] / NOMINAL_PULSES_SLICE0
    counts = [int(round(a / k0 / 10.0) * 10) for a in amps]
    slices = tuple(SliceGate(float(d), float(g), float(p), n)
                   for (d, g, p), n in zip(timings, counts, strict=True))
    gates = GateConfig(slices=slices, config_id=1)  # type: ignore[arg-type]
    # Common gain k for the rounded settings (linear least squares over all slices).
    unit = AnalyticProfiles(gates=gates, system_gain=1.0)(r)
    y_all = np.stack([chebyshev.chebval(r, coefficients[:, i]) for i in range(3)], -1)
    k = float((unit * y_all).sum() / (unit * unit).sum())
    return gates, k


def build(shared_data: Path) -> dict:
    from gatedepth.noise import estimate_from_real_frame

    coef = np.loadtxt(shared_data / "profiles" / "cheb_coef_real_degree6.txt")
    dark = [float(v) for v in np.loadtxt(shared_data / "profiles" / "dark_levels.txt").ravel()]
    gates, k = fit_gates(coef)
    noise = estimate_from_real_frame(shared_data / "real" / "gated2gated_example", dark)
    return {
        "format": "gatedepth-calibration/1",
        "calibration_id": calibration_id_of(coef, gates, dark),
        "source": "Gated2Gated public release, cheb_coef_real_degree6.txt + dark_levels.txt",
        "gates": gates.to_dict(),
        "dark_levels": dark,
        "chebyshev": {"degree": int(coef.shape[0] - 1), "valid_range_m": list(FIT_RANGE_M), "blend_m": 10.0,
                      "coefficients": coef.tolist()},
        "analytic": {"system_gain": k, "r_near_m": 1.0},
        "sensor": noise,
    }


def main(argv: list[str]) -> int:
    cal = build(Path(argv[0]))
    Path(argv[1]).write_text(json.dumps(cal, indent=2) + "\n")
    print(json.dumps({k: v for k, v in cal.items() if k != "chebyshev"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
