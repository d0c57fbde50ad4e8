"""A/B update of the emulated arm64 ECU: every test starts from a factory-fresh disk (slot A holds
v1.0.0 and is good, slot B is empty) and boots Debian's arm64 kernel under QEMU as often as the
scenario needs; a "power cut" is SIGKILL to QEMU when the console shows a chosen phase."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FlashEnv, unit_test_programs
from gatedepth.gates import default_gates
from gdflash import REPO, bundle, cli, disk, pki, wheels
from gdflash.ecu import Boot, Ecu

LAYOUT = disk.Layout()
INSTALL = "ecu-install /mnt/bundles/{} && touch /run/gatedepth/reboot"
SITE = "/opt/gatedepth/" + wheels.SITE_PACKAGES
MODEL = REPO / "models" / "quantized" / "gated2depth_realtime_int8.onnx"


def model_card() -> dict:
    return json.loads(MODEL.with_suffix(".json").read_text())


def host_decode(frame_set: np.ndarray) -> np.ndarray:
    """The shipped INT8 model's depth (0 = none) of one frame set, here on the host's onnxruntime."""
    from gatedepth.decoders import get_decoder
    from gatedepth.depth_service import decode

    depth, _, _ = decode(get_decoder("model", model_path=MODEL, threads=2), frame_set, default_gates())
    return depth


def state(vm: Ecu) -> dict[str, str]:
    s = disk.read_state(vm.disk, LAYOUT)
    assert s is not None, "no valid boot-state copy on the disk"
    return s


def running(boot: Boot) -> tuple[str, str]:
    line = boot.marker("ECU-RUNNING")
    assert line, f"the ECU never reached a running slot:\n{boot.text[-3000:]}"
    m = re.search(r"slot=(\w) mode=\w+ version=(\S+)", line)
    assert m, line
    return m.group(1), m.group(2)


def assert_consistent(boot: Boot, slot: str, version: str) -> None:
    """The running slot is exactly one bundle's content: every file matches its manifest."""
    assert running(boot) == (slot, version), boot.markers()
    line = boot.marker("ECU-SLOT")
    assert line and line.startswith(f"ECU-SLOT consistent slot={slot} version={version}"), boot.markers()
    assert boot.marker("ECU-HEALTH ok"), boot.markers()


def test_install_boots_new_slot_and_marks_it_good_after_health_check(flash_env: FlashEnv, depth_vm: Ecu):
    first = depth_vm.boot(job=INSTALL.format("v2.gdb"))
    assert first.marker("ECU-INSTALL ok slot=B version=2.0.0"), first.markers()
    s = state(depth_vm)
    assert (s["primary"], s["A"], s["B"], s["attempts"]) == ("B", "good", "trying", "2")
    second = depth_vm.boot(job=f"ecu-verify-slot; echo site=$(cat /data/etc/site-id); ls {SITE}")
    assert second.marker("ECU-BOOT slot=B mode=trying"), second.markers()
    health = second.marker("ECU-HEALTH ok")
    assert health and "laser=held-low" in health and "status_frames=5" in health, second.markers()
    # The factory site has no camera and gatedd waits in standby: nothing to decode, so the depth
    # service passes on its model loaded (DepthStatus: model id of the slot's card, no fallback).
    assert "depth=idle depth_status=State=starting,Fallback=none" in health, health
    assert f"model_id={model_card()['sha256'][:4]}" in health, health
    assert second.marker("ECU-MARK good slot=B"), second.markers()
    assert_consistent(second, "B", "2.0.0")
    assert "site=site-7f3a" in second.text, "data partition (site configuration) did not survive the update"
    assert "onnxruntime-1.23.2.dist-info" in second.text and "gatedepth-0.1.0.dist-info" in second.text
    s = state(depth_vm)
    assert (s["primary"], s["A"], s["B"]) == ("B", "good", "good")


