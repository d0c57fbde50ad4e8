"""The whole HIL rig: the VM (real SocketCAN + gpio-sim), the simulated camera, the vehicle
simulator and the channels between them; used by the HIL tests, ``gatedepth-rig demo`` and
``gatedepth-rig record``.

    with Rig(work) as rig:                      # boots the VM, camera + vehicle running
        rig.start_daemon(gatedd_args(rig))      # gatedd under the guest supervisor
        ...rig.ring_path (host /dev/shm file of the frame ring), rig.agent.run("gpio_get 0")

Host <-> guest map (see vm.py): CAN line 0 = the vehicle simulator, line 1 = the CAN tool
(``rig.can_channel(1)``), line 2 = the rig's monitor (status, candump log); virtio ports
gd.camera (camera control), gd.agent (commands), gd.events (gpio watcher); ivshmem 0x10 =
camera pixels, 0x11 = frame ring.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path
from types import TracebackType

import can

from gatedepth_rig import REPO_ROOT
from gatedepth_rig.camera_proto import layout
from gatedepth_rig.camera_server import CameraServer, FrameSource
from gatedepth_rig.kernel import CACHE_DIR
from gatedepth_rig.vehicle import VehicleSim
from gatedepth_rig.vm import RigVm, ShmRegion, VmConfig

GUEST_DIR = Path(__file__).resolve().parent / "guest"
GATEDD = REPO_ROOT / "build" / "firmware" / "x86_64" / "gatedd"
# Interlock timeouts in the rig. The ECU's (hw/ecu/gatedd.conf: camera 30 ms, watchdog 20 ms,
# vehicle 100 ms) assume a dedicated core; here the guest's two CPUs are emulated (TCG) on a
# host whose two cores also run the camera simulator and the runtime, and scheduling hiccups of
# 30-100 ms are common, which would flag faults all the time. The logic under test is the
# same; the budgets the scenarios assert are derived from these values.
RIG_TIMEOUTS_MS = {"camera_timeout_ms": 250, "watchdog_timeout_ms": 250, "vehicle_timeout_ms": 400}
# The tool waits this long for each ConfigAck (its default, 1 s, is for a real ECU): the rig's gatedd
# answers from a TCG VM through slcan, and on a loaded host one ack took longer than 1 s.
TOOL_ACK_TIMEOUT_S = 5.0
RIG_SYNC_LOST_MS = 2000
GPIO_LINES = ("laser_en", "trigger", "illum_fault")
CAM_SLOT, RING_SLOT = 0x10, 0x11
RING_REGION = 64 << 20  # >= GD_RING_TOTAL_SIZE, a power of two (ivshmem)


def pow2_at_least(n: int) -> int:
    p = 1
    while p < n:
        p <<= 1
    return p


def build_gpio_watch(cache: Path = CACHE_DIR) -> Path:
    src = GUEST_DIR / "gpio_watch.c"
    out = cache / "guest" / "gpio_watch"
    if out.exists() and out.stat().st_mtime >= src.stat().st_mtime:
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["gcc", "-O2", "-std=c11", "-Wall", "-Wextra", "-Werror", "-o", str(out), str(src)],
                   check=True)
    return out


def no_nagle(bus: can.BusABC) -> None:
    """TCP_NODELAY on an slcan bus's socket:// line (pyserial leaves Nagle on): else a frame
    written while the previous one is unacknowledged waits for QEMU's delayed ACK (40 ms), which
    a USB-serial adapter never does; the vehicle's SYNCs then arrived a steady ~42 ms late."""
    sock = getattr(getattr(bus, "serialPortOrig", None), "_socket", None)
    if isinstance(sock, socket.socket):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class LineChannel:
    """Line-oriented client of one of QEMU's virtio-serial UNIX sockets, lines time-stamped."""

    def __init__(self, path: Path, on_line: object = None) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(str(path))
        self.lines: list[tuple[int, str]] = []
        self.cond = threading.Condition()
        self._on_line = on_line
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        buf = b""
        while True:
            try:
                chunk = self.sock.recv(4096)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            now = time.monotonic_ns()
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode(errors="replace")
                if self._on_line is not None:
                    self._on_line(now, line)  # type: ignore[operator]
                with self.cond:
                    self.lines.append((now, line))
                    if len(self.lines) > 100000:
                        del self.lines[:50000]
                    self.cond.notify_all()

    def send(self, line: str) -> None:
        self.sock.sendall(line.encode() + b"\n")

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()


