"""The eight HIL scenarios on one VM boot: the real gatedd in the rig VM (slcan0, gpio-sim,
ivshmem), the simulated camera and vehicle on the host, the depth runtime as its own process.

The scenarios run in file order and share the daemon: each leaves it running, configured and
synced (scenario 8 restarts it and ends configured again).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Iterator

import numpy as np
import pytest
from gatedepth.can import dbc
from gatedepth.can.candump import read_log
from gatedepth.dataset import Dataset
from gatedepth.decoders import LsqDecoder
from gatedepth.depth_service import NOT_DECODED
from gatedepth.gates import GateConfig, SliceGate, default_gates
from gatedepth.metrics import compute_metrics
from gatedepth.model_runtime import ModelDecoder
from gatedepth.recorder import record
from gatedepth.ring import L
from gatedepth.ringview import RingAuditor, RingView
from gatedepth_rig.camera_server import gates_key
from gatedepth_rig.depth_runtime import digest, shipped_model
from gatedepth_rig.rig import RIG_SYNC_LOST_MS, RIG_TIMEOUTS_MS, Rig
from helpers import (
    FAULT_CAMERA_ERROR,
    FAULT_CAMERA_STALL,
    FAULT_STANDSTILL,
    FAULT_SYNC_LOST,
    RuntimeProc,
    expected_digest,
    statuses,
    truth_depth,
    wait_status,
)

pytestmark = pytest.mark.hil

FLAG_SYNCED, FLAG_LASER_ON = L["GD_FRAME_FLAG_SYNCED"], L["GD_FRAME_FLAG_LASER_ON"]
FLAG_CAMERA_ERROR = L["GD_FRAME_FLAG_CAMERA_ERROR"]
_STATES, _SYNC = dbc.choices("GatedStatus", "State"), dbc.choices("GatedStatus", "SyncState")
STATE_STANDBY, STATE_RUNNING, STATE_FAULT = _STATES["standby"], _STATES["running"], _STATES["fault"]
SYNC_SYNCED, SYNC_LOST = _SYNC["synced"], _SYNC["lost"]
# Measured on this drive (3-150 m): least squares, on the ~7-11 % of pixels it answers (the rough
# road returns too little beyond the beam cut-off), MAE 4.1 m over `make demo`'s 72 frame sets and
# 7.6 m over the 6 frame sets `make model` scores offline; the shipped real-time INT8 model, over
# every pixel, 3.9 m and 3.8 m. Torn or misaddressed images are caught exactly, by the digests of
# the images the camera delivered and, with a shipped INT8 model, by the runtime's depth having to
# equal the model applied offline to those images; the model's depth is then held to MAE_LIMIT_M
# over every pixel. Without a model, least squares is held to LSQ_MAE_LIMIT_M on its own pixels.
MAE_LIMIT_M = 4.5
LSQ_MAE_LIMIT_M = 9.0
# Vehicle time of a frame set vs the simulator's true vehicle time at the frame set's guest
# CLOCK_MONOTONIC stamp, mapped to the host clock (rig.gpio.guest_clock_offset_ns, < 1 ms). The
# error is the daemon's CanTSyn error: SYNC/FUP cross slcan (~1.6 ms round trip) and must be
# time-stamped at reception; 20 ms leaves room for TCG scheduling on a loaded 2-core host.
SYNC_ERROR_BOUND_NS = 20_000_000
STEADY_FRAME_SETS = 300
NEW_GATES = GateConfig(slices=(SliceGate(142, 259, 101, 500), SliceGate(387, 460, 324, 630),
                               SliceGate(614, 749, 245, 1270)), config_id=42)


def model_path() -> object:
    return shipped_model()


def decoded_by(rec: dict, decoder: str) -> str:
    """The decoder the depth runtime must have named for a result: ``decoder``, or none at all for a
    frame set gatedd flagged with a camera error (an exposure served too late and blanked)."""
    return NOT_DECODED if rec["flags"] & FLAG_CAMERA_ERROR else decoder


@pytest.fixture(scope="module")
def ring(rig: Rig) -> Iterator[RingAuditor]:
    rig.source.wait_ready(rig.camera.gates)
    rig.source.wait_ready(NEW_GATES)  # scenario 2's gates: rendered before capture starts
    rig.source.prerender(rig.camera.gates)
    t = time.time()
    rig.start_daemon()
    wait_status(rig, lambda st: st["State"] == STATE_STANDBY, 30, since=t)
    r = rig.tool("mode", "run")
    assert r.returncode == 0, r.stdout + r.stderr
    deadline = time.monotonic() + 30
    while not rig.ring_path.exists() or rig.ring_path.stat().st_size == 0:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    auditor = RingAuditor(RingView(rig.ring_path)).start()
    yield auditor
    auditor.stop()


@pytest.fixture(scope="module")
def runtime(rig: Rig, ring: RingAuditor) -> Iterator[RuntimeProc]:
    out = rig.work / "runtime"
    shutil.rmtree(out, ignore_errors=True)
    rt = RuntimeProc(rig, out, model_path()).start()
    yield rt
    rt.stop()


def vehicle_time_error_ns(rig: Rig, meta: object) -> int:
    """Frame set's vehicle time minus the simulator's true vehicle time at its guest mono stamp."""
    host_ns = meta.mono_time_ns + rig.gpio.guest_clock_offset_ns()  # type: ignore[attr-defined]
    return meta.vehicle_time_ns - rig.vehicle.true_time_ns(host_ns)  # type: ignore[attr-defined]


def wait_frames(ring: RingAuditor, count: int, timeout: float, pred: object = None) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        seqs = [n for n in ring.seqs() if pred is None or pred(ring.meta(n))]  # type: ignore[operator]
        if len(seqs) >= count:
            return seqs
        time.sleep(0.1)
    raise TimeoutError(f"fewer than {count} matching frame sets in {timeout} s (have {len(ring.seqs())})")


def test_1_steady_run_every_frame_set_in_order_depth_and_vehicle_time(rig: Rig, ring: RingAuditor,
                                                                       runtime: RuntimeProc) -> None:
    seqs = wait_frames(ring, STEADY_FRAME_SETS, 120)
    # Every frame set published, in order, no gap (the auditor reads every slot header).
    assert seqs == list(range(seqs[0], seqs[-1] + 1)), "gap in the published frame sets"
    assert ring.log.missed == 0 and ring.log.regressions == [], ring.log.missed_detail
    assert ring.log.lapped == 0, "the auditor fell behind the ring: cannot vouch for every frame set"
    assert len(ring.log.sessions) == 1
    for n in seqs:
        served = rig.camera.served[n]
        meta = ring.meta(n)
        assert meta.seq == n and meta.config_id == served.config_id == 1
        assert meta.gates == served.gates == gates_key(default_gates())
    steady = [ring.meta(n) for n in seqs[30:]]  # after the first SYNC/FUP pairs
    assert all(m.flags & FLAG_SYNCED for m in steady), [(m.seq, m.flags) for m in steady if not m.flags & 1]
    # The laser fires for every set unless an interlock really tripped: on this shared 2-core TCG
    # host the guest is sometimes descheduled past the rig's 250 ms watchdog (logged by gatedd).
    off = [m.seq for m in steady if not m.flags & FLAG_LASER_ON]
    print(f"laser off in {len(off)} of {len(steady)} steady frame sets {off[:10]}")
    assert len(off) <= 0.05 * len(steady)
    if off:
        assert "interlock:" in rig.daemon_log() and "set (faults" in rig.daemon_log()

    # The runtime decodes the newest, counts what it skipped, never uses a torn read.
    res = runtime.wait_results(20, 120)
    got = [r["seq"] for r in res]
    assert got == sorted(set(got)), "runtime went backwards or repeated a frame set"
    for prev, cur in zip(res, res[1:], strict=False):
        assert cur["skipped"] == cur["seq"] - prev["seq"] - 1
    skipped = sum(r["skipped"] for r in res[1:])
    print(f"runtime: {len(res)} decoded, {skipped} skipped, {res[-1]['torn_total']} torn reads discarded, "
          f"decode {np.median([r['decode_s'] for r in res]) * 1e3:.0f} ms median")
    # A set gatedd flags with a camera error (an exposure the camera served too late, blanked) is
    # published without an estimate, never decoded from its blank image.
    blank = [r for r in res if r["flags"] & FLAG_CAMERA_ERROR]
    print(f"runtime: {len(blank)} frame sets with a camera error, published without an estimate")
    assert all(r["decoder"] == NOT_DECODED and r["valid_share"] == 0.0 for r in blank)
    res = [r for r in res if not r["flags"] & FLAG_CAMERA_ERROR]
    for r in res:
        want = expected_digest(rig, rig.camera.served[r["seq"]])
        assert r["digest"] == want, f"torn or wrong images in frame set {r['seq']}"
    # Depth against the simulated scene's ground truth.
    maes = []
    decoder = "model" if model_path() is not None else "lsq"
    limit = MAE_LIMIT_M if decoder == "model" else LSQ_MAE_LIMIT_M
    for r in res:
        assert r["decoder"] == decoder
        if not r.get("saved"):
            continue
        depth = np.load(rig.work / "runtime" / "depth" / f"{r['session']}-{r['seq']}.npy").astype(np.float32)
        m = compute_metrics(depth, truth_depth(rig, rig.camera.served[r["seq"]]))
        maes.append(m["mae"])
    print(f"depth MAE ({decoder}) per saved frame set [m]: {np.round(maes, 2).tolist()} (limit {limit:.1f})")
    assert maes and float(np.mean(maes)) < limit
    # The chain adds nothing: the same decoder on the camera's own images gives the same depth (and,
    # the laser on, the same confidence; without it the confidence is "unknown", not saved).
    r = next(r for r in res if r.get("saved") and r["flags"] & FLAG_LASER_ON)
    s = rig.camera.served[r["seq"]]
    _, fs = rig.source.frame_set(s.gates, s.scene)
    imgs = np.stack([fs[k] if s.laser[k] else fs[3] for k in range(3)] + [fs[3]])
    g = GateConfig.from_ring_fields(s.gates, s.config_id)
    dec = ModelDecoder(model_path()) if decoder == "model" else LsqDecoder()  # type: ignore[arg-type]
    want, valid = dec.decode(imgs[:3], imgs[3], g)
    want = np.where(valid, want, 0.0)
    got = np.load(rig.work / "runtime" / "depth" / f"{r['session']}-{r['seq']}.npy").astype(np.float32)
    assert np.allclose(got, want, rtol=2e-3, atol=0.01)
    if decoder == "model":  # and its per-pixel confidence, from the same decode
        conf = dec.decode_with_confidence(imgs[:3], imgs[3], g)[2]  # type: ignore[union-attr]
        assert conf is not None and r.get("confidence_saved")
        saved = np.load(rig.work / "runtime" / "confidence" / f"{r['session']}-{r['seq']}.npy")
        assert np.allclose(saved.astype(np.float32), conf, atol=1e-3)
    assert not any(r.get("confidence_saved") for r in res if not r["flags"] & FLAG_LASER_ON)


def test_1_steady_run_vehicle_time_within_bound_of_true_time(rig: Rig, ring: RingAuditor) -> None:
    seqs = wait_frames(ring, STEADY_FRAME_SETS, 60)[30:]
    vt = [ring.meta(n).vehicle_time_ns for n in seqs]
    backwards = sum(b < a for a, b in zip(vt, vt[1:], strict=False))
    e_ms = np.array([vehicle_time_error_ns(rig, ring.meta(n)) for n in seqs]) / 1e6
    lag = np.array(rig.vehicle.sync_send_lag_ns) / 1e6
    print(f"vehicle time error [ms]: median {np.median(e_ms):.1f}, min {e_ms.min():.1f}, "
          f"max {e_ms.max():.1f} over {len(e_ms)} frame sets (bound +-{SYNC_ERROR_BOUND_NS / 1e6:.0f}); "
          f"the simulator's SYNC left {np.median(lag):.2f} ms (max {lag.max():.2f}) after its stamp, "
          f"{rig.vehicle.sent['sync_without_fup']} late ones sent without FUP")
    # A one-sided error (vehicle time always late) that steps at each SYNC means the SYNC was
    # time-stamped when the daemon's loop read it, not when the kernel received it.
    print(f"vehicle time went backwards {backwards} times over {len(vt)} frame sets")
    assert np.abs(e_ms).max() * 1e6 <= SYNC_ERROR_BOUND_NS, \
        "frame-set vehicle time off the simulator's true time (SYNC/FUP reception stamps?)"
    assert backwards == 0, "vehicle time must never run backwards"


def test_2_configure_gate_delays_over_can_takes_effect_at_a_boundary(rig: Rig, ring: RingAuditor,
                                                                      runtime: RuntimeProc) -> None:
    rig.source.wait_ready(NEW_GATES)
    shutil.copy(rig.work / "tool-freshness.json", rig.work / "tool-freshness-old.json")  # for scenario 3
    slices = [f"{int(s.delay_ns)}:{int(s.gate_width_ns)}:{int(s.pulse_width_ns)}:{s.pulse_count}"
              for s in NEW_GATES.slices]
    r = rig.tool("configure", "--config-id", "42", *sum([["--slice", s] for s in slices], []))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ack" in (r.stdout + r.stderr).lower()
    new = wait_frames(ring, 10, 30, lambda m: m is not None and m.config_id == 42)
    first = new[0]
    before = ring.meta(first - 1)
    assert before is not None and before.config_id == 1  # the set before ran the old plan whole
    trace = [(e[5], e[1], e[2]) for e in rig.camera.expose_log if first - 1 <= e[1] <= first + 1]
    trace += [(p[3], "PROGRAM", p[0]) for p in rig.camera.programs if p[0] == 42]
    trace = sorted(trace)
    (rig.work / "scenario2-trace.txt").write_text("\n".join(map(str, trace)) + "\n"
                                                  + rig.daemon_log()[-6000:])
    for n in new:
        meta = ring.meta(n)
        assert meta.gates == gates_key(NEW_GATES)
        assert rig.camera.served[n].gates == gates_key(NEW_GATES), (n, first, trace)
    # The camera was reprogrammed after the old set's last gated slice and before the new set's
    # first (in the order of the requests on the control line): at a frame-set boundary.
    prog = next(p[3] for p in rig.camera.programs if p[0] == 42)
    log = rig.camera.expose_log
    last_old = max(e[5] for e in log if e[1] == first - 1 and e[2] == 2)
    first_new = min(e[5] for e in log if e[1] == first and e[2] == 0)
    assert last_old < prog < first_new, trace
    assert rig.camera.served[first - 1].gates == gates_key(default_gates())
    assert not any(s.mixed for s in list(rig.camera.served.values()))  # the camera thread adds to it
    # The slices really changed: the delays shift every profile by 4.5 m. Measured offline on the
    # drive's pixels with laser signal (~6 % of them at night): 8.7-9.0 DN mean |difference| with
    # the same noise draws, 3.3 DN between two noise draws of the same gates.
    s_new = rig.camera.served[first]
    _, fs_new = rig.source.frame_set(s_new.gates, s_new.scene)
    _, fs_old = rig.source.frame_set(gates_key(default_gates()), s_new.scene)
    old3 = fs_old[:3].astype(np.int32)
    lit = (old3.max(axis=0) - old3.min(axis=0)) >= 55
    assert lit.mean() > 0.02
    assert np.abs(fs_new[:3].astype(np.int32) - old3)[:, lit].mean() > 6.0
    # The runtime saw the new id; there is no model for these gates -> least squares + warning.
    res = runtime.wait_results(1, 60, lambda rec: rec["config_id"] == 42)
    assert all(rec["decoder"] == decoded_by(rec, "lsq") for rec in res)
    assert "config id 42" in runtime.stderr() and "least squares" in runtime.stderr()
    old = [rec for rec in runtime.results() if rec["config_id"] == 1]
    want_old = "model" if model_path() is not None else "lsq"
    assert old and all(rec["decoder"] == decoded_by(rec, want_old) for rec in old)
    wait_status(rig, lambda st: st["ConfigId"] == 42, 5)


@pytest.mark.parametrize("case, want", [
    ("out_of_range", "out_of_range"), ("over_budget", "safety_budget"),
    ("wrong_mac", "authentication"), ("replay", "replay"),
])
def test_3_rejected_configuration_nack_with_reason_nothing_changes(rig: Rig, ring: RingAuditor,
                                                                    case: str, want: str) -> None:
    good = ["142:259:101:500", "387:460:324:630", "614:749:245:1270"]
    slices = {
        "out_of_range": ["2500:259:101:500", *good[1:]],  # delay beyond timing.max_delay_ns
        # 2.25 x the calibration's laser on-time: over the Class 1 budget (hw/illuminator/README.md)
        "over_budget": ["142:259:101:1900", "387:460:324:1900", "614:749:245:1900"],
        "wrong_mac": good, "replay": good,
    }[case]
    args = ["configure", "--config-id", "77", *sum([["--slice", s] for s in slices], [])]
    programs = len(rig.camera.programs)
    t = time.time()
    if case == "wrong_mac":
        bad = rig.work / "wrong.key"
        bad.write_bytes(bytes(16))
        bad.chmod(0o600)
        r = rig.tool(*args, key=bad, state=rig.work / "wrong-freshness.json")
    elif case == "replay":
        # The tool's state as it was before scenario 2: freshness values already accepted.
        r = rig.tool(*args, state=rig.work / "tool-freshness-old.json")
    else:
        r = rig.tool(*args)
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    assert want in out, out
    if case == "out_of_range":
        assert "slice 0, delay" in out, out  # ConfigAck.Detail names the slice and the field
    if case == "over_budget":
        assert "average power, whole train" in out, out  # ... and the IEC 60825-1 rule
    time.sleep(0.5)
    n = ring.seqs()[-1]
    assert ring.meta(n).config_id == 42
    assert len(rig.camera.programs) == programs
    assert all(st["ConfigId"] == 42 for _, st in statuses(rig, t))


def test_4_camera_stall_laser_low_within_budget_fault_then_recovery(rig: Rig, ring: RingAuditor) -> None:
    # The rig's camera timeout, plus the daemon's detection (1 ms monitor), the watcher's 0.5 ms
    # poll and the virtio hop, plus up to ~0.1 s of TCG scheduling delay on a loaded host.
    budget_ns = (RIG_TIMEOUTS_MS["camera_timeout_ms"] + 100) * 1_000_000
    rig.gpio.wait_value(1, 10, after_ns=time.monotonic_ns())  # firing before the stall
    t_wall = time.time()
    t0 = time.monotonic_ns()
    rig.camera.set_stalled(True)
    try:
        time.sleep((budget_ns / 1e9) + 0.5)
        ev = rig.gpio.since(t0)
        highs = [e for e in ev if e[1] == 1]
        lows = [e for e in ev if e[1] == 0]
        assert lows, "laser line never went low"
        t_low = lows[0][0] if not highs else min(e[0] for e in lows if e[0] > highs[-1][0])
        print(f"camera stall -> laser line low after {(t_low - t0) / 1e6:.1f} ms "
              f"(budget {budget_ns / 1e6:.0f} ms)")
        assert t_low - t0 <= budget_ns
        assert rig.gpio.value() == 0
        wait_status(rig, lambda st: st["FaultBits"] & FAULT_CAMERA_STALL and st["LaserOn"] == 0
                    and st["State"] == STATE_FAULT, 2, since=t_wall)
    finally:
        rig.camera.set_stalled(False)
    t1 = time.time()
    wait_status(rig, lambda st: not st["FaultBits"] & FAULT_CAMERA_STALL and st["State"] == STATE_RUNNING
                and st["LaserOn"] == 1, 10, since=t1)
    rig.gpio.wait_value(1, 5, after_ns=time.monotonic_ns() - 10**9)
    n = ring.seqs()[-1]
    wait_frames(ring, 1, 10, lambda m: m is not None and m.seq > n + 5 and m.flags & FLAG_LASER_ON)


def test_5_standstill_laser_off_moving_laser_back(rig: Rig, ring: RingAuditor) -> None:
    t = time.time()
    rig.vehicle.set_speed(0.0)
    try:
        wait_status(rig, lambda st: st["FaultBits"] & FAULT_STANDSTILL and st["LaserOn"] == 0, 3, since=t)
        time.sleep(0.3)
        t0 = time.monotonic_ns()
        n0 = ring.seqs()[-1]
        time.sleep(1.0)
        assert all(e[1] == 0 for e in rig.gpio.since(t0)) and rig.gpio.value() == 0
        off = [ring.meta(n) for n in ring.seqs() if n > n0]
        assert off and all(not m.flags & FLAG_LASER_ON for m in off)
        assert all(rig.camera.served[m.seq].laser == (0, 0, 0) for m in off if m.seq in rig.camera.served)
    finally:
        rig.vehicle.set_speed(36.0)
    t1 = time.time()
    wait_status(rig, lambda st: not st["FaultBits"] & FAULT_STANDSTILL and st["LaserOn"] == 1, 3, since=t1)
    rig.gpio.wait_value(1, 3, after_ns=time.monotonic_ns() - 5 * 10**8)


def test_6_time_sync_lost_frames_unsynced_regained_synced(rig: Rig, ring: RingAuditor) -> None:
    t = time.time()
    rig.vehicle.set_sync(False)
    try:
        wait_status(rig, lambda st: st["SyncState"] == SYNC_LOST and st["FaultBits"] & FAULT_SYNC_LOST,
                    RIG_SYNC_LOST_MS / 1000 + 3, since=t)
        n0 = ring.seqs()[-1]
        wait_frames(ring, 5, 5, lambda m: m is not None and m.seq > n0)
        lost = [ring.meta(n) for n in ring.seqs() if n > n0 + 1]  # n0 + 1 may have started synced
        assert all(not m.flags & FLAG_SYNCED for m in lost), [(m.seq, m.flags) for m in lost]
        assert all(m.flags & FLAG_LASER_ON for m in lost)  # time sync alone does not stop the laser
    finally:
        rig.vehicle.set_sync(True)
    t1 = time.time()
    wait_status(rig, lambda st: st["SyncState"] == SYNC_SYNCED, 5, since=t1)
    n1 = ring.seqs()[-1]
    wait_frames(ring, 5, 5, lambda m: m is not None and m.seq > n1 and m.flags & FLAG_SYNCED)


def test_7_runtime_killed_daemon_never_stalls_runtime_resumes_newest(rig: Rig, ring: RingAuditor,
                                                                     runtime: RuntimeProc) -> None:
    runtime.wait_results(1, 30)
    n0 = ring.seqs()[-1]
    runtime.kill()
    time.sleep(2.0)
    n_dead = ring.seqs()[-1]
    assert n_dead - n0 >= 20, "daemon stalled while the runtime was dead"
    before = len(runtime.results())
    last_at_restart = RingView(rig.ring_path).last_seq
    runtime.start()
    res = runtime.wait_results(before + 3, 60)[before:]
    assert res[0]["seq"] >= last_at_restart  # the newest, not the stale slots
    assert res[0]["skipped"] == 0
    seqs = ring.seqs()
    assert seqs == list(range(seqs[0], seqs[-1] + 1)) and ring.log.missed == 0 == ring.log.lapped


def test_record_in_rig_dataset_layout_vehicle_time_can_log_and_drops(rig: Rig, ring: RingAuditor) -> None:
    out = rig.work / "record"
    shutil.rmtree(out, ignore_errors=True)
    t = time.time()
    stats = record(RingView(rig.ring_path), out, 4.0, lambda: list(rig.monitor.frames))
    assert stats.recorded >= 5
    # Dropping to keep up, and counting it: every frame set published while recording is accounted.
    assert stats.recorded + stats.dropped == stats.last_seq - stats.first_seq + 1
    ds = Dataset(out)
    ids = ds.ids()
    assert ids == sorted(stats.ids) and ds.read_split("all") == stats.ids
    metas = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert [m["id"] for m in metas] == stats.ids
    for m in metas[:3]:
        slices = ds.read_slices(m["id"])
        assert slices.shape == (3, 720, 1280) and ds.read_ambient(m["id"]) is not None
        served = rig.camera.served[m["seq"]]
        want = expected_digest(rig, served)
        got = digest(np.concatenate([slices, ds.read_ambient(m["id"])[None]]))
        assert got == want  # the recorded images are the camera's, bit for bit
        assert m["config_id"] == ring.meta(m["seq"]).config_id and m["synced"]
    assert all(m["synced"] for m in metas)
    assert all(m["vehicle_time_ns"] == ring.meta(m["seq"]).vehicle_time_ns for m in metas)
    log = list(read_log(out / "can.log"))
    ids_seen = {f.can_id for f in log}
    assert {0x080, 0x300, 0x400} <= ids_seen  # TimeSync, VehicleState, GatedStatus
    assert all(f.timestamp >= t - 1 for f in log)


def test_8_daemon_killed_supervisor_restarts_in_standby_laser_off_until_configured(
        rig: Rig, ring: RingAuditor) -> None:
    sessions = len(ring.log.sessions)
    t = time.time()
    rig.agent.run("kill_child gatedd 9")
    t0 = time.monotonic_ns()
    wait_status(rig, lambda st: st["State"] == STATE_STANDBY and st["LaserOn"] == 0, 15, since=t + 0.3)
    assert "exited" in rig.daemon_log() and rig.daemon_log().count("RIG: start gatedd") >= 2
    time.sleep(1.0)
    assert rig.gpio.value() == 0
    assert all(e[1] == 0 for e in rig.gpio.since(t0 + 5 * 10**8))
    assert all(st["State"] == STATE_STANDBY for _, st in statuses(rig, time.time() - 0.8))
    # The restarted daemon still knows which freshness values it accepted: a recorded mode
    # command (freshness 1, as a tool without state sends it) is a replay, and changes nothing.
    r = rig.tool("mode", "run", state=rig.work / "no-such-freshness.json")
    assert r.returncode != 0 and "replay" in r.stdout + r.stderr, r.stdout + r.stderr
    time.sleep(0.5)
    assert rig.gpio.value() == 0
    r = rig.tool("mode", "run")
    assert r.returncode == 0, r.stdout + r.stderr
    wait_status(rig, lambda st: st["State"] == STATE_RUNNING and st["LaserOn"] == 1, 10)
    rig.gpio.wait_value(1, 5, after_ns=time.monotonic_ns() - 10**9)
    deadline = time.monotonic() + 20
    while len(ring.log.sessions) == sessions or len(ring.seqs()) < 10:
        assert time.monotonic() < deadline, "no frame sets from the restarted daemon"
        time.sleep(0.2)


def test_9_camera_gone_fault_on_can_laser_low_daemon_keeps_running_capture_resumes(
        rig: Rig, ring: RingAuditor) -> None:
    # Loss is seen at the control line's EOF: the same budget as a stall, much less is expected.
    budget_ns = (RIG_TIMEOUTS_MS["camera_timeout_ms"] + 100) * 1_000_000
    starts = rig.daemon_log().count("RIG: start gatedd")
    rig.gpio.wait_value(1, 10, after_ns=time.monotonic_ns())  # firing before
    t_wall = time.time()
    t0 = time.monotonic_ns()
    rig.camera.set_absent(True)
    try:
        time.sleep(3.0)
        ev = rig.gpio.since(t0)
        highs = [e for e in ev if e[1] == 1]
        lows = [e for e in ev if e[1] == 0]
        assert lows, "laser line never went low"
        t_low = lows[0][0] if not highs else min(e[0] for e in lows if e[0] > highs[-1][0])
        print(f"camera gone -> laser line low after {(t_low - t0) / 1e6:.1f} ms "
              f"(budget {budget_ns / 1e6:.0f} ms)")
        assert t_low - t0 <= budget_ns
        assert rig.gpio.value() == 0
        sts = statuses(rig, t_wall + (t_low - t0) / 1e9 + 0.3)
        times = [ts for ts, _ in sts]
        gaps = np.diff([t_wall + (t_low - t0) / 1e9, *times, time.time()])
        print(f"camera gone: {len(sts)} GatedStatus in {times[-1] - times[0]:.2f} s, longest gap "
              f"{gaps.max() * 1e3:.0f} ms")
        assert len(sts) >= 10 and gaps.max() < 1.0  # the heartbeat went on (TCG: 100 ms nominal)
        assert all(st["State"] == STATE_FAULT and st["LaserOn"] == 0 and st["FaultBits"] & FAULT_CAMERA_ERROR
                   for _, st in sts), sts[-3:]
        n_gone = ring.seqs()[-1]
        time.sleep(0.5)
        assert ring.seqs()[-1] == n_gone  # no frame sets without a camera
    finally:
        rig.camera.set_absent(False)
    t1 = time.time()
    wait_status(rig, lambda st: st["State"] == STATE_RUNNING and st["LaserOn"] == 1
                and not st["FaultBits"] & FAULT_CAMERA_ERROR, 15, since=t1)
    rig.gpio.wait_value(1, 5, after_ns=time.monotonic_ns() - 10**9)
    wait_frames(ring, 1, 10, lambda m: m is not None and m.seq > n_gone + 5 and m.flags & FLAG_LASER_ON)
    log = rig.daemon_log()
    assert log.count("RIG: start gatedd") == starts, "gatedd was restarted"
    assert "camera: lost (control line closed)" in log and "camera: back after" in log
