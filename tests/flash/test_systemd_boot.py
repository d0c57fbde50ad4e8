"""The slot's systemd units under a real systemd: one boot of the emulated arm64 ECU into a minimal
Debian bookworm root (``gdflash.systemd_ecu``) after an update put a new slot on trial.

One busybox boot installs v3 into slot B (trying); the systemd boot then selects B in its
initramfs, runs gatedd.service, gatedepth-depth.service and gatedepth-health.service from the
slot as a vehicle would, and ``systemd/checks.sh`` reports what systemd did: the ordering it
loaded and logged, the sandbox of the live processes, a SIGKILLed gatedd restarted after
RestartSec, and the health unit's mark-good. Every test reads that one boot, except the last: a
second trial, of a slot whose model is broken, rolled back by the same health unit."""

from __future__ import annotations

import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import REAL_GATEDD, SYSTEMD_GROUP, TIMINGS, FlashEnv, cache_lock
from gdflash import REPO, bundle, disk, rauc_bundle, systemd_ecu
from gdflash.ecu import Boot, Ecu

CHECKS = Path(__file__).resolve().parent / "systemd"
UNITS = ("gatedd.service", "gatedepth-depth.service", "gatedepth-health.service")
RESTART_SEC = 1.0  # gatedd.service
# A journal line as checks.sh prints it: "ECU-J <tag> [ <monotonic s>] <host> <ident>: <message>"
JOURNAL = re.compile(r"ECU-J (\w+) \[\s*([0-9.]+)\] \S+ (.*)$")
pytestmark = pytest.mark.xdist_group(SYSTEMD_GROUP)  # every test reads the module's one boot


@dataclass
class SystemdRun:
    boot: Boot
    state_after: dict[str, str]
    slot_a_is_v3: bool = False
    image: systemd_ecu.SystemdImage | None = None
    log: Path | None = None

    def lines(self, prefix: str) -> list[str]:
        return [m[len(prefix) :].strip() for m in self.boot.markers() if m.startswith(prefix)]

    def one(self, prefix: str) -> str:
        found = self.lines(prefix)
        assert found, f"no {prefix!r} line on the console:\n" + "\n".join(self.boot.markers()[-60:])
        return found[0]

    def prop(self, unit: str, key: str) -> str:
        for line in self.lines(f"ECU-PROP {unit} "):
            k, _, v = line.partition("=")
            if k == key:
                return v
        raise AssertionError(f"checks.sh printed no {key} for {unit}")

    def journal(self, tag: str) -> list[tuple[float, str]]:
        out = []
        for m in self.boot.markers():
            j = JOURNAL.match(m)
            if j and j.group(1) == tag:
                out.append((float(j.group(2)), j.group(3)))
        return out

    def kv(self, prefix: str) -> dict[str, str]:
        """``prefix`` lines of "key value" / "Key:value" form as a dict."""
        out = {}
        for line in self.lines(prefix):
            key, _, value = line.replace(":", " ", 1).partition(" ")
            out[key] = value.strip()
        return out


