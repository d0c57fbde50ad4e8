"""Training code paths on a tiny network and a tiny synthetic dataset (needs torch: `make test-models`).

CI never trains the shipped models; these tests check that one step of every stage runs, that the
losses do what the paper says, that the stage-3 re-rendering agrees with the measurement model, that
checkpoints resume, that DDP runs on CPU with gloo, and the export + INT8 round trip.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "models"))

from gatedepth.depth_refine import RefineParams  # noqa: E402
from gatedepth_train import layers  # noqa: E402
from gatedepth_train.datasets.synthetic import write_synthetic_dataset  # noqa: E402
from gatedepth_train.depth_refine import key_of  # noqa: E402
from gatedepth_train.networks import build_generator  # noqa: E402
from gatedepth_train.options import parse  # noqa: E402
from gatedepth_train.trainer import Trainer  # noqa: E402
from real_frames import REAL_DAY as REAL_LIDAR  # noqa: E402
from real_frames import REAL_NIGHT as REAL  # noqa: E402


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_dataset(tmp_path_factory.mktemp("syn"), frames=5, h=64, w=128, seed=3)


def tiny_opts(data: Path, run: Path, stages: str, steps: int = 1, arch: str = "paper") -> list[str]:
    return ["--data_path", str(data), "--real_path", str(REAL), "--run_dir", str(run), "--arch", arch,
            "--width", "4", "--stages", stages, "--steps1", str(steps), "--steps2", str(steps),
            "--steps3", str(steps), "--batch_size", "2", "--crop_h", "64", "--crop_w", "128",
            "--log_every", "1", "--ckpt_every", "1", "--val_frames", "1", "--threads", "1"]


def test_one_step_of_each_stage_logs_finite_losses_and_writes_the_run(tiny_data, tmp_path):
    run = tmp_path / "run"
    results = Trainer(parse(tiny_opts(tiny_data, run, "1,2,3"))).train()
    assert set(results) == {"1", "2", "3"}
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    steps = {r["stage"]: r for r in rows if "step" in r}
    assert {"loss_d", "l1", "tv", "gan_g"} <= set(steps[1])  # stage 1 trains D
    assert "loss_d" not in steps[2]  # stage 2: D frozen
    assert {"render", "loss_r"} <= set(steps[3])  # stage 3: re-rendering loss
    for r in steps.values():
        assert all(np.isfinite(v) for k, v in r.items() if isinstance(v, float))
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["calibration_id"] and cfg["stages"] == "1,2,3"
    assert (run / "generator.pt").exists() and (run / "checkpoints" / "last.pt").exists()


def test_stage2_leaves_the_discriminator_unchanged(tiny_data, tmp_path):
    tr = Trainer(parse(tiny_opts(tiny_data, tmp_path / "run", "2", steps=2)))
    before = {k: v.clone() for k, v in tr.disc.state_dict().items()}
    g_before = next(tr.model.gen.parameters()).detach().clone()
    tr.train()
    assert all(torch.equal(before[k], v) for k, v in tr.disc.state_dict().items())
    assert not torch.equal(g_before, next(tr.model.gen.parameters()))


def test_training_resumes_from_its_checkpoint(tiny_data, tmp_path):
    run = tmp_path / "run"
    Trainer(parse(tiny_opts(tiny_data, run, "1", steps=1))).train()
    tr = Trainer(parse(tiny_opts(tiny_data, run, "1,2", steps=1)))
    assert tr.stage_idx == 1  # stage 1 already done: continues with stage 2
    tr.train()
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in rows if "step" in r] == [1, 2]


def test_loader_workers_draw_their_own_crops_from_frames_decoded_before_the_fork(tiny_data, tmp_path):
    from gatedepth_train.datasets import GatedDataset
    from gatedepth_train.trainer import reseed_worker
    from torch.utils.data import DataLoader

    ds = GatedDataset(tiny_data, None, "dense", (87.0, 70.0, 87.0, 87.0), crop=(32, 32), augment=True,
                      cache_frames=True)
    ds.preload(threads=2)
    assert len(ds._cache) == len(ds)
    ds.load_raw = None  # the workers must read the preloaded frames, not decode again

    def crops(init: object) -> list[torch.Tensor]:
        dl = DataLoader(ds, batch_size=1, sampler=[0] * 4, num_workers=2, worker_init_fn=init,
                        multiprocessing_context="fork", generator=torch.Generator().manual_seed(0))
        return [b["x"] for b in dl]  # items alternate between the two workers

    same = crops(None)  # one forked numpy generator: both workers cut the same crop of frame 0
    assert torch.equal(same[0], same[1]) and torch.equal(same[2], same[3])
    own = crops(reseed_worker)
    assert not torch.equal(own[0], own[1]) and not torch.equal(own[2], own[3])
    # And a run with workers trains.
    run = tmp_path / "run"
    Trainer(parse([*tiny_opts(tiny_data, run, "1", steps=2), "--workers", "2"])).train()
    assert (run / "generator.pt").exists()


def test_cosine_decay_follows_the_larger_share_of_steps_or_time_and_ends_a_capped_stage_near_zero(
        tiny_data, tmp_path):
    from gatedepth_train.trainer import cosine_lr

    assert cosine_lr(2e-4, 0.0, 0.0) == pytest.approx(2e-4)
    assert cosine_lr(2e-4, 0.5, 0.1) == pytest.approx(1e-4)  # half the steps done
    assert cosine_lr(2e-4, 0.1, 0.5) == pytest.approx(1e-4)  # half the time budget used
    assert cosine_lr(2e-4, 0.2, 3.0) == 0.0  # past the budget: not negative
    run = tmp_path / "run"
    Trainer(parse([*tiny_opts(tiny_data, run, "2", steps=4), "--lr", "1e-3", "--lr_decay", "cosine"])).train()
    lrs = [json.loads(line)["lr"] for line in (run / "metrics.jsonl").read_text().splitlines()
           if '"lr"' in line]
    assert lrs == pytest.approx([1e-3 * 0.5 * (1 + np.cos(np.pi * k / 4)) for k in range(4)], rel=1e-3)


def test_laser_dimming_weakens_only_the_laser_return_by_one_smooth_field_for_all_slices():
    from gatedepth.model_runtime import normalise
    from gatedepth_train.datasets.gated_dataset import dim_laser

    dark = np.array([87.0, 70.0, 87.0, 87.0], dtype=np.float32)
    rng = np.random.default_rng(5)
    ambient = rng.integers(87, 400, (96, 160)).astype(np.uint16)
    laser = np.array([300.0, 200.0, 100.0], dtype=np.float32)[:, None, None]
    unlit = dark[:3, None, None] + (ambient.astype(np.float32) - dark[3])
    slices = (unlit + laser).astype(np.uint16)
    keep = (dim_laser(slices, ambient, dark, np.random.default_rng(7)) - unlit) / laser  # per slice
    assert np.allclose(keep[0], keep[1], atol=1e-4) and np.allclose(keep[0], keep[2], atol=1e-4)
    k = keep[0]
    assert k.min() >= -1e-5 and k.max() <= 1 + 1e-5
    assert 0.05 < np.mean(k < 0.01) < 0.6 and 0.05 < np.mean(k > 0.99) < 0.6  # dark and kept regions
    assert np.abs(np.diff(k, axis=1)).max() < 0.2  # smooth: regions, not pixel noise
    # What the network sees with the ambient subtracted is the laser return scaled by the field.
    x = normalise(dim_laser(slices, ambient, dark, np.random.default_rng(7)), ambient, dark)
    assert np.allclose(x, normalise(slices, ambient, dark) * k, atol=1e-4)


def test_unequal_ambient_gains_scale_each_slices_ambient_light_alone_and_keep_the_laser_return(tiny_data):
    from gatedepth.model_runtime import normalise
    from gatedepth_train.datasets.gated_dataset import AMBIENT_GAIN_RANGE, GatedDataset, unequal_ambient

    dark = np.array([87.0, 70.0, 87.0, 87.0], dtype=np.float32)
    rng = np.random.default_rng(5)
    ambient = rng.integers(87, 400, (48, 80)).astype(np.uint16)
    above_dark = ambient.astype(np.float32) - dark[3]
    laser = np.array([300.0, 200.0, 100.0], dtype=np.float32)[:, None, None]
    slices = (dark[:3, None, None] + above_dark + laser).astype(np.uint16)
    out = unequal_ambient(slices, ambient, dark, np.random.default_rng(7))
    lit = above_dark > 20  # where the gain is measurable
    gains = [np.median((out[i] - dark[i] - laser[i])[lit] / above_dark[lit]) for i in range(3)]
    lo, hi = AMBIENT_GAIN_RANGE
    assert all(lo <= g <= hi for g in gains) and len({round(float(g), 4) for g in gains}) == 3
    # One gain per slice, the same at every pixel: the laser return itself is untouched.
    for i, g in enumerate(gains):
        assert np.allclose(out[i], dark[i] + g * above_dark + laser[i], atol=1e-3)
    # With the ambient exposure subtracted the network sees the laser return plus (g - 1) ambient.
    x = normalise(out, ambient, dark)
    assert np.allclose(x * 1023.0, laser + (np.array(gains)[:, None, None] - 1) * above_dark, atol=1e-2)
    # Clipped at the 10-bit full scale.
    bright = unequal_ambient(np.full((3, 4, 4), 1023, np.uint16), np.full((4, 4), 1000, np.uint16), dark,
                             np.random.default_rng(1), gain_range=(1.04, 1.05))
    assert bright.max() == 1023.0

    # The dataset applies it only when asked: p 0 leaves a sample as normalise makes it, p 1 does not.
    def sample(p_gain: float, gain_range: tuple[float, float] = AMBIENT_GAIN_RANGE) -> torch.Tensor:
        ds = GatedDataset(tiny_data, None, "dense", tuple(dark), augment=True, seed=3, p_drop_ambient=0.0,
                          gain_jitter=0.0, p_ambient_gain=p_gain, ambient_gain_range=gain_range)
        return ds[0]["x"]

    raw, amb, _ = GatedDataset(tiny_data, None, "dense", tuple(dark)).load_raw(0)
    plain = torch.from_numpy(normalise(raw, amb, dark))
    as_made = [plain, plain.flip(-1)]  # the flip is drawn too
    assert any(torch.allclose(sample(0.0), v) for v in as_made)
    assert not any(torch.allclose(sample(1.0), v, atol=1e-3) for v in as_made)
    # The dataset draws from the range it is given: gains of exactly 1 change nothing.
    assert any(torch.allclose(sample(1.0, (1.0, 1.0)), v, atol=1e-5) for v in as_made)
    with pytest.raises(ValueError, match="ambient_gain_range"):
        GatedDataset(tiny_data, None, "dense", tuple(dark), ambient_gain_range=(1.05, 0.9))
    opts = parse(["--data_path", str(tiny_data), "--run_dir", str(tiny_data),
                  "--ambient_gain_range", "0.92", "1.02"])
    assert opts.ambient_gain_range == [0.92, 1.02]


def test_sparse_targets_are_averaged_per_bin_and_empty_bins_masked():
    target = torch.zeros(1, 1, 4, 4)
    mask = torch.zeros(1, 1, 4, 4, dtype=torch.bool)
    target[0, 0, 0, 0], target[0, 0, 1, 1] = 0.2, 0.4  # two samples in the top-left bin
    mask[0, 0, 0, 0] = mask[0, 0, 1, 1] = True
    binned, bmask = layers.bin_target(target, mask, 2)
    assert bmask[0, 0].tolist() == [[True, False], [False, False]]
    assert float(binned[0, 0, 0, 0]) == pytest.approx(0.3)
    # The loss ignores the empty bins whatever the prediction there.
    pred = torch.full((1, 1, 2, 2), 0.3)
    pred[0, 0, 1, 1] = 99.0
    assert float(layers.masked_l1(pred, binned, bmask)) == pytest.approx(0.0)


def test_tv_penalises_vertical_more_and_is_damped_at_image_edges():
    flat = torch.zeros(1, 3, 8, 8)
    d_v = torch.zeros(1, 1, 8, 8)
    d_v[..., 4:, :] = 1.0  # a horizontal depth edge: vertical gradient
    d_h = d_v.transpose(-1, -2)
    assert layers.gradient_weighted_tv(d_v, flat) > layers.gradient_weighted_tv(d_h, flat)
    edge = torch.zeros(1, 3, 8, 8)
    edge[..., 4:, :] = 0.5  # the slices show the same edge
    assert layers.gradient_weighted_tv(d_v, edge) < 0.1 * layers.gradient_weighted_tv(d_v, flat)


def test_rerendering_agrees_with_the_measurement_model():
    from gatedepth.gates import default_gates
    from gatedepth.measurement import default_sensor, expected_exposures
    from gatedepth.profiles import profiles_for
    from gatedepth_train.render import ProfileRenderer

    profiles, sensor = profiles_for(default_gates()), default_sensor()
    depth = np.linspace(4.0, 120.0, 64, dtype=np.float32).reshape(8, 8)
    albedo = np.full((8, 8), 0.3, np.float32)
    want = expected_exposures(depth, albedo, 0.0, profiles, sensor)[:3] / 1023.0
    r = ProfileRenderer(profiles)
    got = r(torch.from_numpy(depth / 150.0)[None, None], torch.full((1, 1, 8, 8), 0.3 * sensor.albedo_scale),
            torch.zeros(1, 1, 8, 8), saturation=1e9)[0].numpy()
    np.testing.assert_allclose(got, want, atol=2e-3 * want.max())


def test_stage3_loss_has_gradients_into_depth_and_the_aux_head(tiny_data, tmp_path):
    tr = Trainer(parse(tiny_opts(tiny_data, tmp_path / "run", "3")))
    batch = next(tr.batches(3)[1])
    out = tr.self_supervised(batch)
    out["loss_r"].backward()
    assert tr.model.aux.conv[0].weight.grad.abs().sum() > 0
    assert tr.model.gen.heads[0].weight.grad.abs().sum() > 0


def test_ddp_on_cpu_with_gloo_two_processes(tiny_data, tmp_path):
    run = tmp_path / "ddp"
    env = {**os.environ, "PYTHONPATH": str(REPO / "models"), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29517",
           "-m", "gatedepth_train.train", *tiny_opts(tiny_data, run, "1", steps=2),
           "--lr_decay", "cosine", "--max_minutes", "30"]  # the rate's time share comes from rank 0
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["world_size"] == 2
    lrs = [json.loads(line)["lr"] for line in (run / "metrics.jsonl").read_text().splitlines()
           if '"lr"' in line]
    assert len(lrs) == 2 and lrs[0] == pytest.approx(1e-4) and 0 < lrs[1] < 1e-4 / 2 + 1e-6
    assert (run / "generator.pt").exists()


@pytest.mark.parametrize("arch", ["paper", "realtime"])
def test_export_and_int8_round_trip_stays_close_to_fp32(tiny_data, tmp_path, arch):
    import onnx
    import onnxruntime as ort
    from gatedepth.dataset import Dataset
    from gatedepth.gated_input import FLOAT_SUM, cut_model, nodes_for
    from gatedepth_train.export import export_onnx
    from gatedepth_train.quantize import FrameReader, quantize_int8

    torch.manual_seed(0)
    gen = build_generator(arch, 4).eval()
    fp32 = export_onnx(gen, tmp_path / "m_fp32.onnx")
    model = onnx.load(str(fp32))
    ops = {n.op_type for n in model.graph.node}
    assert "ConvTranspose" not in ops and "DepthToSpace" in ops
    assert model.opset_import[0].version >= 17
    ids = Dataset(tiny_data).read_split("train_day")
    dark = (87.0, 70.0, 87.0, 87.0)
    reader = FrameReader(tiny_data, ids, dark, 16, crop=(64, 128))
    int8 = quantize_int8(fp32, tmp_path / "m_int8.onnx", reader)
    qmodel = onnx.load(str(int8))
    assert {"QuantizeLinear", "DequantizeLinear"} <= {n.op_type for n in qmodel.graph.node}
    # The input transform stays float32 up to one quantisation at the first conv's input (a
    # quantised sum would give every dim pixel the same level), and the runtime's C cut reads it so.
    producer = {o: n for n in qmodel.graph.node for o in n.output}
    first_conv = next(n for n in qmodel.graph.node if n.op_type == "Conv")
    q_in = producer[producer[first_conv.input[0]].input[0]]
    assert q_in.op_type == "QuantizeLinear" and producer[q_in.input[0]].op_type == "Concat"
    upstream = [n.op_type for n in nodes_for(qmodel.graph, [q_in.input[0]], set())]
    assert "Log" in upstream and "QuantizeLinear" not in upstream and "DequantizeLinear" not in upstream
    assert cut_model(int8.read_bytes())[0].form == FLOAT_SUM
    x = FrameReader(tiny_data, ids[-1:], dark, 16, crop=(64, 128)).get_next()["slices"]
    with torch.no_grad():
        want = np.clip(gen(torch.from_numpy(x))[0][0].numpy() * 150.0, 0, 150)
    got32 = ort.InferenceSession(str(fp32)).run(None, {"slices": x})[0]
    got8 = ort.InferenceSession(str(int8)).run(None, {"slices": x})[0]
    np.testing.assert_allclose(got32, want, atol=1e-3)
    spread = float(want.max() - want.min()) + 1e-6
    assert np.abs(got8 - got32).mean() < 0.05 * spread + 0.05


def test_a_graph_with_its_input_transform_quantised_is_cut_in_that_form_and_gives_its_depth(tiny_data,
                                                                                              tmp_path):
    """The earlier quantiser's form (the slice sum and ratios quantised on the way): no shipped graph
    has it any more, so a tiny generator is quantised that way here. The runtime's C input transform,
    with the tables read off that graph, must give the graph's depth bit for bit."""
    import shutil

    import onnxruntime as ort
    from gatedepth import REPO_ROOT
    from gatedepth.dataset import Dataset
    from gatedepth.gated_input import (
        INPUT_NAME,
        QUANTISED_SUM,
        NativeInput,
        cut_model,
        find_library,
        read_tables,
    )
    from gatedepth.model_runtime import normalise
    from gatedepth_train.export import export_onnx
    from gatedepth_train.quantize import FrameReader, quantize_int8
    from test_fast_graph import random_frame_set

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler for libgdinput.so")
    subprocess.run(["make", "--no-print-directory", "-s", "firmware"], cwd=REPO_ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    torch.manual_seed(0)
    fp32 = export_onnx(build_generator("realtime", 4).eval(), tmp_path / "m_fp32.onnx")
    dark = (87.0, 70.0, 87.0, 87.0)
    reader = FrameReader(tiny_data, Dataset(tiny_data).read_split("train_day"), dark, 16, crop=(64, 128))
    data = quantize_int8(fp32, tmp_path / "m_int8.onnx", reader, quantise_input=True).read_bytes()
    cut, rest = cut_model(data)
    assert cut.form == QUANTISED_SUM
    native = NativeInput(read_tables(cut), dark, find_library())
    full = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    part = ort.InferenceSession(rest, providers=["CPUExecutionProvider"])
    fs = random_frame_set((64, 128), seed=5)
    for ambient in (fs[3], None):
        want = full.run(None, {"slices": normalise(fs[:3], ambient, np.asarray(dark, np.float32))[None]})[0]
        got = part.run(None, {INPUT_NAME: native(fs[:3], ambient)[None]})[0]
        assert got.shape == want.shape and np.array_equal(got, want)


def test_make_model_rerenders_a_stale_dataset_and_trains_variants_side_by_side(tmp_path, monkeypatch):
    from gatedepth_sim.fingerprint import simulator_fingerprint
    from gatedepth_train import make_model

    work = tmp_path / "work"
    (work / "sim").mkdir(parents=True)
    (work / "sim" / "simulation.json").write_text(json.dumps({"simulator": "0123456789abcdef"}))
    stale_run = work / "runs" / "realtime"  # trained on the stale dataset: must not be shipped
    stale_run.mkdir(parents=True)
    (stale_run / "generator.pt").write_bytes(b"stale")
    calls: list[tuple[str, float]] = []
    threads: dict[str, str] = {}
    running, peak = [0], [0]

    def fake_sh(cmd: list[str], log: Path | None = None) -> None:
        import time

        if "simulate" in cmd:
            assert cmd[cmd.index("simulate") - 2:cmd.index("simulate")] == ["-m", "gatedepth_sim"]
            calls.append(("simulate", 0.0))
            out = Path(cmd[cmd.index("--out") + 1])
            out.mkdir(parents=True)
            (out / "simulation.json").write_text(json.dumps({"simulator": simulator_fingerprint()}))
            return
        running[0] += 1
        peak[0] = max(peak[0], running[0])
        time.sleep(0.2)
        run = Path(cmd[cmd.index("--run_dir") + 1])
        run.mkdir(parents=True, exist_ok=True)
        (run / "generator.pt").write_bytes(b"")
        calls.append((run.name, float(cmd[cmd.index("--max_minutes") + 1])))
        threads[run.name] = cmd[cmd.index("--threads") + 1]
        running[0] -= 1

    monkeypatch.setattr(make_model, "sh", fake_sh)
    monkeypatch.setattr(make_model.os, "cpu_count", lambda: 2)
    # The short schedule runs no stage 3 (its steps are 0); a schedule with stage-3 steps runs it.
    assert make_model.SCHEDULES["short"]["realtime"]["steps"][2] == 0
    paper = make_model.SCHEDULES["short"]["paper"]
    with_stage3 = {**paper, "steps": (*paper["steps"][:2], 120)}
    monkeypatch.setitem(make_model.SCHEDULES["short"], "paper", with_stage3)
    both = ["--work", str(work), "--steps", "train", "--variants", "paper,realtime"]
    assert make_model.main(both) == 0
    names = [c[0] for c in calls]
    assert names[0] == "simulate"  # the stale dataset was replaced before any training
    kept = list((work / "stale").glob("0123456789abcdef-*/runs/realtime/generator.pt"))
    assert len(kept) == 1 and kept[0].read_bytes() == b"stale"  # the stale run is kept aside
    assert "realtime" in names  # and the run trained on it was trained again
    assert sorted(names[1:]) == ["paper", "paper_stage3", "realtime"]
    assert names.index("paper") < names.index("paper_stage3")  # stage 3 starts from stages 1+2
    # The schedule's threads per variant: the U-Net's two and the real-time network's one do not
    # fit 2 cores together, so they train one after the other.
    assert threads == {"paper": "2", "paper_stage3": "2", "realtime": "1"}
    assert peak[0] == 1
    # A dataset from this simulator is kept; finished runs are skipped.
    calls.clear()
    assert make_model.main(both) == 0
    assert calls == []
    # A wall-clock cap from the command line replaces the schedule's for stages 1+2.
    (work / "runs" / "realtime" / "generator.pt").unlink()
    assert make_model.main([*both, "--minutes", "42"]) == 0
    assert calls == [("realtime", 42.0)]
    # One thread each: both at once on 2 cores.
    monkeypatch.setitem(make_model.SCHEDULES["short"], "paper", {**with_stage3, "threads": 1})
    for run in ("paper", "paper_stage3", "realtime"):
        (work / "runs" / run / "generator.pt").unlink()
    peak[0] = 0
    assert make_model.main(both) == 0
    assert peak[0] == 2 and threads["paper"] == "1"


def test_ship_writes_a_model_the_runtime_loads_with_a_card_that_states_its_metrics(tiny_data, tmp_path):
    import argparse

    from gatedepth.model_runtime import ModelDecoder
    from gatedepth_train.make_model import SCHEDULES
    from gatedepth_train.ship import rescore_shipped, ship

    work = tmp_path / "work"
    Trainer(parse(tiny_opts(tiny_data, work / "runs" / "realtime", "1,2", arch="realtime"))).train()
    opts = argparse.Namespace(schedule="short", sim_frames=5, sim_seed=3, real=REAL, real_lidar=REAL_LIDAR,
                              out=tmp_path / "out", docs=tmp_path / "docs", eval_frames=2)
    schedule = {"realtime": {**SCHEDULES["short"]["realtime"], "width": 4}}
    ship(work, tiny_data, ["realtime"], opts, schedule)
    model = tmp_path / "out" / "gated2depth_realtime_int8.onnx"
    card = json.loads(model.with_suffix(".json").read_text())
    dec = ModelDecoder(model)  # verifies the sha256 the card states
    assert dec.stride == 16 and card["stages"] == "1,2"  # no stage-3 run: stage 2 ships
    assert card["training"]["data"]["simulator_fingerprint"] == "unrecorded"  # synthetic data
    drive = card["metrics_hil_drive"]
    assert set(drive) == {"lsq", "realtime_stage2_int8"}  # the INT8 files that ship are scored
    # The range prior is built from the run's data (64x128 frames) and scored where it applies.
    prior = tmp_path / "out" / "range_prior.npz"
    assert card["range_prior"]["sha256"] == json.loads(prior.with_suffix(".json").read_text())["sha256"]
    sim_rows = card["metrics_sim_test"]["test_day"] if "test_day" in card["metrics_sim_test"] else next(
        iter(card["metrics_sim_test"].values()))
    assert "realtime_stage2_int8+range_prior" in sim_rows
    # the depth refinement is chosen again for the model that now ships
    refine = json.loads((tmp_path / "out" / "depth_refine.json").read_text())
    assert refine["model_sha256"] == card["sha256"] and refine["passes"][-1]["radius"] == 8
    assert set(refine["validation"]) >= {"none", key_of(tuple(RefineParams(**p) for p in refine["passes"]))}
    # and the confidence table is counted again, on that model with that refinement
    conf = json.loads((tmp_path / "out" / "depth_confidence.json").read_text())
    assert conf["model_sha256"] == card["sha256"] and conf["refine_passes"] == refine["passes"]
    assert sum(map(sum, conf["counts"])) == conf["validation"]["pixels"] > 0
    assert ModelDecoder(model, refine=tmp_path / "out" / "depth_refine.json",
                        confidence=tmp_path / "out" / "depth_confidence.json").confidence is not None
    assert 0 < drive["lsq"]["completeness"] < 100 and drive["realtime_stage2_int8"]["completeness"] == 100
    md = model.with_suffix(".md").read_text()
    assert "## HIL drive" in md and card["sha256"] in md
    assert (tmp_path / "docs" / "model_real_frame.png").exists()
    # The real frame with lidar is scored (paper protocol) for least squares and the shipped file.
    lidar = card["metrics_real_lidar"]
    assert {"lsq", "lsq_zero_ambient", "realtime_stage2_int8", "realtime_stage2_fp32"} <= set(lidar)
    # No ambient exposure in that layout: the fitted ambient offset beats taking it as zero.
    assert lidar["lsq"]["delta1"] > lidar["lsq_zero_ambient"]["delta1"]
    assert "least squares, ambient taken as zero" in md
    assert lidar["realtime_stage2_int8"]["completeness"] == 100 and 0 < lidar["lsq"]["completeness"] < 50
    assert "10-20 m" in lidar["lsq"]["bands"] and "unlit" in lidar["realtime_stage2_int8"]["bands"]
    assert "## Real frames with lidar" in md and "example_day" in md
    assert (tmp_path / "docs" / "model_real_lidar.png").exists()
    # No path of the machine the card was made on.
    assert not any(isinstance(v, str) and v.startswith("/") for v in card["training"]["config"].values())
    # Rescoring the shipped file replaces only the real-frame section and redraws its picture.
    (tmp_path / "docs" / "model_real_lidar.png").unlink()
    before = md[:md.index("## Real frames with lidar")]
    rescore_shipped(["realtime"], opts)
    rescored = json.loads(model.with_suffix(".json").read_text())
    assert {"lsq", "lsq_zero_ambient", "realtime_shipped_int8"} <= set(rescored["metrics_real_lidar"])
    assert rescored["metrics_real_lidar"]["realtime_shipped_int8"]["delta1"] == pytest.approx(
        lidar["realtime_stage2_int8"]["delta1"])  # the same file, scored again
    assert model.with_suffix(".md").read_text().startswith(before)
    assert (tmp_path / "docs" / "model_real_lidar.png").exists()
    # With a simulated dataset beside it (--work), least squares' rows in the card and its tables
    # follow the runtime's least squares; the network's own rows stay those of its training run.
    import shutil

    shutil.copytree(tiny_data, tmp_path / "work2" / "sim")
    (tmp_path / "work2" / "sim" / "simulation.json").write_text(json.dumps({"simulator": "test"}))
    stale = json.loads(model.with_suffix(".json").read_text())
    day = stale["metrics_sim_test"]["test_day"]
    day["lsq"] = {**day["lsq"], "rmse": 99.0}
    stale["metrics_hil_drive"]["lsq"] = {**stale["metrics_hil_drive"]["lsq"], "rmse": 98.0}
    model.with_suffix(".json").write_text(json.dumps(stale))
    rescore_shipped(["realtime"], argparse.Namespace(**{**vars(opts), "work": tmp_path / "work2"}))
    again = json.loads(model.with_suffix(".json").read_text())
    for split in ("test_day", "test_night"):
        now, then = again["metrics_sim_test"][split], card["metrics_sim_test"][split]
        assert now["lsq"] == pytest.approx(then["lsq"])
        assert now["realtime_stage2_int8"] == then["realtime_stage2_int8"]
    assert again["metrics_hil_drive"]["lsq"]["rmse"] == pytest.approx(drive["lsq"]["rmse"])
    md = model.with_suffix(".md").read_text()
    assert "| 99.00 |" not in md and "| 98.00 |" not in md
    assert f"| test_day | lsq | {card['metrics_sim_test']['test_day']['lsq']['rmse']:.2f} |" in md
    assert md.count("## Real frames with lidar") == 1 and md.count("## Metrics") == 1
    # A model file that is not the one its card describes is refused.
    model.write_bytes(model.read_bytes() + b"\0")
    with pytest.raises(SystemExit, match="does not match its model card"):
        rescore_shipped(["realtime"], opts)


def test_a_run_that_does_not_retrain_the_embedded_default_keeps_its_range_prior_and_scores_it_beside(
        tmp_path, monkeypatch):
    import shutil

    from gatedepth.range_prior import RangePrior
    from gatedepth_train import ship

    out, data = tmp_path / "out", tmp_path / "sim"
    out.mkdir()
    data.mkdir()
    shipped = REPO / "models" / "quantized"
    for name in ("gated2depth_realtime_int8.onnx", "gated2depth_realtime_int8.json",
                 "range_prior.npz", "range_prior.json"):
        shutil.copy(shipped / name, out / name)
    prior_card = json.loads((out / "range_prior.json").read_text())
    same, dark = prior_card["data"]["simulator"], (87.0, 70.0, 87.0, 87.0)
    others = ship.shipped_models(out, ["realtime", "paper"])  # no paper model in out/
    assert others == {"realtime_shipped_int8": out / "gated2depth_realtime_int8.onnx"}
    built = []
    monkeypatch.setattr("gatedepth_train.range_prior.build", lambda *a, **k: built.append(a[2]) or "rebuilt")
    nets = {"paper_stage2_int8": tmp_path / "paper.onnx", **others}
    # The paper network alone is retrained on the prior's dataset: the shipped prior stays.
    kept = ship.range_prior_for(data, same, nets, dark, "cal", out)
    assert isinstance(kept, RangePrior) and kept.card["sha256"] == prior_card["sha256"] and not built
    # Another dataset: a new prior, its quantile chosen by the shipped embedded default, not the paper net.
    assert ship.range_prior_for(data, "0123456789abcdef", nets, dark, "cal", out) == "rebuilt"
    assert built == ["realtime_shipped_int8"]
    # A run that retrains the embedded default chooses with its own network.
    built.clear()
    retrained = {**nets, "realtime_stage2_int8": out / "gated2depth_realtime_int8.onnx"}
    ship.range_prior_for(data, same, retrained, dark, "cal", out)
    assert built == ["realtime_stage2_int8"]
    # A shipped model that is not its card's file is refused, not scored.
    model = out / "gated2depth_realtime_int8.onnx"
    model.write_bytes(b"\0" + model.read_bytes())
    with pytest.raises(SystemExit, match="does not match its model card"):
        ship.shipped_models(out, ["realtime"])