BENCH = "/mnt/bundles/bench"
# The simulated camera, started before the slot's services (ecu-boot's bench step) on the control
# socket and pixel region that the bench's gatedd.override names.
CAMERA = (
    f"python3.11 {BENCH}/ecu_camera.py --frames {BENCH}/frames.npy --layout {BENCH}/layout.json "
    "--control /run/gatedepth/camsim.sock --pixels /dev/shm/gatedepth-camsim "
    ">/run/gatedepth/camera.log 2>&1 &\n"
    "for _ in $(seq 150); do [ -S /run/gatedepth/camsim.sock ] && break; sleep 0.2; done"
)
READBACK = (
    f"PYTHONPATH={SITE} GATEDEPTH_SEQLOCK_LIB=/opt/gatedepth/lib/libgdseqlock.so "
    f"python3.11 {BENCH}/ecu_depth.py --count {{count}} --timeout 150 --out /mnt/job/depth; "
    "grep -e 'decoder graph' -e 'depth refinement' /run/gatedepth/depth.log; "
    "tail -n 2 /run/gatedepth/depth.log; "
    "tail -n 1 /run/gatedepth/camera.log; "
    "candump -L -n 3 -T 2000 vcan0,402:7FF "
    "| sh /usr/lib/gatedepth/can-decode /opt/gatedepth/hw/can/gatedepth.dbc DepthStatus"
)


def test_full_bundle_runs_camera_to_depth_on_the_ecu_and_is_confirmed_on_its_depth(
    flash_env: FlashEnv, depth_vm: Ecu
):
    """gatedd -> frame ring -> gatedepth serve (the slot's INT8 model on aarch64 onnxruntime) ->
    depth ring + DepthStatus, inside the ECU, fed by the simulated camera; the trial boot is
    confirmed only on depth decoded by the model, and that depth is the host's decode of the frame."""
    first = depth_vm.boot(
        job=f"cp {BENCH}/gatedd.override /data/etc/gatedepth/gatedd.override && " + INSTALL.format("v2.gdb")
    )
    assert first.marker("ECU-INSTALL ok slot=B version=2.0.0"), first.markers()
    count = 2
    trial = depth_vm.boot(job=READBACK.format(count=count), bench=CAMERA, timeout=600)
    assert trial.marker("ECU-BOOT slot=B mode=trying"), trial.markers()
    health = trial.marker("ECU-HEALTH ok")
    assert health and "depth=running depth_status=State=running,Fallback=none" in health, trial.text[-3000:]
    assert "laser=held-low" in health, health
    assert trial.marker("ECU-MARK good slot=B"), trial.markers()
    assert trial.marker(f"ECU-DEPTH frames={count + 1}"), trial.text[-3000:]
    assert "State=" in trial.text.split("ECU-DEPTH", 1)[1], "no DepthStatus after the health check"
    # the faster graph prepared by `make dist` (the slot has no onnx), checked on the ECU, took over
    fast = ("serve: decoder graph: input transform in /opt/gatedepth/lib/libgdinput.so, upsampling in NHWC "
            "(prepared in gated2depth_realtime_int8.fast/) (equal to the graph's")
    assert fast in trial.text, trial.text[-3000:]
    # and the depth refinement runs in the slot's C library
    assert "serve: depth refinement: guided median" in trial.text, trial.text[-3000:]
    assert "in /opt/gatedepth/lib/libgdrefine.so" in trial.text, trial.text[-3000:]
    out = depth_vm.job_dir / "depth"
    meta = json.loads((out / "depth.json").read_text())
    card = model_card()
    for f in meta["frames"]:
        assert f["model_id"] == int(card["sha256"][:8], 16) and f["fallback"] == 0, f
        assert f["config_id"] == default_gates().config_id and f["valid_pixels"] > 0, f
    assert meta["rate_hz"] > 0
    # The ECU's depth is the INT8 model's decode of the frame set the camera served (seq mod N).
    ecu_depth = np.load(out / "depth.npy")
    frame_sets = np.load(flash_env.frames)
    seq = meta["frames"][-1]["frame_set_seq"]
    host = host_decode(frame_sets[seq % len(frame_sets)])
    other = host_decode(frame_sets[(seq + 1) % len(frame_sets)])
    err, err_other = np.abs(ecu_depth - host), np.abs(ecu_depth - other)
    print(f"\nECU depth service under TCG: {meta['rate_hz']:.3f} depth frames/s "
          f"({len(meta['frames'])} frames over {meta['span_s']:.1f} s); |ECU - host| median "
          f"{np.median(err):.4f} m, p99 {np.percentile(err, 99):.3f} m, max {err.max():.3f} m "
          f"(other frame set: median {np.median(err_other):.3f} m)")
    assert np.median(err) < 0.05 and np.percentile(err, 99) < 1.0, (np.median(err), np.percentile(err, 99))
    assert np.median(err_other) > 10 * max(np.median(err), 0.01)
    s = state(depth_vm)
    assert (s["primary"], s["A"], s["B"]) == ("B", "good", "good")


