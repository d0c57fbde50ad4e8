"""The decoder's faster equivalent of a shipped INT8 graph: the input transform in C (libgdinput.so,
gatedepth.gated_input) and the upsampling in NHWC (gatedepth.graph_layout). It must give the graph
as shipped's depth bit for bit, or not be used."""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from gatedepth import REPO_ROOT, fast_graph
from gatedepth.dataset import read_png10
from gatedepth.gated_input import (
    FLOAT_SUM,
    INPUT_NAME,
    GatedInputError,
    InputTables,
    NativeInput,
    cut_model,
    find_library,
    read_tables,
    whole_dn_sums,
)
from gatedepth.gates import default_gates
from gatedepth.graph_layout import LayoutError, upsampling_in_nhwc
from gatedepth.model_runtime import PAPER_MODEL, REALTIME_MODEL, ModelDecoder, normalise
from onnx import helper, numpy_helper
from real_frames import REAL_DAY, REAL_DAY_ID, REAL_NIGHT, REAL_NIGHT_ID


@pytest.fixture(scope="module", autouse=True)
def library() -> None:
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    subprocess.run(["make", "--no-print-directory", "-s", "firmware"], cwd=REPO_ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    assert find_library() is not None


def real_slices(root, frame_id: str) -> np.ndarray:  # noqa: ANN001
    return np.stack([read_png10(root / f"gated{k}_10bit" / f"{frame_id}.png") for k in range(3)])


def random_frame_set(shape: tuple[int, int], seed: int) -> np.ndarray:
    """(4, H, W) uint16 from black to saturated, smooth and noisy, as a camera gives them."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 1024, (4, 1, 1))
    noise = rng.normal(0, 1, (4, *shape)) * rng.integers(1, 400, (4, 1, 1))
    return np.clip(base + noise, 0, 1023).astype(np.uint16)


def shipped_depth(dec: ModelDecoder, slices: np.ndarray, ambient: np.ndarray | None) -> np.ndarray:
    return dec.run_network(dec.preprocess(slices, ambient))


@pytest.mark.parametrize("path", [REALTIME_MODEL, PAPER_MODEL], ids=lambda p: p.stem)
def test_the_faster_graph_gives_the_shipped_graphs_depth_bit_for_bit(path):
    dec = ModelDecoder(path, threads=1)
    assert dec.native_input is not None, dec.graph_note
    assert "input transform in" in dec.graph_note and "upsampling in NHWC" in dec.graph_note
    rows, cols = (slice(None), slice(None)) if path == REALTIME_MODEL else (slice(200, 568), slice(300, 940))
    day = real_slices(REAL_DAY, REAL_DAY_ID)[:, rows, cols]  # the dataset layout: no ambient exposure
    night = real_slices(REAL_NIGHT, REAL_NIGHT_ID)[:, rows, cols]
    sim = random_frame_set(day.shape[1:], seed=7)
    odd = random_frame_set((100, 150), seed=8)  # padded to the stride on both paths
    cases = ((day, None), (night, None), (sim[:3], sim[3]), (odd[:3], odd[3]), (odd[:3], None))
    for slices, ambient in cases:
        want = shipped_depth(dec, slices, ambient)
        got = dec.network_depth(slices, ambient)
        assert got.shape == want.shape and np.array_equal(got, want)


def test_without_the_library_the_upsampling_rewrite_still_runs_and_the_depth_is_the_same(monkeypatch):
    monkeypatch.setenv("GATEDEPTH_INPUT_LIB", "python")
    dec = ModelDecoder(REALTIME_MODEL, threads=1)
    assert dec.native_input is None and dec.fast_session is not None
    assert dec.graph_note.startswith("upsampling in NHWC") and "libgdinput.so not found" in dec.graph_note
    fs = random_frame_set((64, 128), seed=9)
    assert np.array_equal(dec.network_depth(fs[:3], fs[3]), shipped_depth(dec, fs[:3], fs[3]))


def test_a_faster_graph_that_differs_on_the_check_frames_is_not_used(monkeypatch):
    import gatedepth.model_runtime as mr

    def off_by_one_level(cut: object, opts: object = None) -> InputTables:
        tables = read_tables(cut, opts)  # type: ignore[arg-type]
        if tables.form == FLOAT_SUM:  # each threshold one level down: every level byte one up
            shifted = np.concatenate([[-np.inf], tables.level_from[2:], [np.inf]]).astype(np.float32)
            return dataclasses.replace(tables, level_from=shifted)
        return dataclasses.replace(tables, level_out=np.minimum(tables.level_out.astype(int) + 1, 255)
                                   .astype(np.uint8))

    monkeypatch.setattr(mr, "read_tables", off_by_one_level)
    dec = ModelDecoder(REALTIME_MODEL, threads=1)
    assert dec.native_input is None and dec.fast_session is None
    assert "differs from it on a check frame set" in dec.graph_note
    fs = random_frame_set((64, 128), seed=10)
    depth, _ = dec.decode(fs[:3], fs[3], default_gates())  # the graph as shipped decodes
    want = np.clip(shipped_depth(dec, fs[:3], fs[3])[0, 0], dec.card.min_depth_m, dec.card.max_depth_m)
    if dec.range_prior is not None:
        want = dec.range_prior.apply(want, fs[:3])
    if dec.refiner is not None:  # the runtime's steps after the network, as it runs them
        want = dec.refiner.refine(want, fs[:3])
    assert np.array_equal(depth, want)


def test_dark_levels_that_are_not_whole_numbers_take_the_general_path_and_agree():
    data = REALTIME_MODEL.read_bytes()
    cut, rest = cut_model(data)
    tables = read_tables(cut)
    full = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    cut = ort.InferenceSession(rest, providers=["CPUExecutionProvider"])
    dark = (87.5, 70.25, 86.75, 87.5)
    native = NativeInput(tables, dark, find_library())
    assert native._lookup is None  # whole numbers only would allow the table
    fs = random_frame_set((96, 160), seed=11)
    for ambient in (fs[3], None):
        want = full.run(None, {"slices": normalise(fs[:3], ambient, np.asarray(dark, np.float32))[None]})[0]
        got = cut.run(None, {INPUT_NAME: native(fs[:3], ambient)[None]})[0]
        assert np.array_equal(got, want)
    whole = NativeInput(tables, (87.0, 70.0, 87.0, 87.0), find_library())
    assert whole._lookup is not None


def test_each_shipped_model_is_cut_in_its_own_form_and_the_tables_are_checked_against_its_graph():
    """Both shipped networks keep their input transform in float32 up to one quantisation (graphs
    of the earlier quantiser quantise the sum on the way). Tables that do not give the graph's bytes
    are refused."""
    cut, _ = cut_model(REALTIME_MODEL.read_bytes())
    assert cut.form == FLOAT_SUM and 0 < cut.eps < 0.01 and 0 < cut.out_scale < 0.01
    assert cut_model(PAPER_MODEL.read_bytes())[0].form == FLOAT_SUM
    tables = read_tables(cut)
    assert tables.level_from[0] == -np.inf and np.all(tables.level_from[1:] >= tables.level_from[:-1])
    finite = tables.level_from[np.isfinite(tables.level_from)]
    assert finite.size > 200 and finite.min() < 1e-3  # dim pixels get levels of their own
    sums = whole_dn_sums()
    assert sums.size == 8216 and sums[0] == 0 and sums[-1] == 3.0
    with pytest.raises(GatedInputError, match=r"ratios are not slice / \(sum \+ eps\)"):
        read_tables(dataclasses.replace(cut, eps=cut.eps * 2))
    with pytest.raises(GatedInputError, match="unknown form 7"):
        read_tables(dataclasses.replace(cut, form=7))


def _with_initializer(data: bytes, name: str, value: np.ndarray) -> bytes:
    model = onnx.load_from_string(data)
    for t in model.graph.initializer:
        if t.name == name:
            t.CopyFrom(numpy_helper.from_array(value, name))
    return model.SerializeToString()


def test_a_graph_that_does_not_start_with_the_transform_is_not_split():
    data = REALTIME_MODEL.read_bytes()
    model = onnx.load_from_string(data)
    clip = next(n for n in model.graph.node if n.op_type == "Clip")
    with pytest.raises(GatedInputError, match=r"the first Clip is not max\(x, 0\)"):
        cut_model(_with_initializer(data, clip.input[1], np.array(0.1, np.float32)))
    tiny = helper.make_model(helper.make_graph(
        [helper.make_node("Identity", ["slices"], ["depth"])], "g",
        [helper.make_tensor_value_info("slices", onnx.TensorProto.FLOAT, [1, 3, 4, 4])],
        [helper.make_tensor_value_info("depth", onnx.TensorProto.FLOAT, [1, 3, 4, 4])]))
    with pytest.raises(GatedInputError, match="0 Clip nodes read 'slices'"):
        cut_model(tiny.SerializeToString())
    with pytest.raises(LayoutError, match="no DepthToSpace"):
        upsampling_in_nhwc(tiny.SerializeToString())


def test_bad_tables_and_frames_are_named():
    tables = read_tables(cut_model(REALTIME_MODEL.read_bytes())[0])
    bad = dataclasses.replace(tables, sum_scale=0.0, out_scale=0.0)  # not valid in either form
    with pytest.raises(GatedInputError, match="gd_gated_input_lookup_table: the tables are not valid"):
        NativeInput(bad, (87.0, 70.0, 87.0), find_library())  # whole dark levels: the lookup table
    broken = NativeInput(bad, (87.5, 70.0, 87.0), find_library())  # the general path
    fs = random_frame_set((8, 8), seed=12)
    with pytest.raises(GatedInputError, match="gd_gated_input: Invalid argument"):
        broken(fs[:3], fs[3])
    native = NativeInput(tables, (87.0, 70.0, 87.0), find_library())
    with pytest.raises(ValueError, match=r"slices must be \(3, H, W\)"):
        native(fs[:2], None)
    with pytest.raises(ValueError, match="ambient must be"):
        native(fs[:3], fs[3, :4])
    with pytest.raises(GatedInputError, match="dark_levels must hold 3 or 4 values"):
        NativeInput(tables, (87.0, 70.0), find_library())


def test_a_service_decodes_on_the_shipped_graph_until_the_faster_one_is_checked():
    notes: list[str] = []
    dec = ModelDecoder(REALTIME_MODEL, threads=1, fast_graph="background", on_fast_graph=notes.append)
    fs = random_frame_set((64, 128), seed=13)
    want = shipped_depth(dec, fs[:3], fs[3])
    assert np.array_equal(dec.network_depth(fs[:3], fs[3]), want)  # whichever graph runs now
    assert dec.fast_graph_settled.wait(60)
    assert notes == [dec.graph_note] and dec.fast_session is not None
    assert np.array_equal(dec.network_depth(fs[:3], fs[3]), want)
    off = ModelDecoder(REALTIME_MODEL, threads=1, fast_graph="off")
    assert off.fast_graph_settled.is_set() and off.fast_session is None and "off" in off.graph_note
    with pytest.raises(ValueError, match="fast_graph must be"):
        ModelDecoder(REALTIME_MODEL, fast_graph="later")


def test_a_deferred_faster_graph_is_built_only_once_started():
    """A service's first depth frame comes before the faster graph's build (serve starts it then)."""
    notes: list[str] = []
    dec = ModelDecoder(REALTIME_MODEL, threads=1, fast_graph="deferred", on_fast_graph=notes.append)
    fs = random_frame_set((64, 128), seed=14)
    want = shipped_depth(dec, fs[:3], fs[3])
    assert not dec.fast_graph_settled.wait(1.0) and dec.fast_session is None and notes == []
    assert "not built yet" in dec.graph_note
    dec.start_fast_graph()
    dec.start_fast_graph()  # once only
    assert dec.fast_graph_settled.wait(60)
    assert notes == [dec.graph_note] and dec.fast_session is not None
    assert np.array_equal(dec.network_depth(fs[:3], fs[3]), want)
    now = ModelDecoder(REALTIME_MODEL, threads=1, fast_graph="now")
    now.start_fast_graph()  # built at load: nothing to start
    assert now.fast_graph_settled.is_set() and now.fast_session is not None


def test_without_onnx_the_graph_prepared_beside_the_model_runs(tmp_path):
    """The ECU's slot has onnxruntime but not the onnx package: `make dist` prepares <stem>.fast/
    (python -m gatedepth.fast_graph) and the decoder reads its tables off it with onnxruntime."""
    model = tmp_path / REALTIME_MODEL.name
    shutil.copy(REALTIME_MODEL, model)
    shutil.copy(REALTIME_MODEL.with_suffix(".json"), model.with_suffix(".json"))
    assert fast_graph.main([str(model), str(tmp_path)]) == 0
    assert sorted(p.name for p in (tmp_path / "gated2depth_realtime_int8.fast").iterdir()) == [
        "fast_graph.json", "graph.onnx", "input_part.onnx"]
    code = (
        "import sys; sys.modules['onnx'] = None  # import onnx fails, as in the slot\n"
        "import numpy as np\n"
        "from pathlib import Path\n"
        "from gatedepth.model_runtime import ModelDecoder\n"
        f"dec = ModelDecoder(Path({str(model)!r}), threads=1)\n"
        "print(dec.graph_note)\n"
        "fs = np.random.default_rng(3).integers(0, 1024, (4, 64, 128)).astype(np.uint16)\n"
        "want = dec.run_network(dec.preprocess(fs[:3], fs[3]))\n"
        "print(np.array_equal(dec.network_depth(fs[:3], fs[3]), want))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    note, same = out.stdout.strip().splitlines()
    assert "input transform in" in note and "prepared in gated2depth_realtime_int8.fast/" in note, note
    assert same == "True"


def test_a_prepared_graph_that_is_not_the_models_is_refused(tmp_path, monkeypatch):
    model = tmp_path / REALTIME_MODEL.name
    shutil.copy(REALTIME_MODEL, model)
    shutil.copy(REALTIME_MODEL.with_suffix(".json"), model.with_suffix(".json"))

    def no_onnx(*_: object, **__: object) -> None:
        raise ImportError("No module named 'onnx'")

    monkeypatch.setattr(fast_graph, "derive", no_onnx)
    assert "no prepared faster graph" in ModelDecoder(model, threads=1).graph_note
    folder = fast_graph.save(fast_graph.FastGraph("0" * 64, b"", None, ("x",)), fast_graph.folder_for(model))
    assert "prepared for model 0000000000000000" in ModelDecoder(model, threads=1).graph_note
    monkeypatch.undo()
    fast_graph.prepare(model, tmp_path)
    monkeypatch.setattr(fast_graph, "derive", no_onnx)
    blob = bytearray((folder / "graph.onnx").read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (folder / "graph.onnx").write_bytes(bytes(blob))
    dec = ModelDecoder(model, threads=1)
    assert "graph.onnx: sha256 differs" in dec.graph_note and dec.fast_session is None
