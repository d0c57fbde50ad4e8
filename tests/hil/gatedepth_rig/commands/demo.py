"""`gatedepth-rig demo` (`make demo`): the main job end to end on the embedded default.

Simulated camera -> gatedd (in the HIL rig VM, or on the host where the VM cannot run) -> frame
ring -> INT8 model (least squares with a warning while no model matches the gates) -> depth, for
a short simulated night drive. Writes a picture strip (slices, ambient, depth, its confidence,
ground truth, error) and the paper's metrics table, also on the pixels the model is confident
about, and says which mode it used.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from gatedepth.cli import CommandError
from gatedepth.commands.outputs import output_folder
from gatedepth.model_runtime import PAPER_MODEL, REALTIME_MODEL

CONFIDENT = 0.5  # the metrics row on the pixels the model is at least this sure of


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--seconds", type=float, default=20.0, help="how long the drive runs (capture time)")
    p.add_argument("--mode", choices=["auto", "rig", "host"], default="auto",
                   help="rig: gatedd in the QEMU VM; host: gatedd on the host; auto: the rig if it can run")
    p.add_argument("--live", action="store_true", help="print per-frame latency and rate while running")
    p.add_argument("--model", type=Path, default=None,
                   help=f"INT8 ONNX model, card beside it (default: the embedded one, {REALTIME_MODEL.name}, "
                        f"else {PAPER_MODEL.name})")
    p.add_argument("--seed", type=int, default=1, help="which simulated street")
    p.epilog = "example: gatedepth-rig demo --out out/demo --seconds 20 --live"


def _live(results: Path, camera: object, stop_at: float) -> None:
    """Tail the runtime's results and print latency (last exposure written -> depth) and rate."""
    seen = 0
    t_first = None
    while time.monotonic() < stop_at:
        time.sleep(0.5)
        if not results.exists():
            continue
        lines = results.read_text().splitlines()
        for line in lines[seen:]:
            try:
                r = json.loads(line)
            except ValueError:
                break
            seen += 1
            if "seq" not in r:
                continue
            t = camera.expose_times(r["seq"], 3)  # type: ignore[attr-defined]
            lat = (r["done_host_ns"] - t[1]) / 1e6 if t else float("nan")
            t_first = t_first or r["done_host_ns"]
            n = sum(1 for _ in lines[:seen] if '"seq"' in _)
            rate = (n - 1) / max((r["done_host_ns"] - t_first) / 1e9, 1e-9) if n > 1 else 0.0
            print(f"frame set {r['seq']:6d}  config {r['config_id']:5d}  {r['decoder']:5s}  "
                  f"latency {lat:7.1f} ms  decode {r['decode_s'] * 1e3:6.1f} ms  skipped {r['skipped']:3d}  "
                  f"depth rate {rate:5.1f}/s", flush=True)