def trial_that_rolls_back(vm: Ecu, name: str, installed: str) -> str:
    """Install bundle ``name`` for one trial boot (marker ``installed``); that boot's health check
    must fail, roll back without marking it good, and leave slot A (1.0.0) good and B bad. Returns
    the ECU-HEALTH fail line for the test to check its reason."""
    first = vm.boot(job=f"ecu-install --attempts 1 /mnt/bundles/{name} && touch /run/gatedepth/reboot")
    assert first.marker(installed), first.markers()
    trial = vm.boot()
    assert trial.marker("ECU-BOOT slot=B mode=trying"), trial.markers()
    fail = trial.marker("ECU-HEALTH fail")
    assert fail, trial.markers()
    assert trial.marker("ECU-ROLLBACK slot=B"), trial.markers()
    assert not trial.marker("ECU-MARK good"), trial.markers()
    after = vm.boot(job="ecu-verify-slot")
    assert after.marker("ECU-BOOT slot=A mode=fallback"), after.markers()
    assert_consistent(after, "A", "1.0.0")
    s = state(vm)
    assert (s["primary"], s["A"], s["B"]) == ("A", "good", "bad")
    return fail


def test_bundle_whose_model_is_not_its_cards_is_not_confirmed_and_rolls_back(depth_vm: Ecu):
    installed = "ECU-INSTALL ok slot=B version=2.1.0-broken-model"
    fail = trial_that_rolls_back(depth_vm, "broken-model.gdb", installed)
    assert "depth service" in fail and "does not match its model card" in fail, fail


def test_bundle_whose_daemon_fails_health_check_rolls_back(ecu_vm: Ecu):
    fail = trial_that_rolls_back(ecu_vm, "laser-on.gdb", "ECU-INSTALL ok slot=B")
    assert "LaserOn=1" in fail, fail


REFUSED = {
    "unsigned.gdb": "is unsigned",
    "rogue.gdb": "does not verify",
    "tampered-manifest.gdb": "does not verify",
    "tampered-image.gdb": "image hash",
    "truncated.gdb": "image hash",
    "other-ecu.gdb": "bundle is for 'some-other-ecu'",
}


def test_unsigned_tampered_and_foreign_bundles_are_refused_before_any_write(flash_env: FlashEnv, ecu_vm: Ecu):
    before = state(ecu_vm)
    slot_b = disk.slot_sha256(ecu_vm.disk, LAYOUT, "B", 16 << 20)
    job = "\n".join(f"echo '== {name}'; ecu-install /mnt/bundles/{name}; echo \"rc=$?\"" for name in REFUSED)
    boot = ecu_vm.boot(job=job)
    out = boot.text
    for name, reason in REFUSED.items():
        section = out.split(f"== {name}", 1)[1].split("== ", 1)[0]
        assert "ECU-INSTALL refused" in section and reason in section, f"{name}:\n{section}"
        assert "rc=1" in section and "ECU-PHASE mark-inactive" not in section, section
    assert state(ecu_vm) == before, "a refused bundle changed the boot state"
    assert disk.slot_sha256(ecu_vm.disk, LAYOUT, "B", 16 << 20) == slot_b, "a refused bundle wrote slot B"


def test_power_cut_during_write_keeps_old_slot_and_a_later_install_works(flash_env: FlashEnv, ecu_vm: Ecu):
    cut = ecu_vm.boot(
        job="GD_FLASH_PAUSE=write " + INSTALL.format("v3.gdb"), kill_at="ECU-PAUSED phase=write"
    )
    assert cut.killed_at, cut.markers()
    s = state(ecu_vm)
    assert (s["primary"], s["A"], s["B"]) == ("A", "good", "bad"), "half-written slot must be marked bad"
    parts = bundle.read_parts(flash_env.path("v3.gdb"))
    with flash_env.path("v3.gdb").open("rb") as f:
        f.seek(parts.image_offset)
        image = f.read(parts.image_size)
    half = parts.image_size // 2 // (1 << 20) * (1 << 20)
    assert disk.slot_sha256(ecu_vm.disk, LAYOUT, "B", half) == hashlib.sha256(image[:half]).hexdigest()
    assert disk.slot_sha256(ecu_vm.disk, LAYOUT, "B", len(image)) != hashlib.sha256(image).hexdigest()
    after = ecu_vm.boot(job="ecu-verify-slot; " + INSTALL.format("v3.gdb"))
    assert after.marker("ECU-BOOT slot=A mode=good"), after.markers()
    assert_consistent(after, "A", "1.0.0")
    assert after.marker("ECU-INSTALL ok slot=B version=3.0.0"), after.markers()


