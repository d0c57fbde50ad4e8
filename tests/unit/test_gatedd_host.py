"""gatedd end to end in host mode (no CAN, fake GPIO lines): a minimal simulated camera on a UNIX
socket + shared-memory pixels (camera_sim_proto.h), the frame ring read back with RingReader."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from gatedepth import HW_DIR, REPO_ROOT
from gatedepth.rig.fake_camera import FakeCamera
from gatedepth.ring import RingError, RingReader

GATEDD = REPO_ROOT / "build" / "firmware" / "x86_64" / "gatedd"


@pytest.fixture(scope="module")
def gatedd() -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    subprocess.run(["make", "--no-print-directory", "-s", "firmware"], cwd=REPO_ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    return GATEDD


def start(gatedd: Path, tmp: Path, cam: FakeCamera, *extra: str) -> tuple[subprocess.Popen[str], Path]:
    ring = tmp / "ring"
    args = [str(gatedd), "-c", str(HW_DIR / "ecu" / "gatedd.conf"), "--can", "none", "--gpio", "none",
            "--ring", str(ring), *cam.args(), *extra]
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 10
    while True:  # until gatedd has written the ring header
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline
        try:
            RingReader(ring).close()
            return proc, ring
        except RingError:
            time.sleep(0.02)


def stop(proc: subprocess.Popen[str]) -> str:
    proc.terminate()
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return err


def test_frame_sets_with_laser_and_pixels(gatedd, tmp_path):
    cam = FakeCamera(tmp_path)
    proc, ring = start(gatedd, tmp_path, cam, "--autorun", "--vehicle-speed", "30")
    try:
        time.sleep(0.5)
        with RingReader(ring) as r:
            fs = r.wait(2.0)
            assert fs is not None
            fs = r.wait(2.0)  # a whole fresh one
            assert fs is not None
            assert fs.config_id == 1 and fs.laser_on and not fs.synced and not fs.camera_error
            assert fs.gates.tolist() == [[112, 259, 101, 500], [357, 460, 324, 630], [584, 749, 245, 1270]]
            for k in range(4):
                assert int(fs.images[k, 100, 200]) == (fs.seq * 4 + k) % 1024
                assert int(fs.images[k].min()) == int(fs.images[k].max())
            exp = fs.exposure_mono_ns
            assert all(np.diff(exp) > 4_000_000) and exp[0] == fs.mono_time_ns  # 120 Hz ticks
            assert fs.valid()
            n0, t0 = fs.seq, time.monotonic()
            time.sleep(1.0)
            rate = (r.header()["last_seq"] - n0) / (time.monotonic() - t0)
            assert 20 < rate < 40  # 30 frame sets/s
            del fs
    finally:
        err = stop(proc)
        cam.close()
    assert cam.programs[0] == "PROGRAM 1 112 259 101 500 357 460 324 630 584 749 245 1270"
    lasers = {k: {las for _, kk, las in cam.lasers if kk == k} for k in range(4)}
    assert lasers[3] == {0}  # the ambient exposure never has the laser
    assert 1 in lasers[0] and 1 in lasers[2]
    assert "standby -> running" in err or "armed -> running" in err


def test_standstill_captures_without_laser(gatedd, tmp_path):
    cam = FakeCamera(tmp_path)
    proc, ring = start(gatedd, tmp_path, cam, "--autorun", "--vehicle-speed", "0")
    try:
        with RingReader(ring) as r:
            fs = r.wait(3.0)
            assert fs is not None and not fs.laser_on
            del fs
    finally:
        err = stop(proc)
        cam.close()
    assert {las for _, _, las in cam.lasers} == {0}
    assert "-> armed" in err


def test_camera_stall_faults_and_recovers(gatedd, tmp_path):
    cam = FakeCamera(tmp_path)
    proc, ring = start(gatedd, tmp_path, cam, "--autorun", "--vehicle-speed", "30")
    try:
        with RingReader(ring) as r:
            assert r.wait(3.0) is not None
            cam.stalled.set()
            time.sleep(0.3)
            cam.stalled.clear()
            time.sleep(0.5)
            fs = r.wait(2.0)
            assert fs is not None
            del fs
    finally:
        err = stop(proc)
        cam.close()
    assert "interlock: camera_stall set" in err
    assert "running -> fault" in err
    assert "interlock: camera_stall cleared" in err and "fault -> running" in err


def test_camera_gone_exits_nonzero_for_a_restart(gatedd, tmp_path):
    cam = FakeCamera(tmp_path)
    proc, ring = start(gatedd, tmp_path, cam, "--autorun", "--vehicle-speed", "30")
    with RingReader(ring) as r:
        assert r.wait(3.0) is not None
    cam.close()  # the control connection closes
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 1
    assert "camera: control line closed" in err


def test_bad_config_flag_is_named(gatedd):
    out = subprocess.run([str(gatedd), "-c", str(HW_DIR / "ecu" / "gatedd.conf"), "--set",
                          "timing.sensor_rate_hz=fast"], capture_output=True, text=True)
    assert out.returncode == 2
    assert "timing.sensor_rate_hz: 'fast' is not a number" in out.stderr
    helptext = subprocess.run([str(gatedd), "--help"], capture_output=True, text=True, check=True).stdout
    assert "--can IF|none" in helptext and "interlock.camera_timeout_ms" in helptext