@pytest.fixture(scope="module")
def run(flash_env: FlashEnv, tmp_path_factory: pytest.TempPathFactory) -> SystemdRun:
    if not REAL_GATEDD.exists():  # flash_env took the stand-in, which does not read gatedd.conf
        pytest.skip("needs the real build/firmware/aarch64/gatedd (make test-flash builds it)")
    work = tmp_path_factory.mktemp("systemd-ecu")
    t0 = time.monotonic()
    with cache_lock():  # the Debian root and RAUC's host tools are cached in .cache/flash
        image = systemd_ecu.build_image(flash_env.keys.ca_cert, work / "image", rauc=True)
        rauc_bundle.build(flash_env.path("v3.gdb"), flash_env.path("v3.raucb"), flash_env.keys, work)
    base = f"built in {image.base.build_s:.1f} s" if image.base.build_s else "cached"
    TIMINGS.append((f"systemd root image + RAUC bundle (Debian base root {base})", time.monotonic() - t0))
    ecu_disk = work / "ecu.img"
    disk.clone(flash_env.factory_disk, ecu_disk)
    log = work / "console.log"
    t0 = time.monotonic()
    # The full bundle where the aarch64 wheels exist (gatedd + the depth service), else gatedd only.
    name = "v2.gdb" if flash_env.path("v2.gdb").exists() else "v3.gdb"
    version = flash_env.versions[name]
    install = Ecu(flash_env.image, ecu_disk, flash_env.bundles, work / "job-install", log=log).boot(
        job=f"ecu-install /mnt/bundles/{name} && touch /run/gatedepth/reboot"
    )
    assert install.marker(f"ECU-INSTALL ok slot=B version={version}"), install.markers()
    vm = systemd_ecu.SystemdEcu(
        image.ecu, ecu_disk, flash_env.bundles, work / "job", log=log, root=image.root
    )
    vm.job_dir.mkdir(parents=True, exist_ok=True)
    for name in ("checks.sh", "probe.sh"):
        shutil.copy(CHECKS / name, vm.job_dir / name)
    boot = vm.boot(job="sh /mnt/job/checks.sh", timeout=480)
    result = SystemdRun(boot, {}, image=image, log=log)
    health = [t for t, msg in result.journal("health") if "ECU-HEALTH ok" in msg]
    figures = f"health ok at {health[0]:.1f} s of uptime, " if health else ""
    TIMINGS.append(
        (
            f"systemd boot ({figures}{boot.wall_s:.0f} s with its checks) after a busybox install",
            time.monotonic() - t0,
        )
    )
    keep = REPO / "out" / "flash-logs"
    keep.mkdir(parents=True, exist_ok=True)
    shutil.copy(log, keep / "systemd_boot.log")
    assert not boot.timed_out and boot.marker("ECU-JOB-RESULT rc=0"), boot.text[-4000:]
    state = disk.read_state(ecu_disk, disk.Layout())
    assert state is not None
    result.state_after = state
    parts = bundle.read_parts(flash_env.path("v3.gdb"))
    result.slot_a_is_v3 = disk.slot_sha256(
        ecu_disk, disk.Layout(), "A", parts.image_size
    ) == bundle.sha256_file(bundle.extract_image(flash_env.path("v3.gdb"), work / "v3.ext4"))
    return result


def test_initramfs_selects_the_trial_slot_and_hands_over_to_systemd(run: SystemdRun):
    assert run.one("ECU-BOOT ").startswith("slot=B mode=trying"), run.boot.markers()
    assert "slot=B mode=trying" in run.one("ECU-TIME switch-root")
    # systemd finished the boot (running, or degraded by a failed unit) instead of hanging in it
    assert re.match(r"state=(running|degraded) ", run.one("ECU-SYSTEM")), run.one("ECU-SYSTEM")


def test_units_are_ordered_gatedd_first_then_depth_and_health(run: SystemdRun):
    gatedd_after = run.prop("gatedd.service", "After").split()
    assert "sys-subsystem-net-devices-can0.device" in gatedd_after and "network.target" in gatedd_after
    for unit in ("gatedepth-depth.service", "gatedepth-health.service"):
        assert "gatedd.service" in run.prop(unit, "After").split(), unit
        assert "gatedd.service" in run.prop(unit, "Wants").split(), unit
    started: dict[str, float] = {}
    for t, msg in run.journal("start"):
        m = re.search(r"systemd\[1\]: Start(?:ing|ed) ([\w-]+\.service)", msg)
        if m:
            started.setdefault(m.group(1), t)
    assert set(started) == set(UNITS), started
    # After= holds a start job back until gatedd's has finished (Type=simple: it was executed)
    assert started["gatedd.service"] < started["gatedepth-depth.service"], started
    assert started["gatedd.service"] < started["gatedepth-health.service"], started


def test_gatedd_runs_with_the_units_scheduling_and_sandbox(run: SystemdRun):
    status = run.kv("ECU-GATEDD-STATUS")
    assert status["NoNewPrivs"] == "1" and status["Seccomp"] == "2"  # the unit's syscall filter
    assert status["CapEff"] == status["CapBnd"] == "0000000000000000"  # SCHED_FIFO set by systemd before
    sched = run.one("ECU-GATEDD-SCHED")
    assert "SCHED_FIFO" in sched and "priority: 50" in sched, sched
    assert run.one("ECU-GATEDD-MEMLOCK").startswith("Max locked memory unlimited unlimited")
    ns = dict(kv.split("=", 1) for kv in run.one("ECU-GATEDD-MNTNS").split())
    assert ns["self"] != ns["init"], "gatedd shares PID 1's mount namespace: no ProtectSystem"
    mounts: dict[str, str] = {}
    for line in run.lines("ECU-GATEDD-MOUNT"):
        point, opts = line.split(" ", 1)
        mounts[point] = opts.split(",")[0]  # the last mount of a point wins, as in the kernel's view
    # ProtectSystem=strict: the whole tree read-only (the slot too) except what the unit names
    for ro in ("/", "/opt/gatedepth", "/data"):
        assert mounts.get(ro) == "ro", (ro, mounts)
    for rw in ("/dev/shm", "/run/gatedepth", "/var/lib/gatedd"):
        assert mounts.get(rw) == "rw", (rw, mounts)


