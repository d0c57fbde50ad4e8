"""`gatedepth serve` end to end on this host, 1280x720: gatedd in host mode at its 120 Hz sensor rate
(30 frame sets/s) with the rig's fake camera (fake_camera, constant images: the INT8
network's cost does not depend on the pixels), `gatedepth serve` with the real-time INT8 model as its
own process, run four times side by side: the graph as shipped on one lane with 2 onnxruntime
threads (one decode at a time over both cores), the faster equivalent graph on the same lane
(`serve --graph`), the service's default (the faster graph, a lane per core, one thread each,
published in order), and the default without the depth refinement (`serve --refine off`). The
refinement's cost does depend on the pixels (it works only at depth edges, which constant images
lack), so here it shows only its fixed part; `gatedepth bench --only model` measures it on
simulated frames.
Figures for each: depth frames decoded per second beside the 30 frame sets/s gatedd publishes,
exposure -> depth-in-ring latency p50/p99 (start of the set's last exposure to the depth frame's
publication, one CLOCK_MONOTONIC), the service's CPU (% of one core) and memory (RSS); beside them
the model's decode alone (same frames and machine, just before), and the ratios of the rates.
The machine's load average is reported with them: other jobs share the cores.

    python -m gatedepth_rig.bench_serve --out out/bench   # writes OUT/depth_service.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gatedepth import HW_DIR

from gatedepth_rig import REPO_ROOT

SECONDS = 30.0
WARMUP_S = 5.0
GATEDD = REPO_ROOT / "build" / "firmware" / os.uname().machine / "gatedd"


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _status_kb(pid: int, key: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def decode_only_ms(model: Path, n: int = 10, threads: int = 2, graph: str = "fast",
                   refine: str = "on") -> float:
    """Median wall time of ModelDecoder.decode on one fake-camera frame set."""
    import numpy as np
    from gatedepth.gates import default_gates
    from gatedepth.model_runtime import ModelDecoder

    dec = ModelDecoder(model, threads=threads, fast_graph="now" if graph == "fast" else "off",
                       **({} if refine == "on" else {"refine": None}))
    images = np.stack([np.full((720, 1280), 300 + k, np.uint16) for k in range(4)])
    gates = default_gates()
    dec.decode(images[:3], images[3], gates)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        dec.decode(images[:3], images[3], gates)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def run(out_dir: Path, seconds: float = SECONDS) -> dict:
    """Both configurations, one after the other on the same machine, and the ratio of their rates."""
    from gatedepth.commands.serve import lanes_and_threads
    from gatedepth.depth_service import shipped_model

    model = shipped_model()
    if not GATEDD.exists() or model is None:
        why = f"{GATEDD} not built (make firmware)" if not GATEDD.exists() else "no shipped INT8 model"
        print(f"depth service bench skipped: {why}")
        return {"skipped": why}
    configs = {"shipped_graph_one_lane": (1, 2, "shipped", "on"), "one_lane_2_threads": (1, 2, "fast", "on"),
               "default": (*lanes_and_threads(0, 0), "fast", "on"),
               "default_unrefined": (*lanes_and_threads(0, 0), "fast", "off")}
    results = {k: serve_once(model, out_dir / k, lanes, threads, seconds, graph, refine)
               for k, (lanes, threads, graph, refine) in configs.items()}
    old, one, dflt = results["shipped_graph_one_lane"], results["one_lane_2_threads"], results["default"]
    bare = results["default_unrefined"]

    def ratio(a: dict, b: dict) -> float:
        return a["depth_frames_per_s"] / b["depth_frames_per_s"] if b["depth_frames_per_s"] else 0.0

    print(f"depth service end to end, 1280x720, real-time INT8, {seconds:.0f} s each, {os.cpu_count()} CPUs")
    rows = [("graph", lambda r: r["graph"]),
            ("lanes x onnxruntime threads", lambda r: f"{r['lanes']} x {r['threads']}"),
            ("frame sets/s published by gatedd", lambda r: f"{r['frame_sets_published_per_s']:.1f}"),
            ("depth frames/s decoded and published", lambda r: f"{r['depth_frames_per_s']:.1f}"),
            ("model decode alone, ms (one lane)", lambda r: f"{r['decode_only_ms']:.0f}"),
            ("exposure -> depth-in-ring p50 / p99 ms",
             lambda r: f"{r['latency_ms_p50']:.0f} / {r['latency_ms_p99']:.0f}"),
            ("service CPU, % of one core", lambda r: f"{r['cpu_percent_of_one_core']:.0f}"),
            ("service RSS mean / peak MB", lambda r: f"{r['rss_mb_mean'] or 0:.0f} / {r['rss_mb_peak']:.0f}"),
            ("load average start -> end",
             lambda r: "{:.1f} -> {:.1f}".format(*r["loadavg_1min_start_end"]))]
    print(f"  {'':<40} {'as shipped':>14} {'1 lane':>14} {'default':>14} {'no refinement':>14}")
    for label, cell in rows:
        print(f"  {label:<40} {cell(old):>14} {cell(one):>14} {cell(dflt):>14} {cell(bare):>14}")
    print(f"  {'depth frames/s: default / 1 lane / as shipped':<46} "
          f"{ratio(dflt, one):.2f}x / {ratio(one, old):.2f}x (default / as shipped {ratio(dflt, old):.2f}x); "
          f"the depth refinement: default / without {ratio(dflt, bare):.2f}x")
    return {**results, "default_over_one_lane": ratio(dflt, one), "one_lane_over_shipped": ratio(one, old),
            "default_over_shipped": ratio(dflt, old), "default_over_unrefined": ratio(dflt, bare)}


def serve_once(model: Path, out_dir: Path, lanes: int, threads: int, seconds: float, graph: str,
               refine: str = "on") -> dict:
    from gatedepth.ring import RingError, RingReader

    from gatedepth_rig.fake_camera import FakeCamera

    out_dir.mkdir(parents=True, exist_ok=True)
    load_decode = os.getloadavg()[0]
    decode_ms = decode_only_ms(model, threads=threads, graph=graph, refine=refine)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cam = FakeCamera(tmp, name="gd-bench-serve")
        ring, stats = tmp / "ring", out_dir / "serve-stats.json"
        gatedd = subprocess.Popen([str(GATEDD), "-c", str(HW_DIR / "ecu" / "gatedd.conf"), "--can", "none",
                                   "--gpio", "none", "--ring", str(ring), *cam.args(), "--autorun",
                                   "--vehicle-speed", "30"], stderr=subprocess.DEVNULL)
        serve = None
        try:
            cmd = [sys.executable, "-m", "gatedepth", "serve", "--ring", str(ring), "--depth-ring",
                   str(tmp / "dring"), "--model", str(model), "--lanes", str(lanes), "--threads",
                   str(threads), "--graph", graph, "--refine", refine, "--duration",
                   str(WARMUP_S + seconds), "--log-every", "0",
                   "--stats-json", str(stats)]
            serve = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
            time.sleep(WARMUP_S)  # model load, first frame sets
            reader = None
            while reader is None:
                try:
                    reader = RingReader(ring)
                except RingError:
                    time.sleep(0.1)
            load0 = os.getloadavg()
            c0, n0 = _cpu_s(serve.pid), reader.header()["last_seq"]
            t0, t0_ns = time.monotonic(), time.monotonic_ns()
            rss: list[int] = []
            while time.monotonic() - t0 < seconds - 0.5 and serve.poll() is None:
                time.sleep(0.5)
                rss.append(_status_kb(serve.pid, "VmRSS"))
            c1, n1 = _cpu_s(serve.pid), reader.header()["last_seq"]
            t1, t1_ns = time.monotonic(), time.monotonic_ns()
            peak = _status_kb(serve.pid, "VmHWM")
            load1 = os.getloadavg()
            reader.close()
            _, err = serve.communicate(timeout=60)
        finally:
            if serve is not None and serve.poll() is None:
                serve.kill()
            cam.stop.set()  # the camera first: a reply to a gatedd that has gone would fail
            cam.thread.join(timeout=5)
            gatedd.terminate()
            gatedd.wait(timeout=10)
            cam.close()
    if serve.returncode != 0 or not stats.exists():
        raise RuntimeError(f"gatedepth serve failed (rc {serve.returncode}): {err[-2000:]}")
    s = json.loads(stats.read_text())
    wall = t1 - t0
    import numpy as np

    lat = np.asarray([x for x, t in zip(s["latency_ms"], s["published_mono_ns"], strict=True)
                      if t0_ns <= t <= t1_ns])  # the measured interval only, not the warm-up
    result = {
        "resolution": "1280x720", "graph": graph, "refine": refine,
        "lanes": lanes, "threads": threads, "model": model.name,
        "seconds": wall,
        "frame_sets_published_per_s": (n1 - n0) / wall,
        "depth_frames_per_s": len(lat) / wall if wall > 0 else 0.0,
        "depth_frames_total": s["depth_frames"], "frame_sets_skipped": s["skipped"],
        "torn_copies": s["torn_total"], "decoders": s["decoders"],
        "latency_ms_p50": float(np.percentile(lat, 50)), "latency_ms_p99": float(np.percentile(lat, 99)),
        "cpu_percent_of_one_core": 100.0 * (c1 - c0) / wall,
        "rss_mb_mean": float(np.mean(rss)) / 1024 if rss else None, "rss_mb_peak": peak / 1024,
        "loadavg_1min_start_end": [round(load0[0], 2), round(load1[0], 2)], "cpus": os.cpu_count(),
        "decode_only_ms": decode_ms, "decode_only_per_s": 1e3 / decode_ms,
        "decode_only_loadavg_1min": round(load_decode, 2),
    }
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gatedepth_rig.bench_serve",
                                description=__doc__.split("\n\n")[0],
                                epilog="example: python -m gatedepth_rig.bench_serve --out out/bench")
    p.add_argument("--out", type=Path, default=REPO_ROOT / "out" / "bench",
                   help="folder for depth_service.json")
    p.add_argument("--seconds", type=float, default=SECONDS, help="measured interval after the warm-up")
    args = p.parse_args(argv)
    if not (args.seconds > 1.0 and args.seconds < 1e6):
        p.error(f"--seconds must be > 1, got {args.seconds}")
    result = run(args.out / "depth_service", args.seconds)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "depth_service.json").write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
