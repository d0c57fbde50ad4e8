"""The emulated arm64 ECU: Debian's arm64 kernel under qemu-system-aarch64 (-M virt, TCG), a
busybox initramfs that is the ECU's platform (hw/update's boot, install and health scripts,
openssl, can-utils, libgpiod tools, the glibc gatedd needs; with ``python=True`` also Debian's
CPython 3.11 and the C++ runtime that the slot's depth service runs on) and the partitioned disk of
``gdflash.disk``. No network: bundles come in over a read-only 9p share, results go out on the
serial console as "ECU-..." lines; a test cuts the power by killing QEMU when a line appears.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from gdflash import CACHE, HW_UPDATE, FlashError, run

if TYPE_CHECKING:  # the HIL rig's kernel fetch, imported where a kernel is fetched
    from gatedepth_rig.kernel import Kernel

# arm64 Debian packages of the ECU's userland, fetched with apt-get download.
USERLAND_DEBS = ("busybox-static", "openssl", "libssl3", "can-utils", "gpiod", "libgpiod2")
TOOLS = ("usr/bin/openssl", "usr/bin/candump", "usr/bin/cansend", "usr/bin/gpioget", "usr/bin/gpioinfo")
MODULES = (
    "virtio_pci",
    "virtio_blk",
    "crc32c_generic",
    "ext4",
    "9pnet_virtio",
    "9p",
    "can",
    "can_raw",
    "vcan",
)
LIB_DIRS = ("/usr/aarch64-linux-gnu/lib", "/usr/lib/aarch64-linux-gnu")
# The platform's Python for the slot's depth service (bin/gatedepth): Debian 12's CPython 3.11 and
# the C++ runtime onnxruntime's extension links against, sqlite3 (cantools imports diskcache).
PYTHON_DEBS = ("python3.11-minimal", "libpython3.11-minimal", "libpython3.11-stdlib", "libffi8", "zlib1g",
               "libexpat1", "libsqlite3-0", "libstdc++6", "libgcc-s1")
# What the slot's extension modules link against beyond the platform's own files: the C++ runtime
# (onnxruntime) and glibc's libpthread/libdl/librt (empty since glibc 2.34, still named by manylinux
# wheels built against older glibc).
PYTHON_LIBS = ("libstdc++.so.6", "libgcc_s.so.1", "libpthread.so.0", "libdl.so.2", "librt.so.1")
# Left out of the platform's stdlib: tests, tools and front ends nothing on the ECU imports.
STDLIB_SKIP = ("test", "idlelib", "tkinter", "turtledemo", "lib2to3", "ensurepip", "pydoc_data",
               "config-3.11-aarch64-linux-gnu")
CONSOLE_MARK = "ECU-"
# hw/update's tools in the ECU platform: commands in /usr/sbin, the health check's in /usr/lib/gatedepth
PLATFORM_TOOLS = ("ecu-bootstate", "ecu-install", "ecu-verify-slot", "ecu-confirm")
HEALTH_TOOLS = ("health-check", "can-decode")


def _apt_download(name: str, debs: Path) -> Path:
    debs.mkdir(parents=True, exist_ok=True)
    found = sorted(debs.glob(f"{name}_*_arm64.deb"), key=lambda p: p.stat().st_mtime)
    if not found:
        run(["apt-get", "download", "-q", f"{name}:arm64"], cwd=debs)
        found = sorted(debs.glob(f"{name}_*_arm64.deb"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise FlashError(f"apt-get download {name}:arm64 left no .deb in {debs}")
    return found[-1]


def userland(cache: Path = CACHE, debs: tuple[str, ...] = USERLAND_DEBS, name: str = "userland") -> Path:
    """Unpacked arm64 userland debs (cached)."""
    root = cache / name
    stamp = root / ".done"
    if stamp.exists() and stamp.read_text() == " ".join(debs) + "\n":
        return root
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    for deb in debs:
        run(["dpkg", "-x", str(_apt_download(deb, cache / "debs")), str(root)])
    stamp.write_text(" ".join(debs) + "\n")
    return root


def python_userland(cache: Path = CACHE) -> Path:
    """Debian's arm64 CPython 3.11, its stdlib byte-compiled here (unchecked hash-based .pyc: the
    ECU's TCG boot would otherwise compile every module it imports, at every start); cached."""
    root = userland(cache, PYTHON_DEBS, "userland-python")  # a new deb list unpacks afresh
    if (root / ".compiled").exists():
        return root
    stdlib = root / "usr" / "lib" / "python3.11"
    for name in STDLIB_SKIP:
        shutil.rmtree(stdlib / name, ignore_errors=True)
    if sys.version_info[:2] != (3, 11):
        raise FlashError(f"byte-compiling the ECU's CPython 3.11 stdlib needs 3.11 here, not {sys.version}")
    run([sys.executable, "-m", "compileall", "-q", "-j", "0", "--invalidation-mode", "unchecked-hash",
         str(stdlib)])
    (root / ".compiled").write_text("ok\n")
    return root


