"""Fixtures of the A/B update tests: keys, bundles and a factory-fresh emulated arm64 ECU.

Everything is built at test time into a temporary folder (keys too: nothing secret is committed);
downloads (Debian kernel and userland, aarch64 wheels) are cached in .cache/. The real gatedd
(build/firmware/aarch64/gatedd) is used when it has been built, else the stand-in daemon. The
full bundles (``make dist``'s slot: gatedd + the depth service) need the real gatedd and boot the
ECU image with the platform's Python; the small ones boot the busybox-only image.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "release"))

from gdflash import CACHE, REPO, bundle, cli, disk, ecu, pki, wheels  # noqa: E402

REAL_GATEDD = REPO / "build" / "firmware" / "aarch64" / "gatedd"
RUNTIME_LIBS = [REAL_GATEDD.parent / name for name in cli.RUNTIME_LIBS]
HERE = Path(__file__).resolve().parent
STANDIN = Path(__file__).resolve().parent / "standin" / "gatedd_standin.c"
TIMINGS: list[tuple[str, float]] = []
STARTED = time.monotonic()
# Each pytest process (xdist worker or a plain run) writes its TIMINGS here; the summary reads all.
TIMINGS_DIR = REPO / "out" / "flash-logs" / "wall-times"
SYSTEMD_GROUP = "systemd-boot"  # test_systemd_boot.py: one boot that all its tests read, one worker


@contextmanager
def cache_lock() -> Iterator[None]:
    """Held while a worker fills the shared download caches of .cache/flash (wheels, Debian
    userlands): the ECUs boot side by side, one per worker, and each builds its own set-up."""
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / "set-up.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


# The stand-in sends GatedStatus through the firmware's own packer and E2E protection.
STANDIN_FW_SRCS = ("can_tx.c", "can_codec.c", "e2e.c", "crc8.c", "crc8sae.c")
GEN_DIR = REPO / "build" / "firmware" / "gen"


def _cross(out: Path, *defines: str) -> Path:
    # the DBC-generated codec and tables the firmware sources include (make test-flash makes them)
    if not (GEN_DIR / "gatedepth.c").exists():
        raise RuntimeError(f"{GEN_DIR / 'gatedepth.c'} missing: run `make can-gen` first")
    subprocess.run(
        [
            "aarch64-linux-gnu-gcc",
            "-std=c11",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            *defines,
            f"-I{REPO / 'firmware' / 'include'}",
            f"-I{GEN_DIR}",
            "-o",
            str(out),
            str(STANDIN),
            *(str(REPO / "firmware" / "src" / f) for f in STANDIN_FW_SRCS),
            str(GEN_DIR / "gatedepth.c"),
            "-lgpiod",
        ],
        check=True,
    )
    return out


@dataclass
class FlashEnv:
    root: Path
    keys: pki.SigningKeys
    gatedd: Path
    image: ecu.EcuImage
    bundles: Path  # shared into the ECU as /mnt/bundles
    factory_disk: Path
    versions: dict[str, str]  # bundle file name -> version
    image_python: ecu.EcuImage | None  # with the platform's CPython 3.11: boots full bundles
    frames: Path | None  # the frame sets the simulated camera in the ECU replays (bench/frames.npy)

    def path(self, name: str) -> Path:
        return self.bundles / name


def _build(
    env_root: Path, bundles: Path, name: str, inputs: bundle.BundleInputs, keys: pki.SigningKeys | None
) -> dict:
    return bundle.build(inputs, bundles / name, keys, env_root / f"work-{name}")


def _flip_byte(src: Path, dst: Path, offset: int) -> None:
    shutil.copy(src, dst)
    with dst.open("r+b") as f:
        f.seek(offset)
        b = f.read(1)
        f.seek(offset)
        f.write(bytes([b[0] ^ 0x01]))


@pytest.fixture(scope="session")
def flash_env(tmp_path_factory: pytest.TempPathFactory) -> FlashEnv:
    with cache_lock():
        return _flash_env(tmp_path_factory)


def _flash_env(tmp_path_factory: pytest.TempPathFactory) -> FlashEnv:
    t0 = time.monotonic()
    root = tmp_path_factory.mktemp("flash")
    keys = pki.make_keys(root / "pki", "test")
    rogue = pki.make_keys(root / "rogue", "rogue")
    # A snapshot: the firmware work may rebuild build/firmware/aarch64/gatedd while tests run.
    gatedd = (
        Path(shutil.copy2(REAL_GATEDD, root / "gatedd")) if REAL_GATEDD.exists() else _cross(root / "gatedd")
    )
    print(f"\nflash tests: gatedd = {gatedd}")
    laser_on = _cross(root / "gatedd-laser-on", "-DGD_FAULT_LASER_ON")
    bundles = root / "bundles"
    bundles.mkdir()
    hw = REPO / "hw"
    ws = wheels.fetch()
    rt = wheels.build_runtime_wheel(root / "runtime-wheel")
    real = REAL_GATEDD.exists() and all(lib.exists() for lib in RUNTIME_LIBS)
    if real:  # the full bundles: what `make dist` ships, built the same way (cli.app_inputs)
        site = root / "site-packages"
        wheels.install_tree(rt, ws.wheels, site)
        libs = [Path(shutil.copy2(lib, root / lib.name)) for lib in RUNTIME_LIBS]
        versions = {"gatedd": bundle.gatedd_version(gatedd)}
        _build(root, bundles, "v2.gdb", cli.app_inputs("2.0.0", gatedd, libs, site, versions, root), keys)
        # Signed and consistent, but its model is not the file its card describes (a release made
        # from a damaged model): the slot installs, and its depth service must refuse the model.
        broken = root / "broken-model.onnx"
        model = REPO / "models" / "quantized" / "gated2depth_realtime_int8.onnx"
        _flip_byte(model, broken, model.stat().st_size // 2)
        bad = cli.app_inputs("2.1.0-broken-model", gatedd, libs, site, versions, root)
        bad.extra_files["models/gated2depth_realtime_int8.onnx"] = broken
        _build(root, bundles, "broken-model.gdb", bad, keys)
    # A random payload fills the small bundles' images, so a half-written slot differs from a whole one.
    payload = root / "payload.bin"
    payload.write_bytes(os.urandom(6 << 20))
    small = {"gatedd": gatedd, "hw_dir": hw, "extra_files": {"share/payload.bin": payload}}
    _build(root, bundles, "v1.gdb", bundle.BundleInputs(version="1.0.0", **small), keys)
    _build(root, bundles, "v3.gdb", bundle.BundleInputs(version="3.0.0", **small), keys)
    _build(
        root,
        bundles,
        "laser-on.gdb",
        bundle.BundleInputs(version="3.0.0-laser-on", gatedd=laser_on, hw_dir=hw),
        keys,
    )
    _build(root, bundles, "unsigned.gdb", bundle.BundleInputs(version="3.0.0", **small), None)
    _build(root, bundles, "rogue.gdb", bundle.BundleInputs(version="3.0.0", **small), rogue)
    _build(
        root,
        bundles,
        "other-ecu.gdb",
        bundle.BundleInputs(version="3.0.0", compatible="some-other-ecu", **small),
        keys,
    )
    parts = bundle.read_parts(bundles / "v3.gdb")
    _flip_byte(bundles / "v3.gdb", bundles / "tampered-image.gdb", parts.image_offset + parts.image_size // 2)
    _flip_byte(
        bundles / "v3.gdb",
        bundles / "tampered-manifest.gdb",
        bundle.BLOCK + parts.manifest.index(b"version=3") + len("version="),
    )
    (bundles / "truncated.gdb").write_bytes((bundles / "v3.gdb").read_bytes()[: parts.image_offset + 8192])
    image = ecu.build_image(keys.ca_cert, [gatedd, laser_on, *unit_test_programs()], root / "ecu-image")
    image_python = (
        ecu.build_image(keys.ca_cert, [gatedd], root / "ecu-image-python", python=True) if real else None
    )
    frames = depth_bench(bundles / "bench") if real else None
    data = disk.emulated_site(root / "data", "site-7f3a")
    factory = root / "factory.img"
    disk.provision(factory, bundles / "v1.gdb", data)
    TIMINGS.append(("set-up (bundles, keys, image, disk)", time.monotonic() - t0))
    versions = {"v1.gdb": "1.0.0", "v2.gdb": "2.0.0", "v3.gdb": "3.0.0"}
    return FlashEnv(root, keys, gatedd, image, bundles, factory, versions, image_python, frames)


def depth_bench(folder: Path, count: int = 2) -> Path:
    """The ECU's test equipment in the share: the simulated camera replaying ``count`` frame sets
    of the simulator (rendered here, at the calibration's gates: the model's), its layout from
    camera_sim_proto.h, the depth read-back, and the site configuration that points gatedd at the
    camera and starts it capturing (autorun; the vehicle's interlocks keep the laser off)."""
    from gatedepth.benchmarks.frame_sets import frame_sets_bytes
    from gatedepth_rig.camera_proto import layout
    from gatedepth_rig.rig import RIG_TIMEOUTS_MS
    from gatedepth_sim.commands.frames import bench_frame_sets

    folder.mkdir(parents=True, exist_ok=True)
    frames = folder / "frames.npy"
    frames.write_bytes(frame_sets_bytes(bench_frame_sets(count)))
    lay = layout()
    (folder / "layout.json").write_text(json.dumps({k: getattr(lay, k) for k in (
        "width", "height", "buffers", "image_size", "stride", "region_size", "line_max")}))
    for script in ("ecu_camera.py", "ecu_depth.py"):
        shutil.copy2(HERE / script, folder / script)
    # The ECU's two emulated CPUs run the camera, gatedd and the depth service: 5 frame sets/s (the
    # service decodes ~0.06/s under TCG) and the HIL rig's interlock timeouts for an emulated CPU.
    (folder / "gatedd.override").write_text(
        "# emulated ECU on the depth bench: the simulated camera, capturing from start-up\n"
        "camera.backend=sim\ncamera.control=/run/gatedepth/camsim.sock\ncamera.pixels=/gatedepth-camsim\n"
        "daemon.autorun=true\ncan.key_file=/data/keys/secoc.key\ntiming.sensor_rate_hz=20\n"
        + "".join(f"interlock.{k}={v}\n" for k, v in RIG_TIMEOUTS_MS.items() if k != "vehicle_timeout_ms")
    )
    return frames


def unit_test_programs() -> list[Path]:
    """gatedd's own aarch64 cmocka programs (built by `make firmware-all` / test-flash), if any."""
    folder = REPO / "build" / "firmware" / "aarch64" / "tests"
    return sorted(p for p in folder.glob("test_*") if p.is_file() and os.access(p, os.X_OK) and not p.suffix)


@pytest.fixture
def ecu_vm(flash_env: FlashEnv, tmp_path: Path, request: pytest.FixtureRequest) -> ecu.Ecu:
    """A factory-fresh ECU of this test's own (slot A = v1 good, slot B empty)."""
    yield from _vm(flash_env, flash_env.image, tmp_path, request)


@pytest.fixture
def depth_vm(flash_env: FlashEnv, tmp_path: Path, request: pytest.FixtureRequest) -> ecu.Ecu:
    """As ecu_vm, on the platform with CPython 3.11 and 1 GiB of memory (the depth service's model,
    frame and depth rings): the ECU that full bundles run on."""
    if flash_env.image_python is None:
        pytest.skip(
            "full bundles need the aarch64 gatedd, libgdseqlock.so, libgdinput.so and libgdrefine.so "
            "(make firmware ARCH=aarch64)")
    yield from _vm(flash_env, flash_env.image_python, tmp_path, request, memory_mib=1024)


def _vm(
    flash_env: FlashEnv,
    image: ecu.EcuImage,
    tmp_path: Path,
    request: pytest.FixtureRequest,
    memory_mib: int = 512,
) -> Iterator[ecu.Ecu]:
    d = tmp_path / "ecu.img"
    disk.clone(flash_env.factory_disk, d)
    log = tmp_path / "console.log"
    vm = ecu.Ecu(image, d, flash_env.bundles, tmp_path / "job", log=log, memory_mib=memory_mib)
    t0 = time.monotonic()
    yield vm
    TIMINGS.append((request.node.name, time.monotonic() - t0))
    keep = REPO / "out" / "flash-logs"
    keep.mkdir(parents=True, exist_ok=True)
    if log.exists():
        shutil.copy(log, keep / f"{request.node.name}.log")


def _worker(config: pytest.Config) -> str | None:
    return getattr(config, "workerinput", {}).get("workerid")


def pytest_configure(config: pytest.Config) -> None:
    if _worker(config) is None:  # the controller (or a plain run), before any worker starts
        shutil.rmtree(TIMINGS_DIR, ignore_errors=True)
    TIMINGS_DIR.mkdir(parents=True, exist_ok=True)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # The longest unit first (one systemd boot that all its tests read), so that the other
    # worker takes the rest: items in one order on every worker, as xdist requires.
    items.sort(key=lambda item: item.get_closest_marker("xdist_group") is None)


def pytest_sessionfinish(session: pytest.Session) -> None:
    if TIMINGS:  # an xdist controller runs no fixture
        (TIMINGS_DIR / f"{_worker(session.config) or 'main'}.json").write_text(json.dumps(TIMINGS))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    per_process = {p.stem: json.loads(p.read_text()) for p in sorted(TIMINGS_DIR.glob("*.json"))}
    rows = [(proc, name, secs) for proc, timings in per_process.items() for name, secs in timings]
    if not rows:
        return
    wall = time.monotonic() - STARTED
    write = terminalreporter.write_line
    write(f"flash test wall times (TCG), {len(per_process)} process(es) side by side:")
    for proc, name, secs in rows:
        write(f"  {secs:6.1f} s  [{proc}] {name}")
    total = sum(secs for _, _, secs in rows)
    write(f"  {total:6.1f} s  total, in {wall:.1f} s of wall time ({total / wall:.2f}x)")
