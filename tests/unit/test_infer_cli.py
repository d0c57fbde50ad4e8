import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from gatedepth.cli import main
from gatedepth.dataset import Dataset
from real_frames import REAL_NIGHT as REAL
from real_frames import REAL_NIGHT_ID as REAL_ID


def test_real_frame_goes_through_lsq_with_depths_inside_3_to_150_m(tmp_path):
    assert main(["infer", str(REAL), "--ids", REAL_ID, "--method", "lsq", "--out", str(tmp_path)]) == 0
    with np.load(tmp_path / f"{REAL_ID}.npz") as z:
        depth = z["arr_0"]
    assert depth.dtype == np.float32 and depth.shape == (720, 1280)
    slices = Dataset(REAL).read_slices(REAL_ID).astype(int)
    lit = (slices.max(0) - slices.min(0)) >= 55
    assert lit.mean() > 0.05
    assert (depth[~lit] == 0).all()
    est = depth[lit & (depth > 0)]
    assert est.size > 0.9 * lit.sum()
    assert est.min() >= 3.0 and est.max() <= 150.0
    pic = cv2.imread(str(tmp_path / f"{REAL_ID}.png"))
    assert pic.shape == (720, 1280, 3)


def _copy_real(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    for i in range(3):
        (root / f"gated{i}_10bit").mkdir(parents=True)
        shutil.copy(REAL / f"gated{i}_10bit" / f"{REAL_ID}.png", root / f"gated{i}_10bit")
    return root


@pytest.mark.parametrize("damage,message", [
    ("missing", "gated1_10bit/{id}.png: missing"),
    ("8bit", "gated1_10bit/{id}.png: wrong bit depth"),
    ("size", "gated1_10bit/{id}.png: size 640x360 differs from the other slices' 1280x720"),
    ("junk", "gated1_10bit/{id}.png: unreadable"),
])
def test_bad_input_exits_non_zero_naming_the_file(tmp_path, capsys, damage, message):
    root = _copy_real(tmp_path)
    f = root / "gated1_10bit" / f"{REAL_ID}.png"
    if damage == "missing":
        f.unlink()
    elif damage == "8bit":
        cv2.imwrite(str(f), np.zeros((720, 1280), np.uint8))
    elif damage == "size":
        cv2.imwrite(str(f), np.zeros((360, 640), np.uint16))
    else:
        f.write_bytes(b"\x89PNG broken")
    rc = main(["infer", str(root), "--ids", REAL_ID, "--out", str(tmp_path / "out")])
    assert rc != 0
    assert message.format(id=REAL_ID) in capsys.readouterr().err


def test_empty_or_missing_split_is_an_error(tmp_path, capsys):
    (tmp_path / "gated0_10bit").mkdir()
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "test_night.txt").write_text("\n")
    assert main(["infer", str(tmp_path), "--split", "test_night", "--out", str(tmp_path / "o")]) != 0
    assert "test_night.txt: empty split" in capsys.readouterr().err
    assert main(["infer", str(tmp_path), "--split", "nothere", "--out", str(tmp_path / "o")]) != 0
    assert "nothere: split file missing" in capsys.readouterr().err