def test_exposure_scores_of_the_units(run: SystemdRun):
    scores, labels = {}, {}
    for line in run.lines("ECU-SECURITY"):
        m = re.match(r"(\S+\.service)\s+([0-9.]+)\s+(\w+)", line)
        if m:
            scores[m.group(1)], labels[m.group(1)] = float(m.group(2)), m.group(3)
    assert set(scores) == set(UNITS), scores
    # gatedd and the decoder: no capabilities, CAN/UNIX/netlink only, kernel and clock protected;
    # the health unit keeps root's capabilities (its reboot request over D-Bus needs them)
    for unit in ("gatedd.service", "gatedepth-depth.service"):
        assert labels[unit] in ("OK", "SAFE"), (unit, scores[unit], labels[unit])
    assert scores["gatedepth-health.service"] < 9.0, scores


def test_depth_units_sandbox_on_a_live_process(run: SystemdRun):
    probe = run.kv("ECU-DEPTH-PROBE")
    assert probe["CapEff"] == "0000000000000000" and probe["CapBnd"] == "0000000000000000", probe
    assert probe["NoNewPrivs"] == "1" and probe["Seccomp"] == "2", probe  # RestrictAddressFamilies
    assert probe["nice"] == "10"
    assert (probe["write_usr"], probe["write_var"], probe["write_shm"]) == ("no", "no", "yes"), probe
    assert probe["tmp_entries"] == "0", "PrivateTmp: the service sees an empty /tmp of its own"
    assert probe["inet"] == "Address family not supported", probe
    assert re.search(r" can0 400#[0-9A-F]{16}$", probe["can"]), probe  # AF_CAN is allowed: gatedd's status
    assert probe["realtime"] == "no"


def test_depth_service_without_its_runtime_fails_visibly_and_does_not_hold_the_boot(run: SystemdRun):
    journal = " | ".join(msg for _, msg in run.journal("depth"))
    if run.one("ECU-SLOT-RUNTIME") == "absent":  # a bundle of gatedd and hw/ only
        assert "Failed at step EXEC spawning /opt/gatedepth/bin/gatedepth: No such file" in journal
        assert "status=203/EXEC" in journal and "Failed with result 'exit-code'" in journal
        assert int(run.prop("gatedepth-depth.service", "NRestarts")) >= 1  # Restart=on-failure
    else:  # the slot's runtime on the platform's CPython, under the unit's sandbox
        assert "Failed at step EXEC" not in journal, journal
        assert run.prop("gatedepth-depth.service", "ActiveState") == "active"
        assert "decoder: model gated2depth-realtime-int8" in journal, journal
        assert "Main process exited" not in journal, journal
        # the health check confirmed the slot on the depth service's DepthStatus (standby: idle)
        ok = [m for _, m in run.journal("health") if "ECU-HEALTH ok" in m]
        assert ok and "depth=idle" in ok[0] and "Fallback=none" in ok[0], ok


def test_killed_gatedd_is_restarted_after_restart_sec_with_the_laser_low(run: SystemdRun):
    assert run.prop("gatedd.service", "Restart") == "on-failure"
    kill = dict(kv.split("=", 1) for kv in run.one("ECU-KILL").split())
    restarted = dict(kv.split("=", 1) for kv in run.one("ECU-RESTARTED").split())
    assert restarted["pid"] != kill["pid"] and int(restarted["nrestarts"]) == int(kill["nrestarts"]) + 1
    assert "laser=0" in run.one("ECU-DOWN"), "laser line high while gatedd was down"
    exited = [
        t for t, msg in run.journal("restart") if "Main process exited, code=killed, status=9/KILL" in msg
    ]
    assert len(exited) == 1, run.journal("restart")
    again = [t for t, msg in run.journal("restart") if "Started gatedd.service" in msg and t > exited[0]]
    assert again, run.journal("restart")
    delay = again[0] - exited[0]
    assert RESTART_SEC <= delay < RESTART_SEC + 15.0, f"restarted {delay:.2f} s after the kill"
    after = run.one("ECU-AFTER")
    assert "status_frames=3" in after and "|gatedd ) out lo" in after, after
    # the booted slot (initramfs -> /run/gatedepth/booted) outlives a gatedd restart
    assert run.one("ECU-BOOTED-AFTER-RESTART") == "B"


