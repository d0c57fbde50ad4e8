"""`gatedepth serve`: the depth service of the ECU. Reads gatedd's frame ring, decodes the newest
frame set with the shipped INT8 model bound to the camera's calibration (least squares where the
gates do not match it), publishes depth in the depth ring (firmware/include/gatedepth/depth_ring.h)
and its state as DepthStatus on CAN (hw/can/gatedepth.dbc). hw/ecu/gatedepth-depth.service runs it.

example: gatedepth serve --ring /gatedepth-ring --depth-ring /gatedepth-depth --can-interface socketcan \\
             --can-channel can0 --require-model
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from gatedepth.cli import CommandError
from gatedepth.depth_ring import DEFAULT_NAME as DEPTH_DEFAULT
from gatedepth.depth_ring import DepthRingError, DepthRingWriter
from gatedepth.ring import DEFAULT_NAME as RING_DEFAULT

if TYPE_CHECKING:
    import can

    from gatedepth.decoders import DecoderChooser
    from gatedepth.depth_service import Decoded, DepthService
    from gatedepth.foxglove_view import FoxgloveView

EXAMPLE = ("example: gatedepth serve --ring /gatedepth-ring --depth-ring /gatedepth-depth "
           "--can-interface socketcan --can-channel can0 --require-model")


def register(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EXAMPLE
    parser.add_argument("--ring", default=RING_DEFAULT, help="gatedd's frame ring: shm name or file path")
    parser.add_argument("--depth-ring", default=DEPTH_DEFAULT,
                        help=f"the depth ring to create and publish in (default {DEPTH_DEFAULT})")
    parser.add_argument("--model", type=Path, default=None,
                        help="INT8 ONNX model with its .json card (default: the shipped real-time model)")
    parser.add_argument("--no-model", action="store_true", help="least squares only")
    parser.add_argument("--require-model", action="store_true",
                        help="exit 1 if the model cannot be loaded (an updated slot must not pass its health "
                             "check on least squares)")
    parser.add_argument("--lanes", type=int, default=0,
                        help="frame sets decoded at once, one per thread, published in order (default 0: "
                             f"one per CPU this process may use, at most {MAX_AUTO_LANES})")
    parser.add_argument("--threads", type=int, default=0,
                        help="onnxruntime threads per lane (default 0: the CPUs shared out over the lanes)")
    parser.add_argument("--graph", choices=("fast", "shipped"), default="fast",
                        help="fast: the model graph's faster equivalent once checked against it (the same "
                             "depth bit for bit); shipped: the graph as shipped only (default fast)")
    parser.add_argument("--refine", choices=("on", "off"), default="on",
                        help="on: move the network's depth edges onto the slices' edges "
                             "(gatedepth.depth_refine, the shipped parameters); off: the network's depth "
                             "with its range prior only, faster (default on)")
    parser.add_argument("--confidence", choices=("on", "off"), default="on",
                        help="on: the model's per-pixel confidence in the depth ring's confidence plane "
                             "(gatedepth.depth_confidence, about 17 ms a frame); off: the plane reads "
                             "\"unknown\" (default on)")
    parser.add_argument("--can-interface", default="none",
                        help="python-can interface for DepthStatus (socketcan, slcan, virtual, ...; "
                             "none = no CAN)")
    parser.add_argument("--can-channel", default="can0", help="python-can channel (default can0)")
    parser.add_argument("--can-bitrate", type=int, default=None,
                        help="bitrate where the adapter needs it")
    parser.add_argument("--ring-timeout", type=float, default=0.0,
                        help="seconds to wait for gatedd's ring to appear (0 = forever)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop after this many seconds (0 = never)")
    parser.add_argument("--max-frames", type=int, default=0,
                        help="stop after this many depth frames (0 = never)")
    parser.add_argument("--log-every", type=float, default=10.0,
                        help="seconds between status lines on stderr (0 = none)")
    parser.add_argument("--stats-json", type=Path, default=None,
                        help="write the final counts and latencies here at exit (benchmarks, tests)")
    view = parser.add_argument_group("live view (optional, needs gatedepth[foxglove]; off by default)")
    view.add_argument("--foxglove", metavar="ws://HOST:PORT", default=None,
                      help="serve gated image, depth, confidence, point cloud and camera calibration to "
                           "Foxglove on this WebSocket (e.g. ws://0.0.0.0:8765)")
    view.add_argument("--mcap", type=Path, default=None,
                      help="record the same channels to this new MCAP file")
    view.add_argument("--view-rate", type=float, default=5.0,
                      help="most frames per second the view publishes (default 5)")


MAX_AUTO_LANES = 4  # each lane holds a frame set copy and its own decode buffers


def usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def lanes_and_threads(lanes: int, threads: int, cpus: int | None = None) -> tuple[int, int]:
    """--lanes / --threads with their defaults resolved: a lane per usable CPU (at most
    MAX_AUTO_LANES), and the CPUs shared out over the lanes for onnxruntime."""
    if lanes < 0 or threads < 0:
        raise CommandError(f"--lanes and --threads must be >= 0 (0 = automatic), got {lanes} and {threads}")
    n = cpus if cpus is not None else usable_cpus()
    lanes = lanes or max(1, min(n, MAX_AUTO_LANES))
    return lanes, threads or max(1, n // lanes)


def _open_bus(args: argparse.Namespace) -> can.BusABC | None:
    if args.can_interface == "none":
        return None
    import can

    kw = {"bitrate": args.can_bitrate} if args.can_bitrate else {}
    try:
        return can.Bus(interface=args.can_interface, channel=args.can_channel, **kw)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise CommandError(f"--can-interface {args.can_interface} --can-channel {args.can_channel}: "
                           f"{exc}") from exc


def _chooser(args: argparse.Namespace, threads: int) -> DecoderChooser:
    from gatedepth.decoders import DecoderChooser
    from gatedepth.depth_service import shipped_model

    if args.no_model:
        if args.require_model:
            raise CommandError("--no-model and --require-model contradict each other")
        return DecoderChooser(None, "--no-model given")
    if args.model is not None and not args.model.exists() and args.require_model:
        raise CommandError(f"--model {args.model}: no such file")
    model = args.model if args.model is not None else shipped_model()
    # the faster equivalent graph is built and checked once the first depth frame is out (_serve)
    chooser = DecoderChooser.for_model_file(
        model, threads, fast_graph="deferred" if args.graph == "fast" else "off",
        **({} if args.refine == "on" else {"refine": None}),
        **({} if args.confidence == "on" else {"confidence": None}),
        on_fast_graph=lambda note: print(f"serve: decoder graph: {note}", file=sys.stderr, flush=True))
    if chooser.model is None and args.require_model:
        raise CommandError(f"cannot load the INT8 model ({chooser.why_no_model})")
    for what, attr in (("depth refinement", "refine_note"), ("confidence", "confidence_note")):
        note = getattr(chooser.model, attr, None)
        if note is not None:
            print(f"serve: {what}: {note}", file=sys.stderr, flush=True)
    return chooser


class _Log:
    """Status line every ``every`` s on stderr, and the figures for --stats-json."""

    def __init__(self, service: DepthService, every: float) -> None:
        self.service, self.every = service, every
        self.next = time.monotonic() + every if every > 0 else math.inf
        self.latency_ms: list[float] = []
        self.published_ns: list[int] = []
        self.skipped = 0
        self.decoders: dict[str, int] = {}

    def __call__(self, r: Decoded) -> None:
        self.latency_ms.append(r.latency_ns / 1e6)
        self.published_ns.append(r.published_mono_ns)
        self.skipped += r.skipped
        self.decoders[r.decoder] = self.decoders.get(r.decoder, 0) + 1
        if time.monotonic() >= self.next:
            self.next += self.every
            s = self.service.stats.snapshot()
            print(f"serve: {s.state}, {s.decode_rate_hz:.1f} depth frames/s, exposure->depth p50 "
                  f"{s.latency_p50_ms:.0f} ms max {s.latency_max_ms:.0f} ms, decoder {r.decoder} "
                  f"(fallback {r.fallback}), {self.skipped} frame sets skipped, {r.torn_total} torn copies "
                  "discarded", file=sys.stderr, flush=True)


def _view_wanted(args: argparse.Namespace) -> bool:
    return args.foxglove is not None or args.mcap is not None


def _open_view(args: argparse.Namespace) -> FoxgloveView | None:
    if not _view_wanted(args):
        return None
    from gatedepth.foxglove_view import FoxgloveView, ViewError

    try:
        return FoxgloveView(ws=args.foxglove, mcap=args.mcap, max_rate_hz=args.view_rate)
    except ViewError as exc:
        raise CommandError(str(exc)) from exc


def _on_result(log: _Log, view: FoxgloveView | None, chooser: DecoderChooser) -> Callable[[Decoded], None]:
    # The faster graph's build and check cost start-up time that, on a single slow core (the
    # emulated ECU), delays the first depth frame past the health check's bound: it starts after it.
    start_fast_graph = getattr(chooser.model, "start_fast_graph", None)

    def each(r: Decoded) -> None:
        log(r)
        if view is not None:
            view.submit(r.fs.gated, r.depth, r.confidence, r.fs.vehicle_time_ns or time.time_ns())
        if start_fast_graph is not None:
            start_fast_graph()

    return each


def run(args: argparse.Namespace) -> int:
    stop = threading.Event()
    old_term = signal.signal(signal.SIGTERM, lambda *_: stop.set())  # systemctl stop: finish the frame
    try:
        with warnings.catch_warnings():  # the decoder chooser's fallback warnings, one line each
            warnings.simplefilter("always")
            warnings.showwarning = lambda msg, *_, **__: print(f"serve: warning: {msg}", file=sys.stderr,
                                                               flush=True)
            return _serve(args, stop)
    finally:
        signal.signal(signal.SIGTERM, old_term)


def _serve(args: argparse.Namespace, stop: threading.Event) -> int:
    from gatedepth.depth_service import DepthService, open_reader

    start = time.monotonic()
    end = start + args.duration if args.duration > 0 else math.inf
    lanes, threads = lanes_and_threads(args.lanes, args.threads)
    chooser = _chooser(args, threads)
    if _view_wanted(args):  # a bad view option fails before anything is opened
        from gatedepth.foxglove_view import ViewError, preflight

        try:
            preflight(args.foxglove, args.mcap)
        except ViewError as exc:
            raise CommandError(str(exc)) from exc
    bus = _open_bus(args)
    ring_deadline = start + args.ring_timeout if args.ring_timeout > 0 else math.inf
    reader = open_reader(args.ring, min(ring_deadline, end))
    if reader is None:
        raise CommandError(f"{args.ring}: no frame ring appeared (is gatedd running?)")
    try:
        writer = DepthRingWriter(args.depth_ring)
    except DepthRingError as exc:
        reader.close()
        raise CommandError(str(exc)) from exc
    try:
        view = _open_view(args)
    except CommandError:
        writer.close()
        reader.close()
        raise
    service = DepthService(reader, chooser, writer, lanes=lanes)
    sender = None
    if bus is not None:
        from gatedepth.can.status_sender import StatusSender

        sender = StatusSender(bus, service.stats).start()
    card = getattr(chooser.model, "card", None)
    decoder = (f"model {card.name} id {service.model_id:08x}" if card is not None
               else f"least squares ({chooser.why_no_model})")
    can_text = f", DepthStatus on {args.can_interface}:{args.can_channel}" if bus is not None else ""
    view_text = f", {view.describe()}" if view is not None else ""
    print(f"serve: pid {os.getpid()}, frame ring {reader.path}, depth ring {writer.path} "
          f"(session {writer.session:016x}), decoder: {decoder}, {lanes} lane(s) x {threads} thread(s)"
          f"{can_text}{view_text}", file=sys.stderr,
          flush=True)
    log = _Log(service, args.log_every)
    try:
        service.run(lambda: stop.is_set() or time.monotonic() >= end, _on_result(log, view, chooser),
                    args.max_frames)
    finally:
        if view is not None:
            view.close()
        if sender is not None:
            sender.stop()
        if bus is not None:
            bus.shutdown()
        wall = time.monotonic() - start
        if args.stats_json is not None:
            import numpy as np

            lat = np.asarray(log.latency_ms)
            args.stats_json.write_text(json.dumps({
                "depth_frames": service.decoded, "seconds": wall, "lanes": lanes, "threads": threads,
                "skipped": log.skipped,
                "torn_total": reader.torn, "decoders": log.decoders, "model_id": f"{service.model_id:08x}",
                "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
                "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None,
                "latency_ms": [round(x, 3) for x in log.latency_ms],
                "published_mono_ns": log.published_ns,
                "status_frames_sent": sender.sent if sender is not None else 0,
                "view_frames": view.published if view is not None else 0,
            }, indent=1) + "\n")
        writer.close()
        reader.close()
    return 0
