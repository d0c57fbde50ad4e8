"""The guided weighted median of the network's depth (gatedepth.depth_refine): a worked edge, the C
library equal to the NumPy reference bit for bit on the real day frame, its bounds, its refusals, the
shipped card, and on the real day frame with lidar the runtime with it against without."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gatedepth import REPO_ROOT, c_header
from gatedepth.dataset import Dataset
from gatedepth.depth_refine import (
    DEPTH_REFINE,
    MAX_TAPS,
    MAX_THREADS,
    WEIGHT_ONE,
    DepthRefineError,
    DepthRefiner,
    RefineParams,
    find_library,
    load_params,
    refine_numpy,
)
from gatedepth.gates import default_gates
from gatedepth.metrics import REAL_BORDER_PX, REAL_CLIP, compute_metrics, evaluation_mask
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder, ModelIntegrityError
from real_frames import REAL_DAY, REAL_DAY_ID

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "models"))
from gatedepth_train.depth_refine import choose, key_of  # noqa: E402


@pytest.fixture(scope="module")
def library():
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    subprocess.run(["make", "--no-print-directory", "-s", "firmware"], cwd=REPO_ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    path = find_library()
    assert path is not None
    return path


@pytest.fixture(scope="module")
def real_day():
    """(slices, the shipped network's depth with the range prior, lidar) of the real day frame."""
    ds = Dataset(REAL_DAY)
    slices = ds.read_slices(REAL_DAY_ID)
    depth = ModelDecoder(REALTIME_MODEL, refine=None).decode(slices, None, default_gates())[0]
    return slices, depth, ds.read_lidar(REAL_DAY_ID)


def edge_frame() -> tuple[np.ndarray, np.ndarray]:
    """An object's outline: slices step from 100 to 500 DN between columns 5 and 6, the depth from
    10 to 20 m over two columns in between (13, 17 m), as a network draws it."""
    depth = np.tile(np.array([10] * 5 + [13, 17] + [20] * 5, np.float32), (3, 1))
    slices = np.zeros((3, 3, 12), np.uint16)
    slices[:, :, :6], slices[:, :, 6:] = 100, 500
    return depth, slices


def test_an_edge_the_network_blurred_is_moved_onto_the_slices_edge(library):
    depth, slices = edge_frame()
    p = RefineParams(radius=2, step=1, sigma_dn=20.0, flat_ratio=1.05)
    want = np.tile(np.array([10] * 6 + [20] * 6, np.float32), (3, 1))
    assert np.array_equal(refine_numpy(depth, slices, p), want)
    assert np.array_equal(DepthRefiner(p, lib_path=library).refine(depth, slices), want)
    # the same depth with slices that show no outline: the median of the whole window, a plain median
    flat_slices = np.full_like(slices, 300)
    out = refine_numpy(depth, flat_slices, p)
    assert out[1, 5] == 13.0 and out[1, 6] == 17.0  # what it cannot see in the slices it leaves as it was


def test_the_library_computes_the_numpy_reference_bit_for_bit_on_the_real_day_frame(library, real_day):
    slices, depth, _ = real_day
    shipped, _ = load_params()
    other = (RefineParams(4, 2, 8.0, 1.1),)
    wide = (RefineParams(3, 1, 15.0, 1.1),)  # 49 taps: the C's other median (a select, not a count)
    for passes, threads, rows in ((shipped, 2, slice(None)), (other, 3, slice(200, 420)),
                                  (wide, 2, slice(300, 340))):
        s, d = np.ascontiguousarray(slices[:, rows]), np.ascontiguousarray(depth[rows])
        c = DepthRefiner(passes, threads=threads, lib_path=library).refine(d, s)
        ref = d
        for p in passes:  # the passes in turn, each on the one before's depth
            ref = refine_numpy(ref, s, p)
        assert np.array_equal(c, ref)
        assert np.array_equal(DepthRefiner(passes, use_library=False).refine(d, s), ref)
        assert 0.01 < (c != d).mean() < 0.9  # it did refine, and it left smooth surfaces alone
    assert "libgdrefine.so" in DepthRefiner(shipped, lib_path=library).note
    assert "NumPy" in DepthRefiner(shipped, use_library=False).note


def test_every_answer_is_a_neighbours_depth_and_smooth_surfaces_keep_theirs():
    rng = np.random.default_rng(3)
    depth = rng.uniform(3.0, 80.0, (24, 31)).astype(np.float32)
    slices = rng.integers(80, 400, (3, 24, 31)).astype(np.uint16)
    p = RefineParams(2, 1, 30.0, 1.1)
    out = refine_numpy(depth, slices, p)
    pad = np.pad(depth, 2, mode="edge")
    for y, x in [(0, 0), (5, 7), (23, 30), (12, 15)]:
        window = pad[y:y + 5, x:x + 5]
        assert out[y, x] in window
    smooth = (10.0 + 0.01 * rng.random((24, 31))).astype(np.float32)  # within 1.1 everywhere
    assert np.array_equal(refine_numpy(smooth, slices, p), smooth)


def test_the_limits_are_the_c_headers():
    header = REPO_ROOT / "firmware" / "include" / "gatedepth" / "depth_refine.h"
    d = c_header.parse_header(header, "GD_REFINE_")
    assert (d["GD_REFINE_MAX_TAPS"], d["GD_REFINE_MAX_THREADS"]) == (MAX_TAPS, MAX_THREADS)
    assert d["GD_REFINE_WEIGHT_MAX"] >= WEIGHT_ONE


def test_the_weights_are_the_gaussian_of_the_slices_distance():
    p = RefineParams(8, 4, 20.0, 1.5)
    weights, shift = p.weight_table()
    assert weights[0] == WEIGHT_ONE and (np.diff(weights.astype(np.int64)) <= 0).all()
    for d2 in (0, 400, 800, 3200):
        assert weights[d2 >> shift] == pytest.approx(WEIGHT_ONE * np.exp(-d2 / 800.0), abs=WEIGHT_ONE * 0.03)
    assert len(weights) << shift > 800 * np.log(WEIGHT_ONE)  # the tail reaches where weights round to 0


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"radius": 8, "step": 3}, "divide"),
    ({"radius": 9, "step": 1}, "more than 289"),
    ({"sigma_dn": 0.0}, "sigma_dn"),
    ({"sigma_dn": float("nan")}, "sigma_dn"),
    ({"flat_ratio": 0.9}, "flat_ratio"),
])
def test_bad_parameters_are_named(kwargs, match):
    with pytest.raises(DepthRefineError, match=match):
        RefineParams(**kwargs)