def _python_files(py: Path, stage: Path, search: list[Path]) -> list[Path]:
    """Copy the interpreter and its stdlib into ``stage``; returns the ELF files whose libraries the
    image must carry (extension modules whose libraries the platform lacks are left out)."""
    (stage / "usr/bin").mkdir(parents=True, exist_ok=True)
    (stage / "usr/bin/python3.11").unlink(missing_ok=True)
    shutil.copy2(py / "usr/bin/python3.11", stage / "usr/bin/python3.11")
    elfs = [py / "usr/bin/python3.11"]
    src = py / "usr/lib/python3.11"
    for f in sorted(src.rglob("*")):
        rel = f.relative_to(src)
        if f.is_dir() or f.is_symlink():
            continue
        if f.suffix == ".so":
            try:
                lib_closure([f], search)
            except FlashError:
                continue  # _curses, _dbm, _sqlite3, ...: libraries the ECU platform has no use for
            elfs.append(f)
        dst = stage / "usr/lib/python3.11" / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.unlink(missing_ok=True)  # a stage hard-linked to a cached tree: never write through
        shutil.copy2(f, dst)
    return elfs


def stage_python(stage: Path, search: list[Path], cache: Path = CACHE) -> dict[str, Path]:
    """The platform's CPython 3.11 (interpreter, byte-compiled stdlib) into ``stage``; returns
    soname -> file of every shared library it and the slot's extension modules need (the
    platform's Python: the busybox initramfs and the Debian systemd root alike)."""
    py = python_userland(cache)
    search = [py / "usr/lib/aarch64-linux-gnu", py / "lib/aarch64-linux-gnu", *search]
    elfs = _python_files(py, stage, search)
    libs = lib_closure(elfs, search)
    # needed by the slot's extension modules (onnxruntime), not by the platform's own files
    libs.update(lib_closure([_find(lib, search) for lib in PYTHON_LIBS], search))
    libs.update({lib: _find(lib, search) for lib in PYTHON_LIBS})
    return libs


def _needed(elf: Path) -> list[str]:
    out = run(["aarch64-linux-gnu-readelf", "-d", str(elf)])
    return [line.split("[", 1)[1].split("]", 1)[0] for line in out.splitlines() if "(NEEDED)" in line]


def lib_closure(elfs: list[Path], search: list[Path]) -> dict[str, Path]:
    """soname -> file for every shared library the ELFs need, transitively."""
    found: dict[str, Path] = {}
    todo = [n for e in elfs for n in _needed(e)]
    while todo:
        name = todo.pop()
        if name in found:
            continue
        for d in search:
            if (d / name).exists():
                found[name] = (d / name).resolve()
                todo.extend(_needed(found[name]))
                break
        else:
            raise FlashError(
                f"shared library {name} (needed by the ECU userland or gatedd) not found in {search}"
            )
    return found


def _find(soname: str, search: list[Path]) -> Path:
    for d in search:
        if (d / soname).exists():
            return (d / soname).resolve()
    raise FlashError(f"shared library {soname} not found in {search}")


@dataclass(frozen=True)
class EcuImage:
    kernel: Path
    initrd: Path
    release: str


