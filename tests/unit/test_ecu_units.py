"""The ECU's systemd units (hw/ecu/*.service) as systemd itself reads them: `systemd-analyze verify`
in a scratch root (the system's own unit files, stand-ins for the slot's executables) and
`systemd-analyze security --offline`; the depth service ordered after gatedd with at least its
hardening; its ExecStart accepted by `gatedepth serve`."""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
from gatedepth import HW_DIR, MODELS_DIR, REPO_ROOT

UNITS = ("gatedd.service", "gatedepth-depth.service")
SYSTEM_UNITS = Path("/lib/systemd/system")


def directives(unit: str) -> dict[str, list[str]]:
    """key -> values (in order) of a unit file, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n\s*", " ", (HW_DIR / "ecu" / unit).read_text())
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";", "[")) and "=" in line:
            key, value = line.split("=", 1)
            out.setdefault(key.strip(), []).append(value.strip())
    return out


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("systemd-analyze") is None or not SYSTEM_UNITS.is_dir():
        pytest.skip("systemd-analyze (Debian package systemd) is not installed")
    r = tmp_path_factory.mktemp("sdroot")
    shutil.copytree(SYSTEM_UNITS, r / "usr" / "lib" / "systemd" / "system", symlinks=True)
    (r / "etc" / "systemd" / "system").mkdir(parents=True)
    for unit in UNITS:
        shutil.copy(HW_DIR / "ecu" / unit, r / "etc" / "systemd" / "system" / unit)
        exe = Path(shlex.split(directives(unit)["ExecStart"][0])[0])
        stand_in = r / exe.relative_to("/")
        stand_in.parent.mkdir(parents=True, exist_ok=True)
        stand_in.write_text("#!/bin/sh\n")
        stand_in.chmod(0o755)
    return r


def test_systemd_accepts_the_units_without_a_warning(root):
    out = subprocess.run(["systemd-analyze", "verify", f"--root={root}", *UNITS], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout + out.stderr == "", out.stdout + out.stderr


def exposure(root: Path, unit: str) -> tuple[float, str]:
    out = subprocess.run(["systemd-analyze", "security", "--offline=yes", f"--root={root}", unit],
                         capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+) (\w+)", out.stdout + out.stderr)
    assert m, out.stdout + out.stderr
    return float(m.group(1)), m.group(2)


def test_systemd_rates_both_units_ok_or_safe(root):
    for unit in UNITS:
        score, label = exposure(root, unit)
        assert label in ("OK", "SAFE"), (unit, score, label)


# gatedd.service's sandbox lines that the depth service does not copy, and why: gatedd runs
# SCHED_FIFO (the decoder gets RestrictRealtime instead), and its syscall filter and
# MemoryDenyWriteExecute are a C program's (CPython, onnxruntime and libffi need more).
NOT_COPIED = {"CPUSchedulingPolicy", "CPUSchedulingPriority", "LimitMEMLOCK", "SystemCallFilter",
              "SystemCallErrorNumber", "MemoryDenyWriteExecute", "RuntimeDirectory",
              "RuntimeDirectoryPreserve",
              "StateDirectory", "StateDirectoryMode", "ReadWritePaths"}
SANDBOX = re.compile(r"^(Protect|Restrict|Private|NoNewPrivileges|Capability|Ambient|Lock|Memory|SystemCall|"
                     r"ReadWrite|Runtime|State|CPUScheduling|LimitMEMLOCK)")


def test_depth_service_has_every_sandbox_line_of_gatedd_but_the_named_ones():
    g, d = directives("gatedd.service"), directives("gatedepth-depth.service")
    for key in (k for k in g if SANDBOX.match(k) and k not in NOT_COPIED):
        assert d.get(key) == g[key], key
    assert d["RestrictRealtime"] == ["yes"] and "RestrictRealtime" not in g


def test_depth_service_runs_after_gatedd_with_its_hardening():
    g, d = directives("gatedd.service"), directives("gatedepth-depth.service")
    assert "gatedd.service" in " ".join(d["After"]).split()
    assert "gatedd.service" in " ".join(d["Wants"]).split()
    for key in ("ProtectSystem", "NoNewPrivileges", "Restart", "RestartSec", "StartLimitIntervalSec",
                "StartLimitBurst", "StandardError"):
        assert d[key] == g[key], key
    assert "/dev/shm" in " ".join(d["ReadWritePaths"]).split()
    assert d["CapabilityBoundingSet"] == [""]  # none at all
    assert int(d["Nice"][0]) > 0 and "CPUSchedulingPolicy" not in d  # never above gatedd


def test_exec_start_is_what_gatedepth_serve_accepts():
    from gatedepth.commands import serve

    words = shlex.split(directives("gatedepth-depth.service")["ExecStart"][0])
    assert words[0].endswith("/bin/gatedepth") and words[1] == "serve"
    parser = argparse.ArgumentParser(exit_on_error=False)
    serve.register(parser)
    args = parser.parse_args(words[2:])
    assert args.require_model and args.can_interface == "socketcan" and args.ring == "/gatedepth-ring"
    # the bundle puts models/quantized/* in the slot's models/
    assert args.model.parent == Path("/opt/gatedepth/models") and (MODELS_DIR / args.model.name).is_file()
    # the slot's launcher (release/slot/bin/gatedepth) points the rings at the slot's seqlock library
    assert words[0] == "/opt/gatedepth/bin/gatedepth"
    launcher = (REPO_ROOT / "release" / "slot" / "bin" / "gatedepth").read_text()
    assert "GATEDEPTH_SEQLOCK_LIB=${GATEDEPTH_SEQLOCK_LIB:-$slot/lib/libgdseqlock.so}" in launcher
    assert "GATEDEPTH_INPUT_LIB=${GATEDEPTH_INPUT_LIB:-$slot/lib/libgdinput.so}" in launcher
    assert "GATEDEPTH_REFINE_LIB=${GATEDEPTH_REFINE_LIB:-$slot/lib/libgdrefine.so}" in launcher


def test_ecu_without_systemd_starts_the_depth_service_as_the_unit_does():
    """hw/update/ecu-app-start (the emulated ECU) passes serve the unit's options, its own devices."""
    unit = shlex.split(directives("gatedepth-depth.service")["ExecStart"][0])
    script = re.sub(r"\\\n\s*", " ", (HW_DIR / "update" / "ecu-app-start").read_text())
    line = next(ln for ln in script.splitlines() if "/bin/gatedepth\" serve " in ln)
    start = shlex.split(line.split("/bin/gatedepth\" ", 1)[1].split(">", 1)[0])
    assert start[0] == unit[1] == "serve"
    options = lambda words: sorted(w for w in words if w.startswith("--"))  # noqa: E731
    assert options(start) == options(unit)
    assert Path(start[start.index("--model") + 1]).name == Path(unit[unit.index("--model") + 1]).name
