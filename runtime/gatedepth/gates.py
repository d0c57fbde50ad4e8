"""Gate settings of one frame set: per slice the laser-to-gate delay, gate width, pulse width and
pulse count, plus the 16-bit configuration id that CAN and the frame ring carry.

Mirrors ``struct gd_gate_config`` in ``firmware/include/gatedepth/gate_config.h`` and the
``GD_SLOT_OFF_GATES`` block of ``frame_ring.h`` (u32[3][4]: delay, gate width, pulse width, count).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from gatedepth import HW_DIR

SPEED_OF_LIGHT_M_PER_NS = 0.299792458
NUM_SLICES = 3
GATE_FIELDS = 4  # GD_SLOT_GATE_FIELDS
DEFAULT_GATES_PATH = HW_DIR / "profiles" / "calibration.json"


def delay_to_range_m(delay_ns: float) -> float:
    """Range whose round trip takes ``delay_ns``: 1 m of range is 6.67 ns of delay."""
    return delay_ns * SPEED_OF_LIGHT_M_PER_NS / 2.0


def range_to_delay_ns(range_m: float) -> float:
    return 2.0 * range_m / SPEED_OF_LIGHT_M_PER_NS


@dataclass(frozen=True)
class SliceGate:
    """One gated exposure: the gate opens ``delay_ns`` after each laser pulse starts."""

    delay_ns: float
    gate_width_ns: float
    pulse_width_ns: float
    pulse_count: int

    def __post_init__(self) -> None:
        if self.gate_width_ns <= 0 or self.pulse_width_ns <= 0:
            raise ValueError(f"gate and pulse widths must be positive, got {self}")
        if self.pulse_count < 0:
            raise ValueError(f"pulse count must be >= 0, got {self}")

    def as_ring_fields(self) -> list[int]:
        return [round(self.delay_ns), round(self.gate_width_ns), round(self.pulse_width_ns),
                int(self.pulse_count)]


@dataclass(frozen=True)
class GateConfig:
    """Three gated slices; ``config_id`` is the id echoed in CAN status and every frame set."""

    slices: tuple[SliceGate, SliceGate, SliceGate]
    config_id: int = 1

    def __post_init__(self) -> None:
        if len(self.slices) != NUM_SLICES:
            raise ValueError(f"a gate configuration has {NUM_SLICES} slices, got {len(self.slices)}")
        if not 0 <= self.config_id <= 0xFFFF:
            raise ValueError(f"config_id must fit 16 bits, got {self.config_id}")

    def as_ring_fields(self) -> list[list[int]]:
        """``[[delay_ns, gate_width_ns, pulse_width_ns, pulse_count] * 3]`` as in GD_SLOT_OFF_GATES."""
        return [s.as_ring_fields() for s in self.slices]

    @classmethod
    def from_ring_fields(cls, fields: Sequence[Sequence[int]], config_id: int) -> GateConfig:
        rows = [list(f) for f in fields]
        if len(rows) != NUM_SLICES or any(len(f) != GATE_FIELDS for f in rows):
            raise ValueError(f"gate fields must be {NUM_SLICES} rows of {GATE_FIELDS}, got {rows}")
        slices = tuple(SliceGate(float(d), float(w), float(p), int(n)) for d, w, p, n in rows)
        return cls(slices=slices, config_id=int(config_id))  # type: ignore[arg-type]

    def same_settings(self, other: GateConfig) -> bool:
        """Equal gate timing and pulse counts, whatever the config ids."""
        return self.as_ring_fields() == other.as_ring_fields()

    def only_delays_differ(self, other: GateConfig) -> bool:
        mine, theirs = self.as_ring_fields(), other.as_ring_fields()
        return all(a[1:] == b[1:] for a, b in zip(mine, theirs, strict=True))

    def to_dict(self) -> dict[str, object]:
        return {
            "config_id": self.config_id,
            "slices": [
                {"delay_ns": s.delay_ns, "gate_width_ns": s.gate_width_ns,
                 "pulse_width_ns": s.pulse_width_ns, "pulse_count": s.pulse_count}
                for s in self.slices
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> GateConfig:
        slices = tuple(
            SliceGate(float(s["delay_ns"]), float(s["gate_width_ns"]), float(s["pulse_width_ns"]),
                      int(s["pulse_count"]))
            for s in d["slices"]
        )
        return cls(slices=slices, config_id=int(d.get("config_id", 1)))  # type: ignore[arg-type]


@lru_cache(maxsize=4)
def _load_gates(path: Path) -> GateConfig:
    with open(path) as f:
        return GateConfig.from_dict(json.load(f)["gates"])


def default_gates() -> GateConfig:
    """The gate settings that the shipped calibration (``hw/profiles/calibration.json``) belongs to."""
    return _load_gates(DEFAULT_GATES_PATH)