def stage_modules(kernel: Kernel, names: tuple[str, ...], stage: Path) -> None:
    """The kernel modules ``names`` and what they depend on into the initramfs ``stage``
    (lib/modules/...), with etc/gatedepth/modules listing them in load order for its /init."""
    from gatedepth_rig.kernel import module_closure  # the HIL rig's kernel fetch

    mods = module_closure(kernel, list(names))
    for m in mods:
        dst = stage / "lib" / "modules" / m
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(kernel.modules_dir / m, dst)
    (stage / "etc" / "gatedepth" / "modules").write_text("".join(f"{m}\n" for m in mods))


def _cpio(folder: Path, out: Path) -> None:
    files = subprocess.run(
        ["find", ".", "-mindepth", "1"], cwd=folder, capture_output=True, check=True
    ).stdout
    with out.open("wb") as f:
        proc = subprocess.run(
            ["cpio", "-o", "-H", "newc", "--owner", "0:0", "--quiet"],
            cwd=folder,
            input=files,
            stdout=f,
            stderr=subprocess.PIPE,
        )
    if proc.returncode != 0:
        raise FlashError(f"cpio of {folder} failed: {proc.stderr.decode()[-500:]}")


def build_image(
    keyring: Path, gatedd_elfs: list[Path], out: Path, cache: Path = CACHE, python: bool = False
) -> EcuImage:
    """Kernel + initramfs for the emulated ECU, with ``keyring`` as its bundle trust anchor and the
    shared libraries the given gatedd builds need; ``python``: with the platform's CPython 3.11
    (the depth service's interpreter; ~35 MB more to unpack at every boot). ~1 s (python: ~3 s)
    once the downloads are cached."""
    from gatedepth_rig.kernel import fetch_kernel  # the HIL rig's kernel fetch

    kernel = fetch_kernel("arm64")
    ul = userland(cache)
    stage = out / "initramfs"
    shutil.rmtree(stage, ignore_errors=True)
    for d in (
        "bin",
        "etc/gatedepth",
        "usr/sbin",
        "usr/lib/gatedepth",
        "lib/aarch64-linux-gnu",
        "usr/lib/ssl",
    ):
        (stage / d).mkdir(parents=True)
    shutil.copy2(ul / "bin" / "busybox", stage / "bin" / "busybox")
    (stage / "bin" / "sh").symlink_to("busybox")  # the scripts' interpreter; /init installs the rest
    shutil.copy2(HW_UPDATE / "ecu-boot", stage / "init")
    for tool in PLATFORM_TOOLS:
        shutil.copy2(HW_UPDATE / tool, stage / "usr" / "sbin" / tool)
    for tool in HEALTH_TOOLS:
        shutil.copy2(HW_UPDATE / tool, stage / "usr" / "lib" / "gatedepth" / tool)
    shutil.copy2(HW_UPDATE / "slots.conf", stage / "etc" / "gatedepth" / "slots.conf")
    shutil.copy2(keyring, stage / "etc" / "gatedepth" / "keyring.pem")
    (stage / "usr" / "lib" / "ssl" / "openssl.cnf").write_text("# empty: defaults\n")
    tools = [ul / t for t in TOOLS]
    for t in tools:
        (stage / t.relative_to(ul)).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(t, stage / t.relative_to(ul))
    search = [ul / "usr/lib/aarch64-linux-gnu", ul / "lib/aarch64-linux-gnu", *map(Path, LIB_DIRS)]
    libs = lib_closure(tools + list(gatedd_elfs), search)
    if python:
        libs.update(stage_python(stage, search, cache))
    for soname, path in libs.items():
        shutil.copy2(path, stage / "lib" / "aarch64-linux-gnu" / soname)
    shutil.copy2(Path(LIB_DIRS[0]) / "ld-linux-aarch64.so.1", stage / "lib" / "ld-linux-aarch64.so.1")
    stage_modules(kernel, MODULES, stage)
    initrd = out / "initrd.cpio"
    _cpio(stage, initrd)
    return EcuImage(kernel.image, initrd, kernel.release)