class Agent:
    """Runs shell commands in the guest (rig-agent.sh)."""

    def __init__(self, path: Path) -> None:
        self.chan = LineChannel(path)
        self._id = 0
        self._lock = threading.Lock()

    def run(self, cmd: str, timeout: float = 30.0, check: bool = True) -> tuple[int, str]:
        with self._lock:
            self._id += 1
            rid = f"r{self._id}"
        with self.chan.cond:
            start = len(self.chan.lines)
        self.chan.send(f"{rid} {cmd}")
        deadline = time.monotonic() + timeout
        out: list[str] = []
        seen = start
        with self.chan.cond:
            while True:
                for _, line in self.chan.lines[seen:]:
                    if line.startswith(f"{rid} | "):
                        out.append(line[len(rid) + 3:])
                    elif line.startswith(f"{rid} rc="):
                        rc = int(line.split("=", 1)[1])
                        if check and rc != 0:
                            raise RuntimeError(f"guest command {cmd!r} failed rc={rc}:\n" + "\n".join(out))
                        return rc, "\n".join(out)
                seen = len(self.chan.lines)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"guest command {cmd!r}: no answer in {timeout} s")
                self.chan.cond.wait(min(left, 0.2))


class GpioEvents:
    """The laser-enable line as the gpio watcher in the guest reports it."""

    def __init__(self, path: Path) -> None:
        self.events: list[tuple[int, int, int]] = []  # (host mono ns received, value, guest mono ns)
        self.cond = threading.Condition()
        self.chan = LineChannel(path, self._line)

    def _line(self, host_ns: int, line: str) -> None:
        parts = line.split()
        if len(parts) == 3 and parts[0] == "GPIO":
            with self.cond:
                self.events.append((host_ns, int(parts[1]), int(parts[2])))
                if len(self.events) > 200000:
                    del self.events[:100000]
                self.cond.notify_all()

    def guest_clock_offset_ns(self) -> int:
        """host CLOCK_MONOTONIC - guest CLOCK_MONOTONIC, estimated as the minimum one-way delay of the
        watcher's reports (each carries the guest time it saw the line; a heartbeat every 0.5 s):
        an upper bound, tight to the fastest virtio-serial hop (well under 1 ms)."""
        with self.cond:
            if not self.events:
                raise RuntimeError("no gpio watcher reports yet")
            return min(h - g for h, _, g in self.events)

    def value(self) -> int | None:
        with self.cond:
            return self.events[-1][1] if self.events else None

    def since(self, host_ns: int) -> list[tuple[int, int, int]]:
        with self.cond:
            return [e for e in self.events if e[0] >= host_ns]

    def wait_value(self, value: int, timeout: float, after_ns: int = 0) -> tuple[int, int, int]:
        """The first report of ``value`` received after ``after_ns`` (host mono)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                for e in self.events:
                    if e[0] >= after_ns and e[1] == value:
                        return e
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"laser line never read {value} in {timeout} s")
                self.cond.wait(min(left, 0.1))


class Monitor(can.Listener):
    """Every frame on the rig's monitor line, time-stamped on the host."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []
        self.cond = threading.Condition()

    def on_message_received(self, msg: can.Message) -> None:
        msg.timestamp = time.time()
        with self.cond:
            self.frames.append(msg)
            if len(self.frames) > 500000:
                del self.frames[:250000]
            self.cond.notify_all()

    def since(self, t: float, can_id: int | None = None) -> list[can.Message]:
        with self.cond:
            return [m for m in self.frames
                    if m.timestamp >= t and (can_id is None or m.arbitration_id == can_id)]