def test_health_unit_confirms_the_trial_slot(run: SystemdRun):
    assert run.prop("gatedepth-health.service", "Result") == "success"
    health = [msg for _, msg in run.journal("health")]
    ok = [m for m in health if "ECU-HEALTH ok" in m]
    assert ok and "laser=held-low" in ok[0] and "status_frames=5" in ok[0], health
    assert any("ECU-MARK good slot=B" in m for m in health), health
    assert "primary=B A=good B=good" in run.one("ECU-STATE ")
    assert run.state_after["B"] == "good"  # on the disk after power-off (RAUC then activated A)


def test_rauc_installs_into_the_inactive_slot_through_the_same_boot_state(run: SystemdRun):
    status = dict(line.split("=", 1) for line in run.lines("ECU-RAUC-STATUS") if "=" in line)
    assert status.get("RAUC_SYSTEM_COMPATIBLE", "").strip("'") == "gatedepth-ecu-aarch64", status
    assert status.get("RAUC_SYSTEM_BOOTED_BOOTNAME", "").strip("'") == "B", status
    assert run.one("ECU-RAUC-INSTALL") == "rc=0", run.journal("rauc")
    log = [msg for _, msg in run.journal("rauc")]
    order = [
        next(i for i, m in enumerate(log) if key in m)
        for key in (
            "Verified inline signature",
            "Marking target slot appfs.0 as non-bootable",
            "Updating /dev/vda2",
            "Marking target slot appfs.0 as bootable",
            "succeeded",
        )
    ]
    assert order == sorted(order), log  # signature, then slot marked bad, written, activated
    # RAUC's "activate" is ecu-bootstate's: primary, on trial with the configured attempts
    assert "primary=A A=trying B=good attempts=2" in run.one("ECU-RAUC-STATE"), run.one("ECU-RAUC-STATE")
    assert (run.state_after["primary"], run.state_after["A"]) == ("A", "trying")
    assert run.slot_a_is_v3, "slot A does not hold the v3 image after the RAUC install"


def test_a_slot_whose_model_is_broken_is_rolled_back_by_the_sandboxed_health_unit(
    run: SystemdRun, flash_env: FlashEnv, tmp_path: Path
):
    """The rollback path of gatedepth-health.service under systemd, with its sandbox: a signed slot
    whose model is not its card's installs; on trial its depth service refuses the model, the health
    check fails and the unit asks systemd to reboot (exit 2 -> systemctl reboot) without marking the
    slot good, and the next boot falls back to slot A and marks B bad."""
    if not flash_env.path("broken-model.gdb").exists() or run.image is None:
        pytest.skip("needs the full bundles (the aarch64 gatedd and the depth service's wheels)")
    ecu_disk = tmp_path / "ecu.img"
    disk.clone(flash_env.factory_disk, ecu_disk)
    busybox = Ecu(flash_env.image, ecu_disk, flash_env.bundles, tmp_path / "job-busybox", log=run.log)
    install = busybox.boot(
        job="ecu-install --attempts 1 /mnt/bundles/broken-model.gdb && touch /run/gatedepth/reboot")
    assert install.marker("ECU-INSTALL ok slot=B version=2.1.0-broken-model"), install.markers()
    t0 = time.monotonic()
    vm = systemd_ecu.SystemdEcu(run.image.ecu, ecu_disk, flash_env.bundles, tmp_path / "job", log=run.log,
                                root=run.image.root)
    trial = vm.boot(timeout=480)  # no job: the boot ends only by the health unit's reboot request
    TIMINGS.append((f"systemd trial of a broken model to the health unit's reboot ({trial.wall_s:.0f} s)",
                    time.monotonic() - t0))
    assert not trial.timed_out, "the health unit did not reboot the ECU:\n" + trial.text[-4000:]
    assert trial.marker("ECU-BOOT slot=B mode=trying"), trial.markers()
    state = disk.read_state(ecu_disk, disk.Layout())  # its one attempt spent, never marked good
    assert state is not None, "no valid boot-state copy on the disk"
    assert (state["primary"], state["B"], state["attempts"]) == ("B", "trying", "0"), state
    after = busybox.boot(job="ecu-verify-slot")  # the initramfs falls back and marks B bad
    assert after.marker("ECU-BOOT slot=A mode=fallback"), after.markers()
    state = disk.read_state(ecu_disk, disk.Layout())
    assert state is not None and (state["primary"], state["A"], state["B"]) == ("A", "good", "bad"), state