def test_power_cut_during_boot_state_switch_keeps_old_slot(ecu_vm: Ecu):
    cut = ecu_vm.boot(
        job="GD_FLASH_PAUSE=switch " + INSTALL.format("v3.gdb"), kill_at="ECU-PAUSED phase=switch"
    )
    assert cut.killed_at and cut.marker("ECU-PHASE switch"), cut.markers()
    s = state(ecu_vm)
    torn_copy = 1 - int(s["copy"])
    with ecu_vm.disk.open("rb") as f:
        f.seek(LAYOUT.partitions()[0][0] + torn_copy * disk.SECTOR)
        torn = f.read(64)
    assert torn.startswith(f"GDBS1 gen={int(s['gen']) + 1} primar".encode()), torn  # the cut-off write
    assert (s["primary"], s["A"], s["B"]) == ("A", "good", "bad")
    after = ecu_vm.boot(job="ecu-verify-slot")
    assert after.marker("ECU-BOOT slot=A mode=good"), after.markers()
    assert_consistent(after, "A", "1.0.0")


def test_power_cuts_after_switch_in_first_boot_and_in_mark_good_end_in_the_complete_new_slot(ecu_vm: Ecu):
    install = "ecu-install --attempts 3 /mnt/bundles/v3.gdb && touch /run/gatedepth/reboot; sleep 600"
    cut = ecu_vm.boot(job=install, kill_at="ECU-PHASE switched")
    assert cut.killed_at, cut.markers()
    s = state(ecu_vm)
    assert (s["primary"], s["B"], s["attempts"]) == ("B", "trying", "3"), s
    first = ecu_vm.boot(pause="firstboot", kill_at="ECU-PAUSED phase=firstboot")
    assert first.killed_at and first.marker("ECU-BOOT slot=B mode=trying"), first.markers()
    s = state(ecu_vm)
    assert (s["primary"], s["B"], s["attempts"]) == ("B", "trying", "2"), "the cut boot used up one attempt"
    marking = ecu_vm.boot(pause="mark-good", kill_at="ECU-PAUSED phase=mark-good")
    assert marking.killed_at and marking.marker("ECU-HEALTH ok"), marking.markers()
    s = state(ecu_vm)
    assert (s["primary"], s["B"], s["attempts"]) == ("B", "trying", "1"), "torn mark-good: still on trial"
    after = ecu_vm.boot(job="ecu-verify-slot")
    assert after.marker("ECU-BOOT slot=B mode=trying"), after.markers()
    assert after.marker("ECU-MARK good slot=B"), after.markers()
    assert_consistent(after, "B", "3.0.0")
    s = state(ecu_vm)
    assert (s["primary"], s["A"], s["B"]) == ("B", "good", "good")


def test_aarch64_gatedd_unit_tests_pass_on_the_emulated_ecu(flash_env: FlashEnv, ecu_vm: Ecu, tmp_path: Path):
    programs = unit_test_programs()
    if not programs:
        pytest.skip("no build/firmware/aarch64/tests/test_* (make firmware-all builds them)")
    # The programs, plus the repo files they read (golden vectors, hw/), copied into the share;
    # in the ECU they run from a writable copy under /tmp, as from the repo root on the host.
    unit = flash_env.bundles / "unit"
    shutil.rmtree(unit, ignore_errors=True)
    shutil.copytree(
        REPO / "firmware" / "tests", unit / "firmware" / "tests", ignore=shutil.ignore_patterns("*.c", "*.h")
    )
    shutil.copytree(REPO / "hw", unit / "hw")
    (unit / "bin").mkdir()
    for p in programs:
        shutil.copy2(p, unit / "bin" / p.name)
    job = (
        "cp -r /mnt/bundles/unit /tmp/unit && cd /tmp/unit && for t in bin/test_*; do "
        "CMOCKA_MESSAGE_OUTPUT=stdout $t >/tmp/out 2>&1; "
        "echo \"UNIT $(basename $t) rc=$? ok=$(grep -c '^\\[       OK \\]' /tmp/out)\"; "
        "grep -E '^\\[  (FAILED|ERROR) |cannot' /tmp/out | head -5; done"
    )
    boot = ecu_vm.boot(job=job, timeout=400)
    results = re.findall(r"UNIT (\S+) rc=(\d+) ok=(\d+)", boot.text)
    assert len(results) == len(programs), boot.text[-3000:]
    failed = [name for name, rc, _ in results if rc != "0"]
    assert not failed, f"aarch64 unit tests failed on the ECU: {failed}\n{boot.text[-3000:]}"
    assert sum(int(ok) for _, _, ok in results) > 0