def gatedd_scheduling(unit: Path = REPO_ROOT / "hw" / "ecu" / "gatedd.service") -> list[str]:
    """``chrt`` argv that runs gatedd in the scheduling class its systemd unit gives it on the ECU
    (CPUSchedulingPolicy / CPUSchedulingPriority), so the rig's guest schedules it as a vehicle does."""
    lines = unit.read_text().splitlines()
    keys = dict(line.split("=", 1) for line in lines if "=" in line and not line.startswith("#"))
    policy, priority = keys.get("CPUSchedulingPolicy", "other"), keys.get("CPUSchedulingPriority", "0")
    flags = {"fifo": "-f", "rr": "-r", "other": "-o", "batch": "-b", "idle": "-i"}
    if policy not in flags:
        raise ValueError(f"{unit}: CPUSchedulingPolicy={policy} is not one chrt knows")
    return ["chrt", flags[policy], priority]

class Rig:
    """Boot the rig VM with camera, vehicle and monitor attached."""

    def __init__(self, work: Path, source: FrameSource | None = None, can_lines: int = 3,
                 speed_kph: float = 36.0, drift_ppm: float = 25.0) -> None:
        self.work = Path(work).resolve()
        self.source = source
        self.can_lines = can_lines
        self.speed_kph = speed_kph
        self.drift_ppm = drift_ppm
        tag = f"gd-rig-{os.getpid()}-{int(time.time() * 1000) % 100000}"
        lay = layout()
        self.cam_region = ShmRegion(Path(f"/dev/shm/{tag}-cam"), pow2_at_least(lay.region_size), CAM_SLOT)
        self.ring_region = ShmRegion(Path(f"/dev/shm/{tag}-ring"), RING_REGION, RING_SLOT)
        self.vm: RigVm | None = None
        self.camera: CameraServer | None = None
        self.vehicle: VehicleSim | None = None
        self.agent: Agent | None = None
        self.gpio: GpioEvents | None = None
        self.monitor = Monitor()
        self._buses: list[can.BusABC] = []
        self._notifier: can.Notifier | None = None
        self.boot_seconds = 0.0

    # Paths the daemon uses inside the guest.
    guest_camera_pixels = f"/sys/bus/pci/devices/0000:00:{CAM_SLOT:02x}.0/resource2"
    guest_ring = f"/sys/bus/pci/devices/0000:00:{RING_SLOT:02x}.0/resource2"

    @property
    def ring_path(self) -> Path:
        return self.ring_region.path

    @property
    def vehicle_line(self) -> can.BusABC:
        """The host end of the daemon's CAN line (slcan0), which the vehicle simulator sends on."""
        return self._buses[0]

    def can_channel(self, line: int) -> str:
        assert self.vm is not None
        return f"socket://127.0.0.1:{self.vm.can_ports[line]}"

    def guest_port(self, name: str) -> str:
        assert self.agent is not None
        return self.agent.run(f"port {name}")[1].strip()

    def start(self, timeout: float = 120.0) -> Rig:
        t0 = time.monotonic()
        if self.work.exists():
            shutil.rmtree(self.work)
        self.work.mkdir(parents=True)
        watch = build_gpio_watch()
        (self.work / "rig.env").write_text(
            f"CAN_LINES={self.can_lines}\nGPIO_LINES='{' '.join(GPIO_LINES)}'\nWATCH_LINE=0\n"
            f"WATCH_BIN={watch}\n")
        if self.source is None:
            self.source = FrameSource()
        cfg = VmConfig(run=str(GUEST_DIR / "rig-guest.sh"), work=self.work, can_lines=self.can_lines,
                       ports=["gd.camera", "gd.agent", "gd.events"],
                       shm={"cam": self.cam_region, "ring": self.ring_region})
        self.vm = RigVm(cfg)
        self.vm.start()
        # Attach at once: QEMU drops guest output while no client holds a line.
        self.camera = CameraServer(self.cam_region.path, self.source)
        self.camera.connect_unix(self.vm.port_socket("gd.camera"))
        self.gpio = GpioEvents(self.vm.port_socket("gd.events"))
        for line in range(self.can_lines):
            if line == 1:  # the tool's line: opened by the tool itself
                self._buses.append(None)  # type: ignore[arg-type]
                continue
            bus = can.Bus(interface="slcan", channel=self.can_channel(line), sleep_after_open=0.05)
            no_nagle(bus)
            self._buses.append(bus)
        self.vm.wait_for("RIG-READY", timeout)
        self.agent = Agent(self.vm.port_socket("gd.agent"))
        self.agent.run("true")
        self.vehicle = VehicleSim(self._buses[0], speed_kph=self.speed_kph, drift_ppm=self.drift_ppm).start()
        if self.can_lines > 2:
            self._notifier = can.Notifier(self._buses[2], [self.monitor], timeout=0.1)
        self.boot_seconds = time.monotonic() - t0
        return self

    def stop(self) -> int | None:
        rc = None
        if self.vehicle is not None:
            self.vehicle.stop()
        if self._notifier is not None:
            self._notifier.stop()
        if self.vm is not None and self.agent is not None and self.vm.proc and self.vm.proc.poll() is None:
            try:
                self.agent.run("unsupervise gatedd", timeout=10, check=False)
                self.agent.chan.send("bye exit 0")
                rc = self.vm.wait(30)
            except (TimeoutError, RuntimeError):
                rc = None
        for b in self._buses:
            if b is not None:
                b.shutdown()
        if self.camera is not None:
            self.camera.close()
        if self.vm is not None:
            self.vm.cleanup()
        return rc

    def __enter__(self) -> Rig:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # --- the daemon ---------------------------------------------------------------------------
    def key_file(self) -> Path:
        """The SecOC key shared by gatedd and the CAN tool (made once per rig)."""
        key = self.work / "secoc.key"
        if not key.exists():
            key.write_bytes(os.urandom(16))
            key.chmod(0o600)
        return key

    def daemon_args(self, extra: list[str] | None = None) -> list[str]:
        """gatedd's production config with the rig's interfaces: slcan0, gpio-sim, ivshmem."""
        args = ["-c", str(REPO_ROOT / "hw" / "ecu" / "gatedd.conf"), "--can", "slcan0",
                "--gpio", "label:hil-sim", "--ring", self.guest_ring, "--camera", "sim",
                "--camera-control", self.guest_port("gd.camera"), "--camera-pixels", self.guest_camera_pixels,
                "--key-file", str(self.key_file()), "--set", f"can.sync_lost_ms={RIG_SYNC_LOST_MS}",
                # Persistent across daemon restarts (the guest's / is the read-only host tree).
                "--set", f"can.freshness_file={self.work / 'gatedd-freshness'}"]
        for k, v in RIG_TIMEOUTS_MS.items():
            args += ["--set", f"interlock.{k}={v}"]
        return args + (extra or [])

    def start_daemon(self, args: list[str] | None = None, binary: Path | None = None,
                     scheduling: list[str] | None = None) -> None:
        """gatedd (host-built, run from the read-only host tree) under the guest supervisor, at normal
        priority unless ``scheduling`` (a chrt argv, e.g. :func:`gatedd_scheduling`) says otherwise.
        Not the unit's SCHED_FIFO by default: under TCG gatedd needs most of the guest's CPU, and at
        real-time priority it starves the guest work it waits on (camera agent, slcan lines)."""
        assert self.agent is not None
        exe = binary or GATEDD
        if not exe.exists():
            raise FileNotFoundError(f"{exe}: build it with `make firmware`")
        cmd = " ".join([*(scheduling or []), str(exe), *(self.daemon_args() if args is None else args)])
        self.agent.run(f"supervise gatedd {cmd}")

    def tool(self, *args: str, timeout: float = 60.0, key: Path | None = None,
             state: Path | None = None) -> subprocess.CompletedProcess[str]:
        """`gatedepth can ...` on the tool's CAN line (1), with the rig's key and freshness state
        unless ``key`` / ``state`` name others (a wrong key, a stale or missing freshness file)."""
        import sys

        cmd = [sys.executable, "-m", "gatedepth", "can", *args[:1], "--interface", "slcan",
               "--channel", self.can_channel(1), "--key-file", str(key or self.key_file()),
               "--state-file", str(state or self.work / "tool-freshness.json"),
               "--timeout", str(TOOL_ACK_TIMEOUT_S), *args[1:]]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)

    def daemon_log(self) -> str:
        p = self.work / "gatedd.log"
        return p.read_text(errors="replace") if p.exists() else ""
