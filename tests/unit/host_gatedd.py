"""gatedd in host mode for the runtime's end-to-end tests: the real daemon writes the frame ring, its
sim camera answered by FakeCamera (gatedepth_rig.fake_camera), so that a test can read the images
the camera delivered back by their frame-set number."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from gatedepth import HW_DIR, REPO_ROOT
from gatedepth.ring import RingError, RingReader
from gatedepth_rig.fake_camera import FakeCamera

GATEDD = REPO_ROOT / "build" / "firmware" / "x86_64" / "gatedd"


def build_host_firmware() -> None:
    """gatedd and the ring tools for this host (skips the test without a C compiler)."""
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    for target in ("firmware", "ring-tools"):
        subprocess.run(["make", "--no-print-directory", "-s", target], cwd=REPO_ROOT, check=True,
                       stdout=subprocess.DEVNULL)


# The HIL rig's relaxed camera timeout: FakeCamera answers from a thread of the test process, which
# the decoding lanes keep busy; with the ECU's 30 ms gatedd would blank late exposures (camera error).
CAMERA_TIMEOUT = ["--set", "interlock.camera_timeout_ms=250"]


class Gatedd:
    """gatedd --autorun in host mode, its sim camera answered by FakeCamera (image k of set n = 4n+k)."""

    def __init__(self, tmp: Path, *extra: str) -> None:
        self.cam = FakeCamera(tmp)
        self.ring = tmp / "ring"
        self.proc = subprocess.Popen(
            [str(GATEDD), "-c", str(HW_DIR / "ecu" / "gatedd.conf"), "--can", "none", "--gpio", "none",
             "--ring", str(self.ring), *self.cam.args(), "--autorun", "--vehicle-speed", "30",
             *CAMERA_TIMEOUT, *extra],
            stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 10
        while True:
            assert self.proc.poll() is None, self.proc.stderr.read() if self.proc.stderr else ""
            assert time.monotonic() < deadline, "gatedd wrote no ring header"
            try:
                RingReader(self.ring).close()
                break
            except RingError:
                time.sleep(0.02)

    def stop(self) -> None:
        self.cam.stop.set()  # the camera first: a reply to a gatedd that has gone would fail
        self.cam.thread.join(timeout=5)
        self.proc.terminate()
        self.proc.communicate(timeout=10)
        self.cam.close()


def camera_images(frame_set_seq: int) -> np.ndarray:
    """The four images FakeCamera delivered for frame set ``frame_set_seq``."""
    return np.stack([np.full((720, 1280), (frame_set_seq * 4 + k) % 1024, np.uint16) for k in range(4)])