def test_bad_input_is_named():
    depth, slices = edge_frame()
    p = RefineParams(2, 1, 20.0, 1.05)
    bad = depth.copy()
    bad[1, 3] = np.nan
    with pytest.raises(DepthRefineError, match="finite and positive"):
        refine_numpy(bad, slices, p)
    with pytest.raises(DepthRefineError, match=r"slices must be \(3, 3, 12\)"):
        DepthRefiner(p, use_library=False).refine(depth, slices[:2])
    with pytest.raises(DepthRefineError, match="depth must be"):
        refine_numpy(depth[0], slices, p)


def test_the_card_is_refused_when_corrupt_and_a_missing_one_means_no_refinement(tmp_path):
    with pytest.raises(DepthRefineError, match="missing"):
        load_params(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DepthRefineError, match="cannot read"):
        load_params(tmp_path / "bad.json")
    (tmp_path / "nokey.json").write_text(json.dumps({"passes": [{"radius": 8}]}))
    with pytest.raises(DepthRefineError, match="not a valid"):
        load_params(tmp_path / "nokey.json")
    (tmp_path / "nopass.json").write_text(json.dumps({"passes": []}))
    with pytest.raises(DepthRefineError, match="one or more"):
        load_params(tmp_path / "nopass.json")
    one = {"radius": 2, "step": 1, "sigma_dn": 20.0, "flat_ratio": 1.05}
    (tmp_path / "many.json").write_text(json.dumps({"passes": [one] * 5}))
    with pytest.raises(DepthRefineError, match="5 passes, at most 4"):
        load_params(tmp_path / "many.json")
    with pytest.raises(ModelIntegrityError, match="not a valid"):
        ModelDecoder(REALTIME_MODEL, refine=tmp_path / "nokey.json")
    missing = ModelDecoder(REALTIME_MODEL, refine=tmp_path / "none.json")
    assert missing.refiner is None and "missing" in missing.refine_note


def test_the_shipped_card_is_the_validation_splits_choice_for_the_default_model():
    passes, card = load_params(DEPTH_REFINE)
    def no_constants(name: str) -> None:
        raise AssertionError(f"{DEPTH_REFINE.name}: {name} is not JSON")

    json.loads(DEPTH_REFINE.read_text(), parse_constant=no_constants)  # strict JSON: other tools read it
    dec = ModelDecoder()
    assert dec.refiner is not None and dec.refiner.passes == passes
    assert card["model"] == REALTIME_MODEL.name and card["calibration_id"] == dec.card.calibration_id
    table = card["validation"]
    candidates = {k: tuple(RefineParams(**p) for p in v) for k, v in card["candidates"].items()}
    assert set(table) == {"none", *candidates}
    assert {len(v) for v in candidates.values()} == {1, 2}  # one pass alone, and a coarse one before it
    assert key_of(passes) in candidates and choose(table, candidates) == key_of(passes)


def test_ties_go_to_the_cheapest_candidate():
    one = RefineParams(8, 4, 20.0, 1.25)
    a, b, c = (one,), (RefineParams(8, 4, 20.0, 1.5),), (RefineParams(8, 4, 10.0, 1.25),)
    two = (RefineParams(16, 8, 20.0, 1.5), RefineParams(8, 4, 20.0, 1.5))
    params = {key_of(p): p for p in (a, b, c, two)}
    assert len(set(params)) == 4 and key_of(two) == "16/8 then 8/4 px, sigma 20 DN, flat 1.5"
    table = {key_of(a): {"delta1": 90.60}, key_of(b): {"delta1": 90.53}, key_of(c): {"delta1": 90.2},
             key_of(two): {"delta1": 90.62}}
    assert choose(table, params) == key_of(b)  # one pass and the largest flat ratio, within 0.1 point
    table[key_of(b)]["delta1"] = 90.4
    assert choose(table, params) == key_of(a)  # a second pass costs more than a smaller flat ratio
    table[key_of(c)]["delta1"] = 90.61
    assert choose(table, params) == key_of(c)  # as cheap as a: the better one
    table[key_of(two)]["delta1"] = 90.75
    assert choose(table, params) == key_of(two)  # worth its cost only beyond the tie


def test_on_the_real_day_frame_the_refined_depth_is_not_worse(real_day):
    slices, depth, gt = real_day
    mask = evaluation_mask(gt.shape, REAL_BORDER_PX)
    refined = ModelDecoder(REALTIME_MODEL).decode(slices, None, default_gates())[0]
    before = compute_metrics(depth, gt, mask, REAL_CLIP)
    after = compute_metrics(refined, gt, mask, REAL_CLIP)
    assert after["completeness"] == 100.0
    assert after["delta1"] > before["delta1"] and after["rmse"] <= before["rmse"] + 0.05
