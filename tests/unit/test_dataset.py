import numpy as np
import pytest
from gatedepth.dataset import Dataset, DatasetError, DatasetWriter, read_simulation_meta


def _sample(rng, h=24, w=32):
    ex = rng.integers(0, 1024, (4, h, w)).astype(np.uint16)
    dense = rng.uniform(3, 150, (h, w)).astype(np.float32)
    lidar = np.where(rng.random((h, w)) < 0.05, dense, 0).astype(np.float32)
    return ex, dense, lidar


def test_writer_reader_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    w = DatasetWriter(tmp_path)
    ex, dense, lidar = _sample(rng)
    w.write_sample("s0001", ex, dense, lidar)
    w.write_sample("s0002", ex[:3], None, None)
    w.write_splits({"test_night": ["s0001", "s0002"], "train_day": []})
    ds = Dataset(tmp_path)
    assert np.array_equal(ds.read_slices("s0001"), ex[:3])
    assert np.array_equal(ds.read_ambient("s0001"), ex[3])
    assert np.array_equal(ds.read_dense("s0001"), dense)
    assert np.array_equal(ds.read_lidar("s0001"), lidar)
    assert ds.read_ambient("s0002") is None and ds.read_dense("s0002") is None
    assert ds.read_split("test_night") == ["s0001", "s0002"]
    assert ds.read_split(tmp_path / "splits" / "test_night.txt") == ["s0001", "s0002"]
    assert ds.ids() == ["s0001", "s0002"]
    assert not list(tmp_path.rglob(".*tmp*"))  # no temporary files left behind
    with pytest.raises(DatasetError, match="train_day.txt: empty split"):
        ds.read_split("train_day")


def test_reader_errors_name_the_file(tmp_path):
    import cv2

    rng = np.random.default_rng(1)
    ex, dense, lidar = _sample(rng)
    DatasetWriter(tmp_path).write_sample("a", ex, dense, lidar)
    ds = Dataset(tmp_path)
    (tmp_path / "gated1_10bit" / "a.png").unlink()
    with pytest.raises(DatasetError, match=r"gated1_10bit/a.png: missing"):
        ds.read_slices("a")
    cv2.imwrite(str(tmp_path / "gated1_10bit" / "a.png"), (ex[1] // 4).astype(np.uint8))
    with pytest.raises(DatasetError, match=r"gated1_10bit/a.png: wrong bit depth"):
        ds.read_slices("a")
    cv2.imwrite(str(tmp_path / "gated1_10bit" / "a.png"), ex[1][:10])
    with pytest.raises(DatasetError,
                       match=r"gated1_10bit/a.png: size 32x10 differs from the other slices' 32x24"):
        ds.read_slices("a")
    (tmp_path / "gated1_10bit" / "a.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"gated1_10bit/a.png: unreadable"):
        ds.read_slices("a")
    cv2.imwrite(str(tmp_path / "gated1_10bit" / "a.png"), np.full((24, 32), 4000, np.uint16))
    with pytest.raises(DatasetError, match="10-bit"):
        ds.read_slices("a")
    (tmp_path / "depth_compressed" / "a.npz").write_bytes(b"junk")
    with pytest.raises(DatasetError, match=r"depth_compressed/a.npz: not a valid npz depth file"):
        ds.read_dense("a")
    with pytest.raises(DatasetError, match="nope: split file missing"):
        ds.read_split("nope")


def test_writer_rejects_values_that_are_not_10_bit(tmp_path):
    ex = np.full((4, 4, 4), 2000, np.uint16)
    with pytest.raises(ValueError, match="10-bit"):
        DatasetWriter(tmp_path).write_sample("x", ex, None, None)
    assert not (tmp_path / "gated0_10bit" / "x.png").exists()


def test_simulation_record_is_read_and_a_broken_one_is_named(tmp_path):
    assert read_simulation_meta(tmp_path) is None  # a real dataset records no simulator
    (tmp_path / "simulation.json").write_text('{"simulator": "0123456789abcdef", "seed": 1}')
    assert read_simulation_meta(tmp_path) == {"simulator": "0123456789abcdef", "seed": 1}
    (tmp_path / "simulation.json").write_text('{"simulator": "01234')
    with pytest.raises(DatasetError, match=r"simulation\.json: unreadable simulation record"):
        read_simulation_meta(tmp_path)
    (tmp_path / "simulation.json").write_text('["not", "an", "object"]')
    with pytest.raises(DatasetError, match="not a JSON object"):
        read_simulation_meta(tmp_path)
