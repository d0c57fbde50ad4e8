"""gatedd's default gates (hw/ecu/gatedd.conf) must be the shipped calibration's gate settings."""

from __future__ import annotations

import json
import re

from gatedepth import HW_DIR


def conf_gates() -> tuple[int, list[list[int]]]:
    section, config_id, slices = "", None, {}
    for raw in (HW_DIR / "ecu" / "gatedd.conf").read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if m := re.fullmatch(r"\[(\w+)\]", line):
            section = m.group(1)
        elif section == "gates" and "=" in line:
            key, value = (s.strip() for s in line.split("=", 1))
            if key == "config_id":
                config_id = int(value)
            elif m := re.fullmatch(r"slice(\d)", key):
                slices[int(m.group(1))] = [int(v) for v in value.split()]
    assert config_id is not None and sorted(slices) == [0, 1, 2]
    return config_id, [slices[i] for i in range(3)]


def test_default_gates_equal_the_calibration():
    cal = json.loads((HW_DIR / "profiles" / "calibration.json").read_text())["gates"]
    config_id, slices = conf_gates()
    assert config_id == cal["config_id"]
    fields = ("delay_ns", "gate_width_ns", "pulse_width_ns", "pulse_count")
    want = [[round(s[f]) for f in fields] for s in cal["slices"]]
    assert slices == want


def test_default_gates_equal_default_gates_conf():
    text = (HW_DIR / "profiles" / "default_gates.conf").read_text()
    rows = dict(re.findall(r"^(slice\d)\s*=\s*([\d ]+)$", text, re.M))
    _, slices = conf_gates()
    assert [[int(v) for v in rows[f"slice{i}"].split()] for i in range(3)] == slices