@dataclass
class Boot:
    lines: list[str] = field(default_factory=list)
    killed_at: str | None = None
    rc: int | None = None
    wall_s: float = 0.0
    timed_out: bool = False

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def marker(self, prefix: str) -> str | None:
        """The first console line containing ``prefix`` (markers may follow escape codes)."""
        for line in self.lines:
            i = line.find(prefix)
            if i >= 0:
                return line[i:]
        return None

    def markers(self) -> list[str]:
        return [line[line.find(CONSOLE_MARK) :] for line in self.lines if CONSOLE_MARK in line]


@dataclass
class Ecu:
    image: EcuImage
    disk: Path
    bundles: Path  # shared read-only as /mnt/bundles
    job_dir: Path  # shared as /mnt/job; job.sh there runs after boot
    log: Path | None = None  # console transcript, appended per boot
    memory_mib: int = 512
    # Two cores, as the ECU's SoC has at least: with one, the camera, gatedd and the depth service
    # shared it. On a 2-core host the camera-to-depth trial under TCG took 434 s (0.014 depth
    # frames/s) against 123 s (0.060 frames/s) with two, and the flash suite 1330 s against 729 s.
    cpus: int = 2

    def command(self, cmdline: str) -> list[str]:
        accel = (
            "kvm" if os.access("/dev/kvm", os.R_OK | os.W_OK) and os.uname().machine == "aarch64" else "tcg"
        )
        return [
            "qemu-system-aarch64",
            "-M",
            "virt",
            "-cpu",
            "cortex-a57",
            "-smp",
            str(self.cpus),
            "-m",
            str(self.memory_mib),
            "-accel",
            accel,
            "-display",
            "none",
            "-monitor",
            "none",
            "-serial",
            "stdio",
            "-nic",
            "none",
            "-no-reboot",
            "-kernel",
            str(self.image.kernel),
            "-initrd",
            str(self.image.initrd),
            "-append",
            cmdline,
            "-drive",
            f"if=none,id=disk,file={self.disk},format=raw,cache=writeback",
            "-device",
            "virtio-blk-pci,drive=disk",
            "-fsdev",
            f"local,id=job,path={self.job_dir},security_model=none",
            "-device",
            "virtio-9p-pci,fsdev=job,mount_tag=job",
            "-fsdev",
            f"local,id=bundles,path={self.bundles},security_model=none,readonly=on",
            "-device",
            "virtio-9p-pci,fsdev=bundles,mount_tag=bundles",
        ]

    def boot(
        self,
        job: str | None = None,
        bench: str | None = None,
        pause: str | None = None,
        kill_at: str | None = None,
        timeout: float = 240.0,
    ) -> Boot:
        """Power the ECU on once; returns when it powers off/reboots, is killed at the first console
        line containing ``kill_at`` (an emulated power cut), or ``timeout`` passes. ``job`` runs
        after the boot's health check, ``bench`` (with a job) before the slot's services start."""
        self.job_dir.mkdir(parents=True, exist_ok=True)
        cmdline = "console=ttyAMA0 quiet panic=-1"
        (self.job_dir / "bench.sh").unlink(missing_ok=True)
        if job is not None:
            (self.job_dir / "job.sh").write_text("#!/bin/sh\n" + job + "\n")
            cmdline += " gd.job=1"
            if bench is not None:
                (self.job_dir / "bench.sh").write_text("#!/bin/sh\n" + bench + "\n")
        if pause:
            cmdline += f" gd.pause={pause}"
        result = Boot()
        start = time.monotonic()
        proc = subprocess.Popen(
            self.command(cmdline), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        try:
            assert proc.stdout is not None
            for raw in proc.stdout:
                line = raw.decode(errors="replace").rstrip("\r\n")
                result.lines.append(line)
                if kill_at and kill_at in line and result.killed_at is None:
                    proc.kill()  # SIGKILL: nothing in the guest gets to flush
                    result.killed_at = line
        finally:
            result.rc = proc.wait()
            result.timed_out = not timer.is_alive() and result.killed_at is None and result.rc != 0
            timer.cancel()
            result.wall_s = time.monotonic() - start
            if self.log:
                with self.log.open("a") as f:
                    f.write(
                        f"=== boot job={job!r} pause={pause} kill_at={kill_at} rc={result.rc} "
                        f"wall={result.wall_s:.1f}s\n{result.text}\n"
                    )
        return result
