"""`gatedepth record`: frame sets from gatedd's ring as a Gated2Depth-layout dataset, the CAN traffic
as a candump log, optionally RGB from an OAK camera; drops to keep up and counts what it dropped.

It attaches to the running gatedd on the ECU (``--ring``, and ``--interface/--channel`` for the CAN
log). The HIL rig's ``gatedepth-rig record`` starts the simulated chain and records it through
:func:`record_from`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from gatedepth.cli import CommandError
from gatedepth.commands.outputs import check_output_folder, write_error

if TYPE_CHECKING:
    from gatedepth.recorder import DecodedDepth
    from gatedepth.ringview import FrameSetCopy


@dataclass(frozen=True)
class Source:
    """Where the frame sets come from: the ring file, a description for the log and the summary, and
    the CAN frames seen so far (None: no CAN bus)."""

    ring: Path
    where: str
    can_frames: Callable[[], list] | None


def register_recording(p: argparse.ArgumentParser) -> None:
    """The options of every recording, wherever its frame sets come from."""
    p.add_argument("--out", type=Path, required=True, help="dataset folder (created)")
    p.add_argument("--seconds", type=float, default=10.0, help="how long to record")
    p.add_argument("--rgb", action="store_true", help="also record RGB from a Luxonis OAK camera (depthai)")
    p.add_argument("--decode", nargs="?", const="model", choices=("model", "lsq"), default=None,
                   help="also store the decoded depth in depth_compressed/ and the decoder's confidence in "
                        "confidence/ where it gives one: model (the default: the depth service's decode, "
                        "least squares where the model's gates do not match) or lsq")
    p.add_argument("--model", type=Path, default=None,
                   help="INT8 ONNX model with its .json card for --decode model (default: the shipped "
                        "real-time model)")
    p.add_argument("--queue", type=int, default=4, help="frame sets buffered for the writer before dropping")


def register(p: argparse.ArgumentParser) -> None:
    register_recording(p)
    p.add_argument("--ring", type=Path, default=None,
                   help="the running gatedd's ring file (e.g. /dev/shm/gatedepth-ring); required")
    p.add_argument("--interface", default=None, help="python-can interface for the CAN log")
    p.add_argument("--channel", default=None, help="python-can channel for the CAN log")
    p.epilog = ("example: gatedepth record --out data/ecu --ring /dev/shm/gatedepth-ring "
                "--interface socketcan --channel can0 --rgb")


def check_recording(args: argparse.Namespace) -> Path:
    """Validate the common options before anything starts; returns the resolved output folder."""
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise CommandError(f"--seconds must be a number > 0, got {args.seconds}")
    if args.queue < 1:
        raise CommandError(f"--queue must be >= 1, got {args.queue}")
    if args.model is not None:
        if args.decode != "model":
            raise CommandError("--model goes with --decode model")
        if not args.model.is_file():
            raise CommandError(f"--model {args.model}: no such file")
    check_output_folder(args.out, "--out")
    return args.out.resolve()


def depth_decoder(method: str | None, model: Path | None) -> Callable[[FrameSetCopy], DecodedDepth] | None:
    """What ``--decode`` stores per frame set: the depth service's decode for "model" (the model where
    its gate binding holds, least squares with a warning elsewhere, the confidence where the model
    has its card), least squares alone for "lsq"; as the service, no estimate for a set with a
    camera error (a blank image), no confidence for one taken with the laser off. None without
    --decode."""
    if method is None:
        return None
    import numpy as np

    from gatedepth.decoders import DecoderChooser, LsqDecoder
    from gatedepth.depth_service import NOT_DECODED, decode, described, shipped_model
    from gatedepth.gates import GateConfig
    from gatedepth.recorder import DecodedDepth
    from gatedepth.ring import L

    if method == "lsq":
        chooser = DecoderChooser(None, "--decode lsq", LsqDecoder())
    else:
        chooser = DecoderChooser.for_model_file(model if model is not None else shipped_model())
        card = getattr(chooser.model, "card", None)
        what = (f"model {card.name}, confidence: {chooser.model.confidence_note}"  # type: ignore[union-attr]
                if card is not None else f"least squares ({chooser.why_no_model})")
        print(f"record: --decode model: {what}", file=sys.stderr, flush=True)

    def decoder(fs: FrameSetCopy) -> DecodedDepth:
        if fs.meta.flags & L["GD_FRAME_FLAG_CAMERA_ERROR"]:
            return DecodedDepth(np.zeros(fs.images.shape[1:], np.float32), None, NOT_DECODED)
        g = GateConfig.from_ring_fields(fs.meta.gates, fs.meta.config_id)
        name, dec = ("lsq", chooser.lsq) if method == "lsq" else chooser.choose(g)
        depth, _, conf = decode(dec, fs.images, g)
        return DecodedDepth(depth, described(fs.meta.flags, conf), name)

    return decoder


def record_from(args: argparse.Namespace, out: Path,
                attach: Callable[[contextlib.ExitStack], Source]) -> int:
    """Record ``args.seconds`` from the ring ``attach`` opens into ``out`` (checked by
    :func:`check_recording`). ``attach`` registers its own clean-up on the stack; it runs after the
    recording, before the RGB camera closes. Writes ``record.json`` and prints a one-line summary."""
    from gatedepth.recorder import record
    from gatedepth.rgb import RgbUnavailable, open_rgb
    from gatedepth.ringview import RingView

    decoder = depth_decoder(args.decode, args.model)
    with contextlib.ExitStack() as stack:
        rgb = None
        if args.rgb:
            try:
                rgb = open_rgb()
                stack.callback(rgb.close)
            except RgbUnavailable as exc:
                print(f"record: {exc}", file=sys.stderr)
        source = attach(stack)
        try:
            view = RingView(source.ring)
        except OSError as exc:
            raise CommandError(f"--ring {source.ring}: {exc.strerror or exc}") from None
        except ValueError as exc:  # not a frame ring: the message names the file and what is wrong
            raise CommandError(f"--ring {exc}") from None
        print(f"record: {source.where}; {args.seconds:g} s into {out}")
        try:
            stats = record(view, out, args.seconds, source.can_frames, rgb, decoder, args.queue,
                           progress=lambda s: print(f"record: {s.recorded} recorded, {s.dropped} dropped",
                                                    flush=True))
        except OSError as exc:
            raise write_error("--out", args.out, exc) from None
    summary = {"recorded": stats.recorded, "dropped": stats.dropped, "dropped_queue": stats.dropped_queue,
               "dropped_unread": stats.dropped_unread, "first_seq": stats.first_seq,
               "last_seq": stats.last_seq, "can_frames": stats.can_frames, "rgb": stats.rgb,
               "seconds": stats.seconds, "source": source.where}
    (out / "record.json").write_text(json.dumps(summary, indent=2) + "\n")
    can_note = f"{stats.can_frames} CAN frames in can.log" if source.can_frames is not None else "no CAN bus"
    rgb_note = f"{stats.rgb} RGB" if stats.rgb else "no RGB"
    print(f"record: {stats.recorded} frame sets in {stats.seconds:.1f} s, {stats.dropped} dropped to keep "
          f"up, {can_note}, {rgb_note}")
    return 0


def run(args: argparse.Namespace) -> int:
    import can

    if args.ring is None:
        raise CommandError("--ring PATH is required: the ring of a running gatedd "
                           "(the HIL rig's simulated chain records with `gatedepth-rig record`)")
    if not args.ring.exists():
        raise CommandError(f"--ring {args.ring}: no such file (is gatedd running?)")
    if not args.ring.is_file():
        raise CommandError(f"--ring {args.ring}: not a file")
    if (args.interface is None) != (args.channel is None):
        raise CommandError("--interface and --channel go together")
    out = check_recording(args)

    def attach(stack: contextlib.ExitStack) -> Source:
        if not args.interface:
            return Source(args.ring, f"attached to {args.ring}", None)
        frames: list[can.Message] = []

        def keep(m: can.Message) -> None:
            m.timestamp = time.time()
            frames.append(m)

        try:
            bus = can.Bus(interface=args.interface, channel=args.channel)
        except (can.CanError, OSError, ValueError) as exc:
            raise CommandError(f"CAN {args.interface}:{args.channel}: {exc}") from exc
        stack.callback(bus.shutdown)
        notifier = can.Notifier(bus, [keep], timeout=0.1)
        stack.callback(notifier.stop)
        return Source(args.ring, f"attached to {args.ring}", lambda: frames)

    return record_from(args, out, attach)