def test_bundle_manifest_pins_every_file_and_the_signature_covers_it(flash_env: FlashEnv):
    path = flash_env.path("v2.gdb")
    if not path.exists():
        pytest.skip("full bundles need the real aarch64 gatedd (make firmware ARCH=aarch64)")
    parts = bundle.read_parts(path)
    meta = bundle.parse_manifest(parts.manifest.decode())
    assert meta["compatible"] == "gatedepth-ecu-aarch64" and meta["version"] == "2.0.0"
    assert meta["wheel.numpy"] == "2.2.6" and meta["wheel.onnxruntime"] == "1.23.2"
    assert "bin/gatedd" in meta["files"] and "hw/can/gatedepth.dbc" in meta["files"]
    for card in (REPO / "models" / "quantized").glob("*.json"):  # shipped INT8 models + cards
        assert f"models/{card.name}" in meta["files"]
        assert any(k.startswith("model.") for k in meta)
    assert "hw/update/ecu-app-start" in meta["files"] and "bin/gatedepth" in meta["files"]
    assert {"lib/libgdseqlock.so", "lib/libgdinput.so", "lib/libgdrefine.so"} <= set(meta["files"])
    prepared = ("fast_graph.json", "graph.onnx", "input_part.onnx")  # prepared here: the slot has no onnx
    for stem in ("gated2depth_realtime_int8", "gated2depth_paper_int8"):
        assert {f"models/{stem}.fast/{f}" for f in prepared} <= set(meta["files"])
    assert f"{wheels.SITE_PACKAGES}/onnxruntime/__init__.py" in meta["files"]
    assert f"{wheels.SITE_PACKAGES}/gatedepth/commands/serve.py" in meta["files"]
    assert any(f.startswith(f"{wheels.SITE_PACKAGES}/numpy/") and f.endswith(".pyc") for f in meta["files"])
    # only the depth service's closure is installed: no host tools' packages, nothing left out
    assert not {"wheel.sympy", "wheel.opencv-python-headless", "wheel.scipy", "wheel.onnx"} & set(meta)
    with path.open("rb") as f:
        f.seek(parts.image_offset)
        image = f.read(parts.image_size)
    assert hashlib.sha256(image).hexdigest() == meta["image_sha256"]
    work = flash_env.root / "sigcheck"
    work.mkdir(exist_ok=True)
    (work / "m").write_bytes(parts.manifest)
    (work / "s").write_bytes(parts.signature)
    assert pki.verify(work / "m", work / "s", flash_env.keys.ca_cert)
    (work / "m").write_bytes(parts.manifest.replace(b"version=2.0.0", b"version=2.0.1"))
    assert not pki.verify(work / "m", work / "s", flash_env.keys.ca_cert)
    gatedd = bundle.extract_file(path, "bin/gatedd", work / "gatedd", work)
    assert bundle.sha256_file(gatedd) == meta["files"]["bin/gatedd"] == bundle.sha256_file(flash_env.gatedd)


