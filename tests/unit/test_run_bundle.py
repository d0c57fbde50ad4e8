"""Training runs carried from the GPU machine (`models/gpu_train.sh`) back to where they are shipped."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "models"))

from gatedepth.dataset import SIMULATION_META  # noqa: E402
from gatedepth_sim.fingerprint import simulator_fingerprint  # noqa: E402
from gatedepth_train import run_bundle  # noqa: E402
from gatedepth_train.run_bundle import MANIFEST, BundleError, pack, unpack  # noqa: E402


def trained_work(root: Path, weights: dict[str, bytes], frames: int = 800) -> Path:
    """A work folder as make_model leaves it: the dataset's record and finished runs."""
    (root / "sim").mkdir(parents=True)
    meta = {"simulator": simulator_fingerprint(), "frames": frames, "seed": 1}
    (root / "sim" / SIMULATION_META).write_text(json.dumps(meta))
    for name, blob in weights.items():
        run = root / "runs" / name
        (run / "checkpoints").mkdir(parents=True)
        (run / "generator.pt").write_bytes(blob)
        (run / "results.json").write_text(json.dumps({"1": {"steps_done": 7}}))
        (run / "config.json").write_text("{}")
        (run / "checkpoints" / "last.pt").write_bytes(blob[:1000] * 3)
        (root / f"train_{name}.log").write_text(f"{name} trained\n")
    (root / "runs" / "unfinished").mkdir(parents=True)  # no generator.pt: not carried
    return root


def test_runs_come_back_in_parts_under_the_return_limits_and_unpack_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setattr(run_bundle, "PART_BYTES", 4096)
    weights = {"paper": bytes(range(256)) * 40, "realtime": b"rt" * 3000}
    src = trained_work(tmp_path / "gpu", weights)
    out = tmp_path / "out"
    m = pack(src, out, "gpu")
    assert m["variants"] == ["paper", "realtime"] and m["frames"] == 800
    parts = sorted(out.glob("runs.tar.*"))
    assert len(parts) == len(m["parts"]) > 1 and all(p.stat().st_size <= 4096 for p in parts)
    assert "runs/realtime/checkpoints/last.pt" in m["members"]  # resume checkpoints fit here

    work = tmp_path / "here"
    (work / "runs" / "paper_stage3").mkdir(parents=True)  # from an older paper run: set aside
    (work / "runs" / "paper_stage3" / "generator.pt").write_bytes(b"old")
    (work / "export").mkdir()
    (work / "export" / "paper_stage2_int8.onnx").write_bytes(b"built from the old run")
    (work / "sim").mkdir()
    (work / "sim" / SIMULATION_META).write_text(json.dumps({"simulator": simulator_fingerprint(),
                                                            "frames": 400, "seed": 1}))
    assert unpack(out, work)["schedule"] == "gpu"
    for name, blob in weights.items():
        assert (work / "runs" / name / "generator.pt").read_bytes() == blob
    assert not (work / "runs" / "unfinished").exists()
    assert (work / "runs_replaced" / "paper_stage3" / "generator.pt").read_bytes() == b"old"
    assert not (work / "runs" / "paper_stage3").exists() and not (work / "export").exists()
    assert not (work / "sim").exists()  # 400 frames, the runs saw 800: make_model renders those
    assert (work / "train_paper_gpu.log").read_text() == "paper trained\n"


def test_a_corrupt_or_missing_part_is_named_and_the_work_folder_is_left_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(run_bundle, "PART_BYTES", 4096)
    out = tmp_path / "out"
    pack(trained_work(tmp_path / "gpu", {"realtime": b"x" * 10000}), out, "gpu")
    work = tmp_path / "here"
    (work / "runs" / "realtime").mkdir(parents=True)
    (work / "runs" / "realtime" / "generator.pt").write_bytes(b"mine")
    part = out / "runs.tar.01"
    data = bytearray(part.read_bytes())
    data[10] ^= 1
    part.write_bytes(bytes(data))
    with pytest.raises(BundleError, match=r"runs\.tar\.01.*corrupt part"):
        unpack(out, work)
    part.unlink()
    with pytest.raises(BundleError, match=r"runs\.tar\.01: part missing"):
        unpack(out, work)
    (out / MANIFEST).write_text("{")
    with pytest.raises(BundleError, match="not JSON"):
        unpack(out, work)
    assert (work / "runs" / "realtime" / "generator.pt").read_bytes() == b"mine"
    assert not (work / "runs_replaced").exists()


def test_runs_trained_on_another_simulator_are_refused(tmp_path):
    out = tmp_path / "out"
    pack(trained_work(tmp_path / "gpu", {"realtime": b"w"}), out, "gpu")
    m = json.loads((out / MANIFEST).read_text())
    m["simulator"] = "0123456789abcdef"
    (out / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(BundleError, match="simulator 0123456789abcdef"):
        unpack(out, tmp_path / "here")
    assert not (tmp_path / "here").exists()


def test_nothing_to_pack_says_why(tmp_path):
    work = tmp_path / "gpu"
    with pytest.raises(BundleError, match="no simulation.json"):
        pack(work, tmp_path / "out", "gpu")
    trained_work(work, {})
    with pytest.raises(BundleError, match="no finished run"):
        pack(work, tmp_path / "out", "gpu")
    assert run_bundle.main(["unpack", str(tmp_path / "nothing"), "--work", str(work)]) == 2