def test_model_method_without_a_model_is_a_clear_error(tmp_path, capsys):
    missing = tmp_path / "missing.onnx"
    rc = main(["infer", str(REAL), "--ids", REAL_ID, "--method", "model", "--model", str(missing),
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc != 0 and ("missing." in err or "model_runtime" in err)  # names the model (or its card)


def test_infer_uses_the_gate_settings_recorded_with_a_simulated_dataset(tmp_path):
    from gatedepth.dataset import DatasetWriter
    from gatedepth.gates import GateConfig, default_gates
    from gatedepth.measurement import default_sensor, render_exposures
    from gatedepth.profiles import profiles_for

    moved = GateConfig.from_ring_fields([[f[0] + 40, *f[1:]] for f in default_gates().as_ring_fields()], 3)
    depth = np.repeat(np.linspace(15, 50, 64)[None], 8, 0)
    ex = render_exposures(depth, np.full(depth.shape, 0.3), 0.0, profiles_for(moved), default_sensor(), None)
    DatasetWriter(tmp_path / "ds").write_sample("f", ex, depth.astype(np.float32), None)
    (tmp_path / "ds" / "simulation.json").write_text(json.dumps({"gates": moved.to_dict()}))
    assert main(["infer", str(tmp_path / "ds"), "--ids", "f", "--out", str(tmp_path / "o"), "--no-png"]) == 0
    with np.load(tmp_path / "o" / "f.npz") as z:
        est = z["arr_0"]
    assert np.median(np.abs(est - depth)) < 0.1


# The real command line, in a child process: exit status, stderr, and what is left on disk.

def _infer_cli(*args: str) -> subprocess.CompletedProcess:
    from gatedepth import PACKAGE_DIR

    path = os.pathsep.join(p for p in (str(PACKAGE_DIR.parent), os.environ.get("PYTHONPATH")) if p)
    return subprocess.run([sys.executable, "-m", "gatedepth", "infer", *args], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": path}, timeout=300)


def _tiny_dataset(root: Path, n: int = 3) -> list[str]:
    from gatedepth.dataset import DatasetWriter
    from gatedepth.measurement import default_sensor, render_exposures
    from gatedepth.profiles import load_default_profiles

    writer, ids = DatasetWriter(root), []
    for k in range(n):
        depth = np.repeat(np.linspace(10, 70, 40)[None], 16, 0) + k
        ex = render_exposures(depth, np.full(depth.shape, 0.3), 30.0, load_default_profiles(),
                              default_sensor(), np.random.default_rng(k))
        writer.write_sample(f"f{k}", ex, depth.astype(np.float32))
        ids.append(f"f{k}")
    writer.write_splits({"test_night": ids})
    return ids


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _no_staging_left(parent: Path) -> bool:
    return not [p for p in parent.iterdir() if ".infer-" in p.name]


def test_cli_out_naming_an_existing_file_is_a_one_line_error(tmp_path):
    _tiny_dataset(tmp_path / "ds")
    target = tmp_path / "afile"
    target.write_text("keep me\n")
    res = _infer_cli(str(tmp_path / "ds"), "--split", "test_night", "--out", str(target))
    assert res.returncode == 1
    assert "Traceback" not in res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip() and "infer lsq" not in line]
    assert lines == [f"gatedepth infer: error: --out {target}: exists and is not a folder"]
    assert target.read_text() == "keep me\n"


def test_cli_a_corrupt_frame_leaves_nothing_written(tmp_path):
    _tiny_dataset(tmp_path / "ds")
    (tmp_path / "ds" / "gated2_10bit" / "f1.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    out = tmp_path / "out"
    res = _infer_cli(str(tmp_path / "ds"), "--split", "test_night", "--out", str(out))
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "gated2_10bit/f1.png: unreadable image" in res.stderr  # f0 was decoded before f1 failed
    assert not out.exists() and _no_staging_left(tmp_path)


def test_cli_a_missing_id_in_the_split_fails_before_decoding(tmp_path):
    _tiny_dataset(tmp_path / "ds")
    (tmp_path / "ds" / "splits" / "test_night.txt").write_text("f0\nf1\nnothere\nf2\n")
    out = tmp_path / "out"
    res = _infer_cli(str(tmp_path / "ds"), "--split", "test_night", "--out", str(out))
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "gated0_10bit/nothere.png: missing (and 2 more file(s)); nothing written" in res.stderr
    assert "infer lsq" not in res.stderr  # no frame was decoded: the check comes first
    assert not out.exists() and _no_staging_left(tmp_path)


def test_cli_a_failed_run_leaves_the_previous_results_as_they_were(tmp_path):
    _tiny_dataset(tmp_path / "ds")
    out = tmp_path / "out"
    assert _infer_cli(str(tmp_path / "ds"), "--split", "test_night", "--out", str(out)).returncode == 0
    before = _snapshot(out)
    assert {"f0.npz", "f1.npz", "f2.npz", "f0.png", "meta.json"} <= set(before)
    _tiny_dataset(tmp_path / "ds2")  # f0 replaced by a frame 2 m farther: its output would change
    for d in ("gated0_10bit", "gated1_10bit", "gated2_10bit"):
        shutil.copy(tmp_path / "ds2" / d / "f2.png", tmp_path / "ds" / d / "f0.png")
    (tmp_path / "ds" / "gated1_10bit" / "f2.png").write_bytes(b"not a png")
    res = _infer_cli(str(tmp_path / "ds"), "--split", "test_night", "--method", "lsq", "--out", str(out))
    assert res.returncode == 1 and "gated1_10bit/f2.png: unreadable image" in res.stderr
    assert _snapshot(out) == before and _no_staging_left(tmp_path)


def test_cli_folders_made_for_out_are_removed_when_the_run_fails(tmp_path):
    _tiny_dataset(tmp_path / "ds")
    (tmp_path / "ds" / "gated0_10bit" / "f2.png").write_bytes(b"")
    out = tmp_path / "a" / "b" / "out"
    res = _infer_cli(str(tmp_path / "ds"), "--split", "test_night", "--out", str(out))
    assert res.returncode == 1 and "gated0_10bit/f2.png: unreadable image" in res.stderr
    assert not (tmp_path / "a").exists()


def test_cli_fused_writes_confidence_beside_the_depth_and_eval_ignores_it(tmp_path):
    from gatedepth.dataset import DatasetWriter
    from gatedepth.gates import default_gates
    from gatedepth_sim import Drive, render_frame_set

    scene = Drive(seed=4, night=True, size=(320, 180)).scene_at(0.5)
    frames = render_frame_set(scene, default_gates(), np.random.default_rng(0))
    DatasetWriter(tmp_path / "ds").write_sample("s", frames, scene.depth)
    DatasetWriter(tmp_path / "ds").write_splits({"test_night": ["s"]})
    out = tmp_path / "out"
    res = _infer_cli(str(tmp_path / "ds"), "--ids", "s", "--method", "fused", "--out", str(out))
    assert res.returncode == 0, res.stderr
    with np.load(out / "s.npz") as z:
        assert set(z.keys()) == {"arr_0", "confidence", "sigma_m"}
        depth, conf, sigma = z["arr_0"], z["confidence"], z["sigma_m"]
    assert depth.shape == conf.shape == sigma.shape == (180, 320)
    assert (depth > 0).all() and (conf >= 0).all() and (conf <= 1).all() and (sigma > 0).all()
    pic = cv2.imread(str(out / "s_confidence.png"), cv2.IMREAD_UNCHANGED)
    assert pic.dtype == np.uint8 and pic.shape == (180, 320)
    np.testing.assert_array_equal(pic, np.rint(conf * 255).astype(np.uint8))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["method"] == "fused" and "confidence" in meta["npz_keys"]
    assert main(["eval", str(tmp_path / "ds"), "--pred", str(out), "--ids", "s", "--json"]) == 0


def test_a_full_disk_midway_is_a_clear_error_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    import errno

    from gatedepth.commands import infer

    _tiny_dataset(tmp_path / "ds")
    real_save, calls = infer.save_depth, []

    def save_then_fail(path, depth, **extra):
        calls.append(path.name)
        if len(calls) == 2:  # the second frame's file: the disk is full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real_save(path, depth, **extra)

    monkeypatch.setattr(infer, "save_depth", save_then_fail)
    out = tmp_path / "out"
    assert main(["infer", str(tmp_path / "ds"), "--split", "test_night", "--out", str(out)]) == 1
    assert f"--out {out}: cannot write the results (No space left on device)" in capsys.readouterr().err
    assert calls == ["f0.npz", "f1.npz"] and not out.exists() and _no_staging_left(tmp_path)


def test_model_writes_its_confidence_beside_the_depth(tmp_path):
    pytest.importorskip("onnxruntime")
    assert main(["infer", str(REAL), "--ids", REAL_ID, "--method", "model", "--out", str(tmp_path)]) == 0
    with np.load(tmp_path / f"{REAL_ID}.npz") as z:
        depth, conf = z["arr_0"], z["confidence"]
    assert conf.dtype == np.float32 and conf.shape == depth.shape and (depth > 0).all()
    assert 0 <= conf.min() < conf.max() <= 1
    pic = cv2.imread(str(tmp_path / f"{REAL_ID}_confidence.png"), cv2.IMREAD_UNCHANGED)
    assert pic.shape == depth.shape and pic.dtype == np.uint8
    np.testing.assert_array_equal(pic, np.rint(conf * 255).astype(np.uint8))
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert "confidence" in meta["npz_keys"] and meta["confidence"].startswith("depth_confidence.json")


def test_min_confidence_answers_fewer_pixels_and_fewer_wrong_ones(tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    from gatedepth.metrics import REAL_BORDER_PX, REAL_CLIP, compute_metrics, evaluation_mask
    from real_frames import REAL_DAY, REAL_DAY_ID

    outs = {}
    for name, extra in (("all", []), ("sure", ["--min-confidence", "0.5"])):
        assert main(["infer", str(REAL_DAY), "--ids", REAL_DAY_ID, "--method", "model", *extra,
                     "--out", str(tmp_path / name), "--no-png"]) == 0
        with np.load(tmp_path / name / f"{REAL_DAY_ID}.npz") as z:
            outs[name] = (z["arr_0"], z["confidence"])
    (full, conf), (sure, conf_sure) = outs["all"], outs["sure"]
    np.testing.assert_array_equal(conf, conf_sure)
    np.testing.assert_array_equal(sure, np.where(conf >= 0.5, full, 0))
    assert json.loads((tmp_path / "sure" / "meta.json").read_text())["min_confidence"] == 0.5
    gt = Dataset(REAL_DAY).read_lidar(REAL_DAY_ID)
    mask = evaluation_mask(gt.shape, REAL_BORDER_PX)
    m_all, m_sure = (compute_metrics(d, gt, mask, REAL_CLIP) for d in (full, sure))
    assert m_all["completeness"] == 100 and 10 < m_sure["completeness"] < 90
    assert m_sure["delta1"] > m_all["delta1"] + 3  # measured: 94.7 against 86.3 %
    for bad, why in ((["--method", "lsq", "--min-confidence", "0.5"], "gives no confidence here"),
                     (["--method", "model", "--refine", "off", "--min-confidence", "0.5"],
                      "another depth refinement"),
                     (["--method", "model", "--min-confidence", "1.5"], "must be within 0..1"),
                     (["--method", "model", "--min-confidence", "nan"], "must be within 0..1")):
        assert main(["infer", str(REAL_DAY), "--ids", REAL_DAY_ID, *bad, "--out", str(tmp_path / "bad")]) != 0
        assert why in capsys.readouterr().err
        assert not (tmp_path / "bad").exists()


def test_refine_off_gives_the_network_depth_and_is_refused_where_nothing_refines(tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    outs = {}
    for mode in ("on", "off"):
        out = tmp_path / mode
        assert main(["infer", str(REAL), "--ids", REAL_ID, "--method", "model", "--refine", mode,
                     "--out", str(out), "--no-png"]) == 0
        with np.load(out / f"{REAL_ID}.npz") as z:
            outs[mode] = z["arr_0"]
            outs[mode + "_keys"] = set(z.files)
        meta = json.loads((out / "meta.json").read_text())
        outs[mode + "_meta"], outs[mode + "_conf"] = meta["refine"], meta["confidence"]
    assert outs["off_meta"] == "not used" and "guided median" in outs["on_meta"]
    # the confidence table was counted with the refinement on: without it there is none
    assert outs["on_keys"] == {"arr_0", "confidence"} and outs["off_keys"] == {"arr_0"}
    assert "another depth refinement" in outs["off_conf"]
    changed = (outs["on"] != outs["off"]).mean()
    assert 0.01 < changed < 0.5  # the refinement moved edges, not the whole frame
    assert main(["infer", str(REAL), "--ids", REAL_ID, "--method", "lsq", "--refine", "off",
                 "--out", str(tmp_path / "lsq")]) != 0
    assert "--refine off is only used with --method model" in capsys.readouterr().err
