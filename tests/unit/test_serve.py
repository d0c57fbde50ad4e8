"""`gatedepth serve` end to end: gatedd in host mode with the fake camera (gatedepth_rig.fake_camera)
writes the frame ring; the service decodes it and publishes depth in the depth ring (read back by the
Python reader and by the C reader, firmware/tests/depth_ring_check.c) and DepthStatus on a python-can
virtual bus. Depth must equal the decoder applied offline to the images the camera delivered."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest
from gatedepth import REPO_ROOT
from gatedepth.can import depth_status
from gatedepth.cli import main
from gatedepth.decoders import LsqDecoder
from gatedepth.depth_ring import D, DepthRingReader, encode_confidence
from gatedepth.depth_service import FALLBACK_CODE, NOT_DECODED, Decoded, DepthService, shipped_model
from gatedepth.gates import GateConfig, default_gates
from gatedepth.ring import RingReader
from host_gatedd import Gatedd, build_host_firmware, camera_images
from repackaged_models import nan_output_model

CHECK = REPO_ROOT / "build" / "firmware" / "x86_64" / "tests" / "depth_ring_check"
OTHER_GATES = ["--set", "gates.config_id=42", "--set", "gates.slice0=120 259 101 500"]


@pytest.fixture(scope="module")
def built() -> None:
    build_host_firmware()


def c_latest(path: Path) -> dict[str, str]:
    out = subprocess.run([str(CHECK), str(path), "latest"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stdout + out.stderr
    words = out.stdout.split()
    return dict(zip(words[::2], words[1::2], strict=True))


def test_serve_publishes_the_models_depth_and_reports_on_can(built, tmp_path, capsys):
    model = shipped_model()
    if model is None:
        pytest.skip("no shipped INT8 model")
    from gatedepth.model_runtime import ModelDecoder

    channel = f"gd-serve-{id(tmp_path):x}"
    rx = can.Bus(interface="virtual", channel=channel)
    frames: list[can.Message] = []
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            m = rx.recv(0.05)
            if m is not None:
                frames.append(m)

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    g = Gatedd(tmp_path)
    dring = tmp_path / "dring"
    stats = tmp_path / "stats.json"
    try:
        rc = main(["serve", "--ring", str(g.ring), "--depth-ring", str(dring), "--max-frames", "4",
                   "--lanes", "2", "--threads", "1", "--can-interface", "virtual", "--can-channel", channel,
                   "--stats-json", str(stats), "--log-every", "0", "--require-model"])
        assert rc == 0
    finally:
        g.stop()
        stop.set()
        listener.join()
        rx.shutdown()
    err = capsys.readouterr().err
    decoder = ModelDecoder(model, threads=2)
    model_id = int(decoder.card.sha256[:8], 16)
    assert f"model {decoder.card.name} id {model_id:08x}, 2 lane(s) x 1 thread(s)" in err
    s = json.loads(stats.read_text())
    assert s["depth_frames"] == 4 and s["decoders"] == {"model": 4} and s["model_id"] == f"{model_id:08x}"
    assert (s["lanes"], s["threads"]) == (2, 1)

    with DepthRingReader(dring) as r:
        assert r.last_seq() == 4
        f = r.latest()
        assert f is not None and f.seq == 4
        meta = f.meta
        assert meta.fallback == FALLBACK_CODE["none"] and meta.model_id == model_id and meta.config_id == 1
        assert f.meta.flags & D["GD_DEPTH_FLAG_LASER_ON"] and f.has_confidence
        # the times of the chain, in order (one CLOCK_MONOTONIC on this host)
        assert meta.exposure_mono_ns < meta.last_exposure_mono_ns < meta.read_mono_ns <= meta.done_mono_ns
        images = camera_images(f.meta.frame_set_seq)
        want, valid, conf = decoder.decode_with_confidence(images[:3], images[3], default_gates())
        np.testing.assert_allclose(f.depth, np.where(valid, want, 0.0), rtol=0, atol=1e-4)
        assert f.valid_pixels == int(np.count_nonzero(f.depth > 0))
        # the model's confidence, coded into the plane (0 = no estimate, 1..254 = 0..1)
        assert conf is not None
        plane = np.empty(conf.shape, np.uint8)
        encode_confidence(valid, conf, plane)
        np.testing.assert_array_equal(f.confidence, plane)
        assert (plane >= 1).all() and len(np.unique(plane)) > 1
        # a C consumer reads the same frame, byte for byte
        c = c_latest(dring)
        assert int(c["seq"]) == 4 and int(c["frame_set_seq"]) == f.meta.frame_set_seq
        assert int(c["session"], 16) == f.session and int(c["frame_session"], 16) == f.meta.frame_session
        assert int(c["model_id"], 16) == model_id and int(c["fallback"]) == 0
        assert int(c["done"]) == f.meta.done_mono_ns and int(c["valid_pixels"]) == f.valid_pixels
        assert c["depth_sha256"] == hashlib.sha256(f.depth.tobytes()).hexdigest()
        assert c["confidence_sha256"] == hashlib.sha256(f.confidence.tobytes()).hexdigest()

    status = [depth_status.decode(m.data) for m in frames if m.arbitration_id == 0x402]
    assert len(status) >= 2 and len(status) == s["status_frames_sent"]
    assert all(m.dlc == 8 and not m.is_extended_id for m in frames)
    assert [x.alive_counter for x in status] == [i % 16 for i in range(len(status))]
    last = status[-1]
    assert last.state == "running" and last.fallback == "none" and last.model_id16 == model_id >> 16
    assert last.decode_rate_hz > 0 and 0 < last.latency_p50_ms <= last.latency_max_ms


def test_gate_mismatch_falls_back_to_least_squares(built, tmp_path, capsys):
    g = Gatedd(tmp_path, *OTHER_GATES)
    dring = tmp_path / "dring"
    try:
        rc = main(["serve", "--ring", str(g.ring), "--depth-ring", str(dring), "--max-frames", "2",
                   "--log-every", "0", "--stats-json", str(tmp_path / "stats.json")])
        assert rc == 0
    finally:
        g.stop()
    err = capsys.readouterr().err
    assert "config id 42" in err and "falling back to least squares" in err
    assert json.loads((tmp_path / "stats.json").read_text())["decoders"] == {"lsq": 2}
    with DepthRingReader(dring) as r:
        f = r.latest()
        assert f is not None and f.meta.config_id == 42
        assert f.meta.fallback == FALLBACK_CODE["gate_mismatch"]
        assert f.meta.model_id != 0  # a model is loaded, it just is not bound to these gates
        images = camera_images(f.meta.frame_set_seq)
        fields = [[120, 259, 101, 500], [357, 460, 324, 630], [584, 749, 245, 1270]]
        gates = GateConfig.from_ring_fields(fields, 42)
        want, valid = LsqDecoder().decode(images[:3], images[3], gates)
        np.testing.assert_array_equal(f.depth, np.where(valid, want, 0.0).astype(np.float32))


def test_no_model_is_reported_as_such(built, tmp_path):
    g = Gatedd(tmp_path)
    try:
        assert main(["serve", "--ring", str(g.ring), "--depth-ring", str(tmp_path / "dring"),
                     "--max-frames", "1", "--no-model", "--log-every", "0"]) == 0
    finally:
        g.stop()
    with DepthRingReader(tmp_path / "dring") as r:
        f = r.latest()
        assert f is not None and f.meta.fallback == FALLBACK_CODE["no_model"] and f.meta.model_id == 0


def test_the_faster_graph_is_built_only_after_the_first_depth_frame(built, tmp_path, monkeypatch):
    """On one slow core (the emulated ECU) building the faster graph at start would delay the first
    depth frame, which the health check waits for: serve starts it once that frame is published."""
    from gatedepth.depth_stats import DepthStats
    from gatedepth.model_runtime import ModelDecoder

    published: list[int] = []
    starts: list[tuple[int, bool]] = []
    add, start = DepthStats.add, ModelDecoder.start_fast_graph

    def counting_add(self: DepthStats, *a: object) -> None:
        add(self, *a)  # type: ignore[arg-type]
        published.append(1)

    def recording_start(self: ModelDecoder) -> None:
        starts.append((len(published), self.fast_graph_settled.is_set()))
        start(self)

    monkeypatch.setattr(DepthStats, "add", counting_add)
    monkeypatch.setattr(ModelDecoder, "start_fast_graph", recording_start)
    g = Gatedd(tmp_path)
    try:
        assert main(["serve", "--ring", str(g.ring), "--depth-ring", str(tmp_path / "dring"), "--max-frames",
                     "3", "--lanes", "1", "--threads", "1", "--log-every", "0", "--require-model"]) == 0
    finally:
        g.stop()
    assert len(published) == 3 and starts, starts
    assert starts[0] == (1, False), starts  # after the first frame, nothing built before it
    assert [n for n, _ in starts] == [1, 2, 3]  # called on each result; it starts the build once


def refused_at_start(model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """`serve --require-model` with ``model``: exits 1 before the depth ring exists; its stderr."""
    dring = tmp_path / "dring"
    rc = main(["serve", "--ring", str(tmp_path / "ring"), "--depth-ring", str(dring),
               "--model", str(model), "--require-model"])
    err = capsys.readouterr().err
    assert rc == 1 and "cannot load the INT8 model" in err, err
    assert not dring.exists()
    return err


def test_a_broken_model_is_refused_before_anything_is_written(tmp_path, capsys):
    model = shipped_model()
    if model is None:
        pytest.skip("no shipped INT8 model")
    broken = tmp_path / model.name
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0xFF
    broken.write_bytes(bytes(data))
    shutil.copy(model.with_suffix(".json"), broken.with_suffix(".json"))
    assert "sha256" in refused_at_start(broken, tmp_path, capsys)


def test_a_model_that_loads_but_fails_its_self_test_is_refused_before_anything_is_written(tmp_path, capsys):
    # matches its card and loads: in standby (no frame sets) only the self-test can tell
    err = refused_at_start(nan_output_model(tmp_path / "model"), tmp_path, capsys)
    assert "probe pixels without a finite depth" in err


def test_missing_frame_ring_and_bad_can_are_named(tmp_path, capsys):
    rc = main(["serve", "--ring", str(tmp_path / "none"), "--depth-ring", str(tmp_path / "dring"),
               "--no-model", "--ring-timeout", "0.2"])
    assert rc == 1 and "no frame ring appeared (is gatedd running?)" in capsys.readouterr().err
    rc = main(["serve", "--ring", str(tmp_path / "none"), "--no-model", "--can-interface", "nosuchbus"])
    assert rc == 1 and "--can-interface nosuchbus" in capsys.readouterr().err


def test_the_rigs_depth_runtime_is_the_same_loop(built, tmp_path):
    """`python -m gatedepth_rig.depth_runtime` (what the HIL rig runs) records each result and, with
    --depth-ring, publishes the same depth as the service."""
    g = Gatedd(tmp_path)
    out, dring = tmp_path / "rt", tmp_path / "dring"
    try:
        subprocess.run([sys.executable, "-m", "gatedepth_rig.depth_runtime", "--ring", str(g.ring), "--out",
                        str(out), "--max-results", "3", "--save-every", "1", "--nice", "0", "--depth-ring",
                        str(dring)], check=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    finally:
        g.stop()
    lines = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert lines[0]["event"] == "start" and lines[0]["model"] is False  # no --model: least squares
    res = lines[1:]
    assert len(res) == 3 and [r["depth_seq"] for r in res] == [1, 2, 3]
    assert all(r["decoder"] == "lsq" and r["config_id"] == 1 and r["saved"] for r in res)
    assert [r["seq"] for r in res] == sorted({r["seq"] for r in res})
    for r in res:  # the digests are of the images the camera delivered for that frame set
        want = [hashlib.sha256(im.tobytes()).hexdigest()[:16] for im in camera_images(r["seq"])]
        assert r["digest"] == want
    with DepthRingReader(dring) as reader:
        f = reader.latest()
        assert f is not None and f.seq == 3 and f.meta.frame_set_seq == res[-1]["seq"]
        saved = np.load(out / "depth" / f"{res[-1]['session']}-{res[-1]['seq']}.npy")
        np.testing.assert_array_equal(saved, f.depth.astype(np.float16))
        assert f.meta.fallback == FALLBACK_CODE["no_model"]


class ConfidentDecoder:
    """A stand-in model that also gives a confidence plane (the hook decoders may implement)."""

    class card:  # what DepthService reads of a model: its card's sha256
        sha256 = "0badc0de" + "0" * 56

    def matches(self, gates: GateConfig) -> bool:
        return True

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        raise AssertionError("decode_with_confidence must be preferred")

    def decode_with_confidence(self, slices: np.ndarray, ambient: np.ndarray | None,
                               gates: GateConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        depth = slices[0].astype(np.float32) / 10.0
        valid = slices[0] % 5 != 0
        return depth, valid, (slices[1] % 254).astype(np.float32) / 253.0


def test_a_decoders_confidence_goes_into_the_ring(built, tmp_path):
    from gatedepth.decoders import DecoderChooser
    from gatedepth.depth_ring import DepthRingWriter
    from gatedepth.depth_service import DepthService

    ring = tmp_path / "ring"
    writer_tool = REPO_ROOT / "build" / "firmware" / "x86_64" / "tests" / "ring_writer"
    subprocess.run([str(writer_tool), str(ring), "3"], check=True, capture_output=True)
    reader = RingReader(ring)
    service = DepthService(reader, DecoderChooser(ConfidentDecoder()), DepthRingWriter(tmp_path / "dring"))
    r = service.step(timeout_s=2.0)
    assert r is not None and r.fs.seq == 3 and r.decoder == "model" and r.fallback == "none"
    assert service.model_id == 0x0BADC0DE and r.depth_seq == 1
    with DepthRingReader(tmp_path / "dring") as dr:
        f = dr.latest()
        assert f is not None and f.has_confidence
        assert f.meta.model_id == 0x0BADC0DE and f.meta.frame_set_seq == 3
        s0, s1 = r.fs.images[0], r.fs.images[1]  # ring_writer's pixel formula, copied whole
        valid = s0 % 5 != 0
        np.testing.assert_array_equal(f.depth, np.where(valid, s0.astype(np.float32) / 10.0, 0.0))
        code = 1 + np.rint((s1 % 254).astype(np.float32) / 253.0 * 253).astype(np.uint8)
        np.testing.assert_array_equal(f.confidence, np.where(valid & (s0 > 0), code, 0))
    reader.close()


class NeverDecoder(ConfidentDecoder):
    """A stand-in model that must not be asked: every call fails the test."""

    def decode_with_confidence(self, slices: np.ndarray, ambient: np.ndarray | None,
                               gates: GateConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise AssertionError("a frame set with a camera error must not be decoded")


def test_a_frame_set_with_a_camera_error_is_published_without_an_estimate(built, tmp_path):
    """gatedd blanks an exposure the camera did not deliver in time and flags the set: its depth frame
    must say so and hold no estimate, not depth read from a blank image (nor a confidence)."""
    from gatedepth.decoders import DecoderChooser
    from gatedepth.depth_ring import DepthRingWriter

    g = Gatedd(tmp_path)
    reader = RingReader(g.ring)
    try:
        g.cam.stalled.set()  # EXPOSE goes unanswered: each exposure times out
        deadline = time.monotonic() + 10
        while (fs := reader.latest()) is None or not fs.camera_error:
            assert time.monotonic() < deadline, "gatedd published no frame set with a camera error"
            time.sleep(0.05)
        service = DepthService(reader, DecoderChooser(NeverDecoder()), DepthRingWriter(tmp_path / "dring"))
        r = service.step(timeout_s=5.0)
    finally:
        g.cam.stalled.clear()
        g.stop()
        reader.close()
    assert r is not None and r.fs.camera_error and r.decoder == NOT_DECODED
    assert r.confidence is None and not r.valid.any()
    with DepthRingReader(tmp_path / "dring") as dr:
        f = dr.latest()
        assert f is not None and f.meta.frame_set_seq == r.fs.seq
        assert f.meta.flags & D["GD_DEPTH_FLAG_CAMERA_ERROR"] and not f.has_confidence
        assert not f.meta.flags & D["GD_DEPTH_FLAG_LASER_ON"]  # the stall interlock turned it off
        assert not f.depth.any() and not f.confidence.any() and f.valid_pixels == 0
    c = c_latest(tmp_path / "dring")  # the C reader sees the flag and the empty planes
    assert int(c["flags"]) & 0x8 and int(c["valid_pixels"]) == 0
    assert c["depth_sha256"] == hashlib.sha256(bytes(D["GD_DRING_DEPTH_SIZE"])).hexdigest()


def test_a_frame_set_taken_with_the_laser_off_has_no_confidence(built, tmp_path):
    """At standstill the interlock keeps the laser off: the decoder still answers, but its confidence,
    measured on frame sets lit by the laser, does not describe this one: the plane reads "unknown"."""
    from gatedepth.decoders import DecoderChooser
    from gatedepth.depth_ring import DepthRingWriter

    g = Gatedd(tmp_path, "--vehicle-speed", "0")
    reader = RingReader(g.ring)
    try:
        dring = DepthRingWriter(tmp_path / "dring")
        r = DepthService(reader, DecoderChooser(ConfidentDecoder()), dring).step(timeout_s=5.0)
    finally:
        g.stop()
        reader.close()
    assert r is not None and not r.fs.laser_on and not r.fs.camera_error and r.decoder == "model"
    assert r.confidence is None
    with DepthRingReader(tmp_path / "dring") as dr:
        f = dr.latest()
        assert f is not None and f.meta.frame_set_seq == r.fs.seq and not f.has_confidence
        assert not f.meta.flags & (D["GD_DEPTH_FLAG_LASER_ON"] | D["GD_DEPTH_FLAG_CAMERA_ERROR"])
        s0 = r.fs.images[0]
        valid = (s0 % 5 != 0) & (s0 > 0)
        np.testing.assert_array_equal(f.depth, np.where(valid, s0.astype(np.float32) / 10.0, 0.0))
        np.testing.assert_array_equal(f.confidence, np.where(valid, D["GD_DEPTH_CONF_UNKNOWN"], 0))


class UnevenDecoder:
    """Least squares that takes 150 ms on odd frame sets and none on even ones: with two lanes the
    even set read after an odd one is done first and must wait its turn to be published."""

    def __init__(self, fail_on: int = -1) -> None:
        self.lsq, self.fail_on = LsqDecoder(), fail_on
        self.done_order: list[int] = []
        self.lock = threading.Lock()

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        n = int(slices[0, 0, 0]) // 4  # FakeCamera: image k of set n is 4n + k (mod 1024)
        if 0 <= self.fail_on <= n:
            raise ValueError(f"cannot decode frame set {n}")
        time.sleep(0.15 if n % 2 else 0.0)
        out = self.lsq.decode(slices, ambient, gates)
        with self.lock:
            self.done_order.append(n)
        return out


def lane_service(g: Gatedd, dec: UnevenDecoder, dring: Path | None) -> DepthService:
    from gatedepth.decoders import DecoderChooser
    from gatedepth.depth_ring import DepthRingWriter

    chooser = DecoderChooser(None, "a test decoder", lsq=dec)
    return DepthService(RingReader(g.ring), chooser, DepthRingWriter(dring) if dring else None, lanes=2)


@pytest.mark.filterwarnings("ignore:config id 1. no INT8 model")
def test_two_lanes_publish_in_the_order_the_frame_sets_were_read(built, tmp_path):
    g = Gatedd(tmp_path)
    dec = UnevenDecoder()
    results: list[Decoded] = []
    try:
        service = lane_service(g, dec, tmp_path / "dring")
        n = service.run(lambda: False, lambda r: results.append(r) or None, max_results=8, timeout_s=2.0)
        service.reader.close()
    finally:
        g.stop()
    assert n == 8 and service.decoded == 8
    seqs = [r.fs.seq for r in results]
    assert seqs == sorted(seqs) and len(set(seqs)) == 8
    assert [r.depth_seq for r in results] == list(range(1, 9))
    assert dec.done_order != sorted(dec.done_order)  # the lanes did overlap and finish out of order
    for r in results:  # each published depth is its own frame set's, not the other lane's
        images = camera_images(r.fs.seq)
        want, valid = LsqDecoder().decode(images[:3], images[3], r.gates)
        np.testing.assert_array_equal(r.depth, np.where(valid, want, 0.0).astype(np.float32))
    with DepthRingReader(tmp_path / "dring") as reader:
        f = reader.latest()
        assert f is not None and f.seq == 8 and f.meta.frame_set_seq == seqs[-1]


@pytest.mark.filterwarnings("ignore:config id 1. no INT8 model")
def test_a_lane_that_fails_stops_the_service_with_its_error(built, tmp_path):
    g = Gatedd(tmp_path)
    published: list[int] = []
    try:
        reader = RingReader(g.ring)
        first = reader.header()["last_seq"]
        reader.close()
        service = lane_service(g, UnevenDecoder(fail_on=first + 3), None)
        with pytest.raises(ValueError, match="cannot decode frame set") as failure:
            service.run(lambda: False, lambda r: published.append(r.fs.seq) or None, max_results=50,
                        timeout_s=2.0)
        service.reader.close()
    finally:
        g.stop()
    failed_at = int(str(failure.value).split()[-1])
    assert failed_at >= first + 3 and published == sorted(published)
    assert published and max(published) < failed_at  # nothing after the failed set was published
    assert len(published) < 50  # it stopped reading at the failure


def test_lanes_and_threads_share_out_the_cpus():
    from gatedepth.cli import CommandError
    from gatedepth.commands.serve import MAX_AUTO_LANES, lanes_and_threads

    assert lanes_and_threads(0, 0, cpus=2) == (2, 1)
    assert lanes_and_threads(0, 0, cpus=1) == (1, 1)
    assert lanes_and_threads(0, 0, cpus=8) == (MAX_AUTO_LANES, 8 // MAX_AUTO_LANES)
    assert lanes_and_threads(1, 0, cpus=2) == (1, 2)
    assert lanes_and_threads(3, 2, cpus=2) == (3, 2)  # given values are kept
    with pytest.raises(CommandError, match="--lanes and --threads must be >= 0"):
        lanes_and_threads(-1, 0)
    with pytest.raises(ValueError, match="lanes must be >= 1"):
        DepthService(None, None, lanes=0)  # type: ignore[arg-type]


def test_the_depth_refinement_is_on_unless_turned_off(capsys):
    import argparse

    from gatedepth.commands import serve

    parser = argparse.ArgumentParser()
    serve.register(parser)
    on = serve._chooser(parser.parse_args(["--lanes", "1"]), 1)
    assert on.model is not None and on.model.refiner is not None
    assert "serve: depth refinement: guided median" in capsys.readouterr().err
    off = serve._chooser(parser.parse_args(["--refine", "off"]), 1)
    assert off.model is not None and off.model.refiner is None
    assert "depth refinement: not used" in capsys.readouterr().err


def test_the_confidence_is_on_unless_turned_off(capsys):
    import argparse

    from gatedepth.commands import serve

    parser = argparse.ArgumentParser()
    serve.register(parser)
    on = serve._chooser(parser.parse_args([]), 1)
    assert on.model is not None and on.model.confidence is not None
    assert "serve: confidence: depth_confidence.json" in capsys.readouterr().err
    off = serve._chooser(parser.parse_args(["--confidence", "off"]), 1)
    assert off.model is not None and off.model.confidence is None and off.model.refiner is not None
    assert "serve: confidence: not used" in capsys.readouterr().err
    images = camera_images(5)
    depth, valid, conf = off.model.decode_with_confidence(images[:3], images[3], default_gates())
    assert conf is None and valid.all()  # the depth service then stores "unknown" (GD_DEPTH_CONF_UNKNOWN)