def run(args: argparse.Namespace) -> int:
    from gatedepth.metrics import aggregate, compute_metrics, format_table
    from gatedepth.visualize import (
        colorize_depth,
        confidence_picture,
        error_map,
        gray10,
        text_picture,
        write_png,
    )

    from gatedepth_rig.camera_server import FrameSource
    from gatedepth_rig.session import SessionError, open_session

    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise CommandError(f"--seconds must be a number > 0, got {args.seconds}")
    if args.seed < 0:
        raise CommandError(f"--seed {args.seed}: must be >= 0")
    if args.model is not None and not Path(args.model).is_file():
        raise CommandError(f"--model {args.model}: no such file")
    output_folder(args.out, "--out")
    out: Path = args.out.resolve()
    t_start = time.monotonic()
    # A short drive: 12 scenes a quarter second apart, played in a loop at the frame rate.
    source = FrameSource(seed=args.seed, n_scenes=12, fps=4.0)
    try:
        session, note = open_session(out / "work", source, args.mode)
    except SessionError as exc:
        raise CommandError(str(exc)) from exc
    if note:
        print(f"demo: {note}", file=sys.stderr)
    print(f"demo: {session.describe()}")
    rt_out = out / "runtime"
    if rt_out.exists():
        import shutil

        shutil.rmtree(rt_out)
    from gatedepth_rig.depth_runtime import shipped_model

    model = args.model or shipped_model()
    if model is None:
        print(f"demo: warning: no INT8 model in {PAPER_MODEL.parent}; depth falls back to least squares")
    try:
        source.wait_ready(session.camera.gates, timeout=120)
        cmd = [sys.executable, "-m", "gatedepth_rig.depth_runtime", "--ring", str(session.ring_path),
               "--out", str(rt_out), "--save-every", "3", "--duration", str(args.seconds)]
        if model is not None:
            cmd += ["--model", str(model)]
        rt = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
        if args.live:
            _live(rt_out / "results.jsonl", session.camera, time.monotonic() + args.seconds)
        _, err = rt.communicate(timeout=args.seconds + 120)
        if err.strip():
            print(err.strip(), file=sys.stderr)
        served = dict(session.camera.served)
        exposures = session.camera.exposures
    finally:
        session.stop()
        source.close()
    results = [json.loads(x) for x in (rt_out / "results.jsonl").read_text().splitlines() if '"seq"' in x]
    if not results:
        raise CommandError(f"the depth runtime decoded nothing (see {rt_out})")
    from gatedepth.decoders import LsqDecoder
    from gatedepth.gates import GateConfig

    per_image, per_lsq, per_sure, best = [], [], [], None
    lsq = LsqDecoder()
    for r in results:
        s = served.get(r["seq"])
        if not r.get("saved") or s is None:
            continue
        depth = np.load(rt_out / "depth" / f"{r['session']}-{r['seq']}.npy").astype(np.float32)
        gt = source.scenes[s.scene].depth
        m = compute_metrics(depth, gt)
        per_image.append(m)
        conf_file = rt_out / "confidence" / f"{r['session']}-{r['seq']}.npy"
        conf = np.load(conf_file).astype(np.float32) if r.get("confidence_saved") else None
        if conf is not None:
            per_sure.append(compute_metrics(np.where(conf >= CONFIDENT, depth, 0.0), gt))
        if r["decoder"] != "lsq":  # the paper's baseline on the same frame sets, for comparison
            _, fs = source.frame_set(s.gates, s.scene)
            imgs = np.stack([fs[k] if s.laser[k] else fs[3] for k in range(3)] + [fs[3]])
            d, v = lsq.decode(imgs[:3], imgs[3], GateConfig.from_ring_fields(s.gates, s.config_id))
            per_lsq.append(compute_metrics(np.where(v, d, 0.0), gt))
        if best is None:
            best = (r, s, depth, conf, gt)
    if best is None:
        raise CommandError("no decoded frame set could be matched to the simulated ground truth")
    decoders = sorted({r["decoder"] for r in results})
    label = f"{session.mode} {'+'.join(decoders)}"
    rows = [(label, aggregate(per_image))]
    if per_sure:
        rows.append((f"{label}, confidence >= {CONFIDENT:g}", aggregate(per_sure)))
    if per_lsq:
        rows.append(("lsq, same frame sets", aggregate(per_lsq)))
    table = format_table(rows,
                         title=f"gatedepth demo: {len(per_image)} frame sets scored against the simulated "
                               "ground truth (3-150 m)")
    print(table)
    r, s, depth, conf, gt = best
    _, fs = source.frame_set(s.gates, s.scene)
    tiles = [np.dstack([gray10(fs[k])] * 3) for k in range(4)]
    # no confidence (least squares): the tile stays black
    sure = confidence_picture(conf) if conf is not None else np.zeros(depth.shape, np.uint8)
    tiles += [colorize_depth(depth), np.dstack([sure] * 3), colorize_depth(gt), error_map(depth, gt)]
    small = [t[::2, ::2] for t in tiles]
    strip = np.vstack([np.hstack(small[:4]), np.hstack(small[4:])])
    write_png(out / "strip.png", strip)
    write_png(out / "metrics.png", text_picture(table))
    (out / "metrics.txt").write_text(table + "\n")
    rate = (len(results) - 1) / max((results[-1]["done_host_ns"] - results[0]["done_host_ns"]) / 1e9, 1e-9)
    summary = {
        "mode": session.mode, "describe": session.describe(), "note": note, "decoders": decoders,
        "frame_sets_published": len(served), "exposures": exposures, "decoded": len(results),
        "skipped": sum(x["skipped"] for x in results), "depth_rate_hz": rate,
        "metrics": aggregate(per_image), "wall_s": time.monotonic() - t_start,
        **({f"metrics_confidence_ge_{CONFIDENT:g}": aggregate(per_sure)} if per_sure else {}),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"demo: {len(served)} frame sets captured, {len(results)} decoded ({rate:.1f}/s, "
          f"{summary['skipped']} skipped: the runtime takes the newest); strip {out / 'strip.png'} "
          f"(top: slices 0-2, ambient; bottom: depth, confidence, ground truth, error); "
          f"{summary['wall_s']:.0f} s wall")
    return 0
