"""``make dist`` and ``make flash``: build the signed aarch64 bundle; install it on an ECU.

    python -m gdflash dist  [--gatedd PATH] [--version V] [--cert C --key K --ca CA]
    python -m gdflash flash --ecu emulated|user@host [--bundle PATH] [--dry-run]
    python -m gdflash info  BUNDLE

Without --cert/--key, dist signs with a development CA generated once into .cache/flash/pki-dev
(never committed; an ECU provisioned by ``flash --ecu emulated`` trusts it). A production build
passes the release signer's certificate, key and CA.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from gdflash import CACHE, DIST, HW_UPDATE, REPO, FlashError, bundle, disk, ecu, pki, wheels

DEFAULT_GATEDD = REPO / "build" / "firmware" / "aarch64" / "gatedd"
# The Python runtime's C libraries on the ECU, built beside gatedd by `make firmware`; the slot's
# bin/gatedepth points GATEDEPTH_SEQLOCK_LIB / GATEDEPTH_INPUT_LIB / GATEDEPTH_REFINE_LIB at their lib/
# copies. The rings' seqlock (gatedepth.seqlock) is required; the network's input transform
# (gatedepth.gated_input) and the depth refinement (gatedepth.depth_refine) make the decode faster,
# and the runtime computes the same without them.
SEQLOCK_LIB = "libgdseqlock.so"
INPUT_LIB = "libgdinput.so"
REFINE_LIB = "libgdrefine.so"
RUNTIME_LIBS = (SEQLOCK_LIB, INPUT_LIB, REFINE_LIB)
REMOTE_DIR = "/var/tmp/gatedepth-update"


def _version() -> str:
    import tomllib

    base = tomllib.loads((REPO / "runtime" / "pyproject.toml").read_text())["project"]["version"]
    try:
        rev = subprocess.run(
            ["git", "-C", str(REPO), "describe", "--always", "--dirty", "--exclude", "*"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return base
    return f"{base}+g{rev.replace('-dirty', '.dirty')}"


def _keys(args: argparse.Namespace) -> pki.SigningKeys:
    if args.cert or args.key or args.ca:
        if not (args.cert and args.key and args.ca):
            raise FlashError("--cert, --key and --ca go together (signer certificate, its key, the CA)")
        return pki.SigningKeys(Path(args.ca), Path(args.cert), Path(args.key))
    print("dist: signing with the development CA in .cache/flash/pki-dev (not for vehicles)", file=sys.stderr)
    return pki.make_keys(CACHE / "pki-dev", "dev")


MODELS = REPO / "models" / "quantized"


def prepared_graphs(models_dir: Path, work: Path) -> dict[str, Path]:
    """Each shipped model's faster equivalent graph, prepared here (gatedepth.fast_graph: it needs
    the onnx package, which the slot does not carry) to ship beside it as ``models/<stem>.fast/``."""
    from gatedepth import fast_graph

    out: dict[str, Path] = {}
    for model in sorted(models_dir.glob("*.onnx")):
        try:
            folder = fast_graph.prepare(model, work)
        except fast_graph.FastGraphError as exc:
            print(f"dist: {model.name}: no faster graph ({exc})", file=sys.stderr)
            continue
        out.update({f"models/{folder.name}/{f.name}": f for f in sorted(folder.iterdir())})
    return out


def app_inputs(
    version: str,
    gatedd: Path,
    runtime_libs: list[Path],
    site_packages: Path,
    versions: dict[str, str],
    work: Path,
) -> bundle.BundleInputs:
    """The application slot ``make dist`` ships (the A/B tests build their full bundles with it):
    gatedd, the depth service's installed packages and ``bin/gatedepth``, the INT8 models and
    cards with their prepared faster graphs (written under ``work``), hw/, the runtime's C
    libraries (RUNTIME_LIBS)."""
    return bundle.BundleInputs(
        version=version,
        gatedd=gatedd,
        hw_dir=REPO / "hw",
        models_dir=MODELS,
        site_packages=site_packages,
        extra_files={
            **{f"lib/{lib.name}": lib for lib in runtime_libs},
            **prepared_graphs(MODELS, work / "fast-graphs"),
        },
        versions=versions,
    )


def dist(args: argparse.Namespace) -> int:
    gatedd = Path(args.gatedd)
    if not gatedd.exists():
        raise FlashError(f"{gatedd} missing: build it with `make firmware ARCH=aarch64` (or pass --gatedd)")
    runtime_libs = [gatedd.parent / name for name in RUNTIME_LIBS]
    for lib in runtime_libs:
        if not lib.exists():
            raise FlashError(f"{lib} missing: build it with `make firmware ARCH=aarch64`")
        bundle.check_aarch64(lib)
    version = args.version or _version()
    out_dir = Path(args.out)
    work = CACHE / "dist-work"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    ws = wheels.fetch()
    runtime_wheel = wheels.build_runtime_wheel(work / "runtime-wheel")
    installed = wheels.install_tree(runtime_wheel, ws.wheels, work / "site-packages")
    inputs = app_inputs(
        version,
        gatedd,
        runtime_libs,
        work / "site-packages",
        {
            "gatedd": bundle.gatedd_version(gatedd),
            "python": wheels.PYTHON_VERSION,
            **{f"wheel_unavailable.{wheels._name(r)}": "none" for r in ws.failed},
        },
        work,
    )
    keys = _keys(args)
    name = f"gatedepth-{version}-aarch64"
    out = out_dir / f"{name}.gdb"
    meta = bundle.build(inputs, out, keys, work)
    shutil.copy2(work / "manifest.txt", out_dir / f"{name}.manifest.txt")
    (out_dir / f"{name}.manifest.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    shutil.copy2(keys.ca_cert, out_dir / "keyring.pem")
    report = out_dir / "wheels-report.txt"
    report.write_text(
        "".join(f"installed\t{w.name}\n" for w in installed)
        + "".join(f"not-installed\t{w.name}\n" for w in ws.wheels if w not in installed)
        + "".join(f"FAILED\t{r}\t{why}\n" for r, why in ws.failed.items())
    )
    (out_dir / "latest").write_text(out.name + "\n")
    shutil.rmtree(work, ignore_errors=True)  # the staged slot and its image: the bundle holds both
    print(
        f"dist: {out} ({out.stat().st_size / 2**20:.1f} MiB, {len(meta['files'])} files, "
        f"{len(installed)} wheels installed, {len(ws.failed)} unavailable: {', '.join(ws.failed) or 'none'})"
    )
    return 0


def _latest_bundle() -> Path:
    latest = DIST / "latest"
    if not latest.exists():
        raise FlashError(f"no bundle in {DIST}: run `make dist` first (or pass --bundle)")
    return DIST / latest.read_text().strip()


def flash_ssh(target: str, bundle_path: Path, dry_run: bool, reboot: bool) -> int:
    """Copy the bundle and the installer to a real ECU over SSH and run the installer there."""
    tools = [HW_UPDATE / t for t in ("ecu-install", "ecu-bootstate")]
    remote = f"{REMOTE_DIR}/{bundle_path.name}"
    sudo = "" if target.split("@", 1)[0] == "root" else "sudo -n "  # writing slots needs root
    steps = [
        ["ssh", target, f"mkdir -p {REMOTE_DIR}"],
        ["scp", "-q", str(bundle_path), *map(str, tools), f"{target}:{REMOTE_DIR}/"],
        # The ECU's own /etc/gatedepth/slots.conf and keyring decide where and what is trusted.
        [
            "ssh",
            target,
            f"{sudo}sh {REMOTE_DIR}/ecu-install {shlex.quote(remote)} && rm -f {shlex.quote(remote)}",
        ],
    ]
    if reboot:
        steps.append(["ssh", target, "systemctl reboot"])
    for cmd in steps:
        print("flash: " + shlex.join(cmd))
        if not dry_run and subprocess.run(cmd).returncode != 0:
            raise FlashError(f"flash to {target} failed at: {shlex.join(cmd)}")
    if not dry_run and not reboot:
        print(f"flash: installed; reboot {target} to run it (gatedepth-health.service confirms the slot)")
    return 0


def flash_emulated(bundle_path: Path, dry_run: bool) -> int:
    """Install on the emulated ECU in .cache/flash/ecu (provisioned with this bundle on first use)."""
    home = CACHE / "ecu"
    home.mkdir(parents=True, exist_ok=True)
    keyring = bundle_path.parent / "keyring.pem"
    if not keyring.exists():
        raise FlashError(
            f"{keyring} missing: the emulated ECU trusts the CA `make dist` left beside the bundle"
        )
    gatedd = home / "gatedd-of-bundle"
    with tempfile.TemporaryDirectory() as tmp:
        bundle.extract_file(bundle_path, "bin/gatedd", gatedd, Path(tmp))
    image = ecu.build_image(keyring, [gatedd], home, python=True)  # the bundle ships the depth service
    disk_img = home / "ecu.img"
    if not disk_img.exists():
        data = disk.emulated_site(home / "data", "emulated-ecu")
        disk.provision(disk_img, bundle_path, data)
        print(f"flash: provisioned {disk_img} with {bundle_path.name} in slot A (factory)")
    share = home / "bundles"
    shutil.rmtree(share, ignore_errors=True)
    share.mkdir()
    (share / bundle_path.name).hardlink_to(bundle_path.resolve())
    vm = ecu.Ecu(image, disk_img, share, home / "job", log=home / "console.log", memory_mib=1024)
    print(f"flash: emulated ECU {disk_img}, state {disk.read_state(disk_img, disk.Layout())}")
    if dry_run:
        print("flash: " + shlex.join(vm.command("console=ttyAMA0 gd.job=1")))
        return 0
    first = vm.boot(job=f"ecu-install /mnt/bundles/{bundle_path.name} && touch /run/gatedepth/reboot")
    print("\n".join("  " + m for m in first.markers()))
    if not first.marker("ECU-INSTALL ok"):
        raise FlashError(f"install refused or failed; console in {home / 'console.log'}")
    second = vm.boot(job="ecu-verify-slot")
    print("\n".join("  " + m for m in second.markers()))
    if not second.marker("ECU-MARK good"):
        raise FlashError(
            f"new slot did not pass its health check (rolled back); console in {home / 'console.log'}"
        )
    print(
        f"flash: done in {first.wall_s + second.wall_s:.0f} s; "
        f"state {disk.read_state(disk_img, disk.Layout())}"
    )
    return 0


def flash(args: argparse.Namespace) -> int:
    bundle_path = Path(args.bundle) if args.bundle else _latest_bundle()
    if not args.ecu:
        raise FlashError("ECU= is required: ECU=emulated or ECU=user@host")
    if args.ecu == "emulated":
        return flash_emulated(bundle_path, args.dry_run)
    if "@" not in args.ecu:
        raise FlashError(f"ECU={args.ecu!r}: expected 'emulated' or 'user@host'")
    return flash_ssh(args.ecu, bundle_path, args.dry_run, args.reboot)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="gdflash", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dist", help="build the signed aarch64 bundle into build/dist")
    d.add_argument("--gatedd", default=str(DEFAULT_GATEDD))
    d.add_argument("--version")
    d.add_argument("--out", default=str(DIST))
    d.add_argument("--cert")
    d.add_argument("--key")
    d.add_argument("--ca")
    f = sub.add_parser("flash", help="install a bundle on an ECU (example: flash --ecu emulated)")
    f.add_argument("--ecu", required=True)
    f.add_argument("--bundle")
    f.add_argument("--dry-run", action="store_true")
    f.add_argument("--reboot", action="store_true", help="reboot a real ECU after installing")
    i = sub.add_parser("info", help="print a bundle's manifest summary")
    i.add_argument("bundle")
    args = p.parse_args(argv)
    try:
        if args.cmd == "dist":
            return dist(args)
        if args.cmd == "flash":
            return flash(args)
        print(bundle.info(Path(args.bundle)))
        return 0
    except FlashError as e:
        print(f"gdflash: {e}", file=sys.stderr)
        return 1
