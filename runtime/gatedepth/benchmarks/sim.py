"""Simulated gated camera: CPU seconds per 1280x720 frame set (scene, render, lidar) and the rate
the HIL camera source can sustain from it, beside the 30 frame sets/s the daemon asks for."""

from __future__ import annotations

import json
from pathlib import Path

from gatedepth.sim.speed import measure

SENSOR_SETS_PER_S = 30.0


def run(out_dir: Path) -> dict:
    r = measure(frames=5)
    r["frame_sets_per_s"] = 1.0 / r["frame_s"]
    r["ratio_to_30hz"] = r["frame_sets_per_s"] / SENSOR_SETS_PER_S
    print(f"sim  {r['width']}x{r['height']}: scene {1e3 * r['scene_s']:.0f} ms"
          f" + render {1e3 * r['render_s']:.0f} ms"
          f" = {r['frame_sets_per_s']:.1f} frame sets/s per core ({r['ratio_to_30hz']:.2f}x of 30 Hz;"
          f" the rig pre-renders a loop per gate configuration); lidar scan {1e3 * r['lidar_s']:.0f} ms")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "sim_speed.json").write_text(json.dumps(r, indent=2) + "\n")
    return r