def test_the_slot_installs_every_package_the_depth_service_imports(flash_env: FlashEnv):
    """What `gatedepth serve` imports (its modules, the model loaded, python-can's socketcan), as
    distributions, here on the host: all installed in the slot's site-packages. The onnx package is
    left out as in the slot, where the decoder's faster graph comes prepared by `make dist`."""
    site = flash_env.root / "site-packages"
    if not site.is_dir():
        pytest.skip("full bundles need the real aarch64 gatedd (make firmware ARCH=aarch64)")
    code = (
        "import sys; before = set(sys.modules)  # the interpreter's start-up (site hooks) aside\n"
        "sys.modules['onnx'] = None  # not in the slot: the faster graph comes prepared (fast_graph)\n"
        "import importlib.metadata as md; from pathlib import Path\n"
        "import gatedepth.commands.serve, gatedepth.depth_service, gatedepth.can.status_sender\n"
        "import can.interfaces.socketcan\n"
        "from gatedepth.decoders import DecoderChooser\n"
        f"assert DecoderChooser.for_model_file(Path({str(MODEL)!r}), 1).model is not None\n"
        "dists = md.packages_distributions()\n"
        "new = {m for m in set(sys.modules) - before if sys.modules[m] is not None}\n"
        "print(' '.join(sorted({d for m in new for d in dists.get(m.split('.')[0], [])})))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    imported = {wheels._name(d) for d in proc.stdout.split()}
    installed = {k.removeprefix("wheel.") for k in wheels.installed_versions(site)}
    assert {"numpy", "onnxruntime", "python-can", "cantools", "gatedepth"} <= imported
    assert imported <= installed, f"imported by the service but not in the slot: {imported - installed}"


@pytest.mark.parametrize("shell", ["dash", "busybox sh"])
def test_can_decode_reads_the_health_checks_signals_as_cantools_does(shell: str, tmp_path: Path):
    """hw/update/can-decode (awk over the DBC, what the health check reads DepthStatus and
    GatedStatus with) against cantools' decoding of the same frames, random signal values."""
    import cantools

    dbc = REPO / "hw" / "can" / "gatedepth.dbc"
    db = cantools.database.load_file(dbc)
    rng = np.random.default_rng(7)
    for name in ("DepthStatus", "GatedStatus"):
        msg = db.get_message_by_name(name)
        frames = [bytes(rng.integers(0, 256, msg.length, dtype=np.uint8)) for _ in range(20)]
        dump = "".join(f"(1.{i:06d}) vcan0 {msg.frame_id:03X}#{f.hex().upper()}\n"
                       for i, f in enumerate(frames))
        dump += "(2.000000) vcan0 123#0000000000000000\n"  # another id: skipped
        proc = subprocess.run([*shell.split(), str(REPO / "hw" / "update" / "can-decode"), str(dbc), name],
                              input=dump, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        lines = proc.stdout.splitlines()
        assert len(lines) == len(frames)
        for line, data in zip(lines, frames, strict=True):
            want = msg.decode(data, decode_choices=True, scaling=True, allow_truncated=False)
            got = dict(kv.split("=", 1) for kv in line.split())
            assert list(got) == [sig.name for sig in msg.signals]
            for sig, value in want.items():
                if isinstance(value, (int, float)):
                    assert float(got[sig]) == pytest.approx(value), (name, sig, got[sig], value)
                else:  # a value-table label
                    assert got[sig] == str(value), (name, sig, got[sig], value)


def test_flash_over_ssh_dry_run_names_copy_and_install_steps(
    flash_env: FlashEnv, capsys: pytest.CaptureFixture
):
    rc = cli.main(["flash", "--ecu", "ops@ecu-test", "--bundle", str(flash_env.path("v3.gdb")), "--dry-run"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "scp -q" in out and "ops@ecu-test:/var/tmp/gatedepth-update/" in out
    assert "ecu-install /var/tmp/gatedepth-update/v3.gdb" in out
    assert cli.main(["flash", "--ecu", "no-user-host", "--bundle", str(flash_env.path("v3.gdb"))]) == 1


def test_bundle_tool_rejects_a_host_binary_as_gatedd(tmp_path: Path):
    with pytest.raises(bundle.FlashError, match="not an aarch64 ELF"):
        bundle.check_aarch64(Path(sys.executable).resolve())
    assert (
        subprocess.run(
            [sys.executable, "-m", "gdflash", "--help"], capture_output=True, cwd=REPO / "release"
        ).returncode
        == 0
    )


def test_bundle_refuses_a_model_whose_card_does_not_match(tmp_path: Path):
    models = tmp_path / "models"
    shutil.copytree(REPO / "models" / "quantized", models)
    onnx = sorted(models.glob("*.onnx"))
    if not onnx:
        pytest.skip("no shipped model in models/quantized")
    onnx[0].write_bytes(onnx[0].read_bytes() + b"\0")
    with pytest.raises(bundle.FlashError, match="sha256 does not match"):
        bundle.model_versions(models)


def _bootstate(tmp_path: Path, *args: str) -> str:
    """hw/update/ecu-bootstate on the host (dash + coreutils) against a state file."""
    conf = tmp_path / "bootstate.conf"
    conf.write_text(f"GD_BOOTSTATE_DEV={tmp_path / 'state'}\nGD_ATTEMPTS=2\n")
    env = {"PATH": "/usr/bin:/bin", "GD_SLOTS_CONF": str(conf), "GD_RUN_DIR": str(tmp_path)}
    proc = subprocess.run(
        ["sh", str(REPO / "hw" / "update" / "ecu-bootstate"), *args], env=env, capture_output=True, text=True
    )
    return proc.stdout.strip() + proc.stderr.strip()


def test_boot_state_counts_down_a_trying_slot_then_falls_back(tmp_path: Path):
    (tmp_path / "state").write_bytes(disk.state_line(1, "A", "good", "bad", 0) * 2)
    (tmp_path / "booted").write_text("A\n")
    assert "gen=2 primary=B A=good B=trying attempts=2" in _bootstate(tmp_path, "activate", "B", "2")
    assert _bootstate(tmp_path, "select").startswith("slot=B mode=trying gen=3 attempts_left=1")
    assert _bootstate(tmp_path, "select").startswith("slot=B mode=trying gen=4 attempts_left=0")
    assert _bootstate(tmp_path, "select").startswith("slot=A mode=fallback")
    layout_state = tmp_path / "state"
    # The shell's writes are readable by the Python codec (and so by the tests' disk checks).
    best = None
    for copy in (0, 1):
        raw = layout_state.read_bytes()[copy * disk.SECTOR : (copy + 1) * disk.SECTOR]
        if b"gen=5" in raw:
            best = raw
    assert best is not None and b"primary=A A=good B=bad" in best


def test_boot_state_ignores_a_torn_copy(tmp_path: Path):
    good = disk.state_line(7, "A", "good", "bad", 0)
    torn = disk.state_line(8, "B", "good", "trying", 2)[:20] + good[20:]
    (tmp_path / "state").write_bytes(good + torn)
    assert _bootstate(tmp_path, "show").startswith("gen=7 primary=A A=good B=bad")
    (tmp_path / "state").write_bytes(torn + torn)
    assert "no valid boot state" in _bootstate(tmp_path, "show")


def test_installer_runs_on_a_debian_userland_as_the_ssh_flash_does(flash_env: FlashEnv, tmp_path: Path):
    """ecu-install + ecu-bootstate under dash and GNU coreutils (a Debian ECU reached over SSH),
    with regular files standing in for the partitions."""
    for name in ("state", "slotA", "slotB"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "state").write_bytes(disk.state_line(1, "A", "good", "bad", 0) * 2)
    (tmp_path / "booted").write_text("A\n")
    conf = tmp_path / "slots.conf"
    conf.write_text(
        f"GD_BOOTSTATE_DEV={tmp_path / 'state'}\nGD_SLOT_A_DEV={tmp_path / 'slotA'}\n"
        f"GD_SLOT_B_DEV={tmp_path / 'slotB'}\nGD_KEYRING={flash_env.keys.ca_cert}\n"
        "GD_COMPATIBLE=gatedepth-ecu-aarch64\nGD_ATTEMPTS=2\n"
    )
    env = {"PATH": "/usr/bin:/bin", "GD_SLOTS_CONF": str(conf), "GD_RUN_DIR": str(tmp_path)}

    def install(name: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            ["sh", str(REPO / "hw" / "update" / "ecu-install"), str(flash_env.path(name))],
            env=env,
            capture_output=True,
            text=True,
        )

    refused = install("tampered-image.gdb")
    assert refused.returncode == 1 and "image hash" in refused.stdout, refused.stdout + refused.stderr
    assert (tmp_path / "slotB").stat().st_size == 0, "refused bundle wrote the slot"
    ok = install("v3.gdb")
    assert ok.returncode == 0 and "ECU-INSTALL ok slot=B version=3.0.0" in ok.stdout, ok.stdout + ok.stderr
    parts = bundle.read_parts(flash_env.path("v3.gdb"))
    with flash_env.path("v3.gdb").open("rb") as f:
        f.seek(parts.image_offset)
        image = f.read(parts.image_size)
    assert (tmp_path / "slotB").read_bytes() == image
    assert "gen=3 primary=B A=good B=trying attempts=2" in _bootstate(tmp_path, "show")
    (tmp_path / "booted").write_text("B\n")  # running the unconfirmed slot: A is the only fallback
    again = install("v3.gdb")
    assert again.returncode == 1 and "is not confirmed good" in again.stdout, again.stdout
