"""Datasets in the Gated2Depth / Gated2Gated layout on disk:

    gated{0,1,2}_10bit/<id>.png          16-bit PNG holding 10-bit values (the gated slices)
    gated_passive_10bit/<id>.png         the ambient exposure (laser off), optional
    depth_compressed/<id>.npz            dense depth (simulated), key arr_0, float metres, 0 = none
    depth_hdl64_gated_compressed/<id>.npz  sparse lidar depth, key arr_0, 0 = no point
    confidence/<id>.npz                  the decoder's per-pixel confidence of depth_compressed,
                                         key arr_0, float 0..1 (recordings decoded by a model)
    splits/{train,val,test}_{day,night}.txt  one id per line
    simulation.json                      the simulator's record (fingerprint, seed, gates); simulated only

Writes go to a temporary name in the same folder and are renamed, so an interrupted writer never
leaves a half-written file under a real name. Reads fail with :class:`DatasetError` naming the file.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

SLICE_DIRS = ("gated0_10bit", "gated1_10bit", "gated2_10bit")
AMBIENT_DIR = "gated_passive_10bit"
DENSE_DIR = "depth_compressed"
LIDAR_DIR = "depth_hdl64_gated_compressed"
CONFIDENCE_DIR = "confidence"
SPLITS_DIR = "splits"
SIMULATION_META = "simulation.json"
SPLIT_NAMES = tuple(f"{s}_{t}" for s in ("train", "val", "test") for t in ("day", "night"))
MAX_VALUE = 1023


class DatasetError(ValueError):
    """A dataset file is missing, unreadable or malformed; the message names the file."""


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _png_bytes(image: np.ndarray, what: str) -> bytes:
    if image.dtype != np.uint16 or image.ndim != 2:
        raise ValueError(f"{what}: expected a uint16 (H, W) image, got {image.dtype} {image.shape}")
    if image.size and int(image.max()) > MAX_VALUE:
        raise ValueError(f"{what}: values above {MAX_VALUE} are not 10-bit")
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError(f"{what}: PNG encoding failed")
    return buf.tobytes()


def _npz_bytes(depth: np.ndarray) -> bytes:
    bio = io.BytesIO()
    np.savez_compressed(bio, arr_0=np.asarray(depth, dtype=np.float32))
    return bio.getvalue()


class DatasetWriter:
    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def write_sample(self, sample_id: str, exposures: np.ndarray, dense_depth: np.ndarray | None = None,
                     lidar_depth: np.ndarray | None = None, confidence: np.ndarray | None = None) -> None:
        """``exposures``: uint16 (4, H, W) slices 0..2 then ambient, or (3, H, W) without ambient;
        ``confidence``: the decoder's (H, W) confidence in 0..1 of ``dense_depth``."""
        if "/" in sample_id or not sample_id or sample_id.startswith("."):
            raise ValueError(f"bad sample id {sample_id!r}")
        if exposures.ndim != 3 or exposures.shape[0] not in (3, 4):
            raise ValueError(f"{sample_id}: exposures must be (3 or 4, H, W), got {exposures.shape}")
        # Encode everything first so that a bad array fails before anything is written.
        files = [(self.root / d / f"{sample_id}.png", _png_bytes(exposures[i], f"{sample_id} {d}"))
                 for i, d in enumerate(SLICE_DIRS)]
        if exposures.shape[0] == 4:
            files.append((self.root / AMBIENT_DIR / f"{sample_id}.png",
                          _png_bytes(exposures[3], f"{sample_id} {AMBIENT_DIR}")))
        if confidence is not None:
            if dense_depth is None:
                raise ValueError(f"{sample_id}: a confidence needs the depth it describes")
            c = np.asarray(confidence)
            if not (np.isfinite(c).all() and (c >= 0).all() and (c <= 1).all()):
                raise ValueError(f"{sample_id} {CONFIDENCE_DIR}: must be finite and within 0..1")
        for d, depth in ((DENSE_DIR, dense_depth), (LIDAR_DIR, lidar_depth), (CONFIDENCE_DIR, confidence)):
            if depth is not None:
                if depth.shape != exposures.shape[1:]:
                    raise ValueError(f"{sample_id} {d}: {depth.shape} != image {exposures.shape[1:]}")
                files.append((self.root / d / f"{sample_id}.npz", _npz_bytes(depth)))
        for path, data in files:
            _atomic_write(path, data)

    def write_splits(self, splits: dict[str, list[str]]) -> None:
        for name, ids in splits.items():
            stem = name[:-4] if name.endswith(".txt") else name
            _atomic_write(self.root / SPLITS_DIR / f"{stem}.txt", "".join(f"{i}\n" for i in ids).encode())


def read_png10(path: Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A 16-bit PNG of 10-bit values, checked; ``shape`` (H, W) if the size must match."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: unreadable image")
    if img.ndim != 2:
        raise DatasetError(f"{path}: expected a single-channel image, got shape {img.shape}")
    if img.dtype != np.uint16:
        raise DatasetError(f"{path}: wrong bit depth ({img.dtype}), expected 16-bit PNG of 10-bit values")
    if shape is not None and img.shape != tuple(shape):
        raise DatasetError(f"{path}: wrong size {img.shape[1]}x{img.shape[0]}, "
                           f"expected {shape[1]}x{shape[0]}")
    if img.size and int(img.max()) > MAX_VALUE:
        raise DatasetError(f"{path}: values up to {int(img.max())}, expected 10-bit (<= {MAX_VALUE})")
    return img


def _size_text(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}"


def _png_shape(path: Path) -> tuple[int, int] | None:
    """(H, W) from a PNG's IHDR chunk without decoding it; None when the file is not a PNG."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[20:24], "big"), int.from_bytes(head[16:20], "big")


def _not_npz(path: Path, why: str) -> DatasetError:
    return DatasetError(f"{path}: not a valid npz depth file ({why})")


def read_depth_npz(path: Path, shape: tuple[int, int] | None = None, prediction: bool = False) -> np.ndarray:
    """Depth in metres from ``arr_0`` of an ``.npz`` (numpy's zip of arrays), checked. Ground truth
    (the default): NaN and +-inf mean "no point" and become 0. A ``prediction`` keeps them, so that
    the evaluation counts them as wrong answers (:func:`gatedepth.metrics.compute_metrics`)
    instead of as pixels left unanswered."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: missing" if not path.exists() else f"{path}: not a file")
    if not zipfile.is_zipfile(path):  # np.load would try to unpickle it and say "pickled data"
        raise _not_npz(path, "not a zip archive of numpy arrays")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "arr_0" not in z:
                raise _not_npz(path, f"no array arr_0, it holds {sorted(z.keys()) or 'nothing'}")
            raw = z["arr_0"]
    except DatasetError:
        raise
    except ValueError as exc:  # object arrays refused without pickle, or a damaged .npy header
        why = "arr_0 holds Python objects" if "allow_pickle" in str(exc) else f"arr_0 unreadable: {exc}"
        raise _not_npz(path, why) from exc
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise _not_npz(path, f"damaged archive: {exc}") from exc
    if not isinstance(raw, np.ndarray):  # a zip member that is not in .npy format comes back as bytes
        raise _not_npz(path, "arr_0 is not a numpy array")
    if raw.dtype.kind not in "fiub":
        raise _not_npz(path, f"arr_0 is {raw.dtype}, expected real numbers in metres")
    depth = raw.astype(np.float32)
    if depth.ndim != 2 or (shape is not None and depth.shape != tuple(shape)):
        raise DatasetError(f"{path}: depth of shape {depth.shape}, expected {shape or '(H, W)'}")
    return depth if prediction else np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)


def read_confidence_npz(path: Path, shape: tuple[int, int]) -> np.ndarray | None:
    """The ``confidence`` array of a prediction's ``.npz`` (float32, 0..1), or None where it has
    none; DatasetError where it is not a (H, W) map of finite values within 0..1."""
    with np.load(path, allow_pickle=False) as z:
        if "confidence" not in z:
            return None
        try:
            raw = z["confidence"]
        except ValueError as exc:
            raise _not_npz(Path(path), f"confidence unreadable: {exc}") from exc
    if not isinstance(raw, np.ndarray) or raw.dtype.kind not in "fiub":
        raise _not_npz(Path(path), "confidence is not a numeric array")
    conf = raw.astype(np.float32)
    if conf.shape != tuple(shape):
        raise DatasetError(f"{path}: confidence of shape {conf.shape}, the depth has {tuple(shape)}")
    if not (np.isfinite(conf).all() and conf.min(initial=0.0) >= 0.0 and conf.max(initial=0.0) <= 1.0):
        raise DatasetError(f"{path}: confidence must be finite and within 0..1")
    return conf


class Dataset:
    def __init__(self, root: Path, shape: tuple[int, int] | None = None) -> None:
        """``shape`` (H, W): required image size; None = whatever slice 0 has."""
        self.root = Path(root)
        self.shape = shape
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: dataset folder missing")

    def ids(self) -> list[str]:
        return sorted(p.stem for p in (self.root / SLICE_DIRS[0]).glob("*.png"))

    def read_slices(self, sample_id: str) -> np.ndarray:
        paths = [self.root / d / f"{sample_id}.png" for d in SLICE_DIRS]
        images = [read_png10(p, self.shape) for p in paths]
        shapes = [img.shape for img in images]
        if len(set(shapes)) > 1:
            common, n = Counter(shapes).most_common(1)[0]
            if n > 1:  # two agree: name the odd one
                odd = next(i for i, s in enumerate(shapes) if s != common)
                raise DatasetError(f"{paths[odd]}: size {_size_text(shapes[odd])} differs from the other "
                                   f"slices' {_size_text(common)}")
            sizes = ", ".join(f"{d} {_size_text(s)}" for d, s in zip(SLICE_DIRS, shapes, strict=True))
            raise DatasetError(f"{self.root}: slices of {sample_id} differ in size: {sizes}")
        return np.stack(images)

    def read_ambient(self, sample_id: str) -> np.ndarray | None:
        """The ambient exposure, or None; its size must be the slices' size."""
        path = self.root / AMBIENT_DIR / f"{sample_id}.png"
        if not path.exists():
            return None
        image = read_png10(path, self.shape)
        slices = self.shape or _png_shape(self.root / SLICE_DIRS[0] / f"{sample_id}.png")
        if slices is not None and image.shape != tuple(slices):
            raise DatasetError(f"{path}: size {_size_text(image.shape)} differs from the slices' "
                               f"{_size_text(tuple(slices))}")
        return image

    def _depth(self, folder: str, sample_id: str) -> np.ndarray | None:
        path = self.root / folder / f"{sample_id}.npz"
        return read_depth_npz(path, self.shape) if path.exists() else None

    def read_dense(self, sample_id: str) -> np.ndarray | None:
        return self._depth(DENSE_DIR, sample_id)

    def read_lidar(self, sample_id: str) -> np.ndarray | None:
        return self._depth(LIDAR_DIR, sample_id)

    def read_confidence(self, sample_id: str) -> np.ndarray | None:
        """The decoder's confidence of the sample's dense depth (0..1), or None where none was stored."""
        path = self.root / CONFIDENCE_DIR / f"{sample_id}.npz"
        if not path.exists():
            return None
        conf = read_depth_npz(path, self.shape, prediction=True)
        if not (np.isfinite(conf).all() and conf.min(initial=0.0) >= 0.0 and conf.max(initial=0.0) <= 1.0):
            raise DatasetError(f"{path}: confidence must be finite and within 0..1")
        return conf

    def split_path(self, path_or_name: str | Path) -> Path:
        p = Path(path_or_name)
        if p.is_file():
            return p
        stem = p.name[:-4] if p.name.endswith(".txt") else p.name
        candidate = self.root / SPLITS_DIR / f"{stem}.txt"
        if candidate.is_file():
            return candidate
        raise DatasetError(f"{path_or_name}: split file missing (also looked for {candidate})")

    def read_split(self, path_or_name: str | Path) -> list[str]:
        path = self.split_path(path_or_name)
        try:
            ids = [line.strip() for line in path.read_text().splitlines()]
        except (OSError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{path}: unreadable split ({exc})") from exc
        ids = [i for i in ids if i and not i.startswith("#")]
        if not ids:
            raise DatasetError(f"{path}: empty split")
        return ids


def read_simulation_meta(root: Path) -> dict | None:
    """What the simulator recorded in the dataset folder ``root``; None where it recorded nothing
    (a real dataset, or no dataset yet)."""
    path = Path(root) / SIMULATION_META
    if not path.exists():
        return None
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable simulation record ({exc})") from exc
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: simulation record is not a JSON object")
    return meta


def split_label(path_or_name: str | Path) -> str:
    """Row label of a split in the paper's table: "day" / "night" when the name says so."""
    stem = Path(path_or_name).stem
    for word in ("night", "day"):
        if word in stem.split("_") or stem.endswith(word):
            return word
    return stem


def select_ids(ds: Dataset, splits: list[str] | None, ids: list[str] | None) -> list[tuple[str, list[str]]]:
    """(label, ids) groups from ``--split`` files/names or ``--ids``; default: the test splits present."""
    if ids:
        return [("all", list(ids))]
    if not splits:
        splits = [n for n in ("test_day", "test_night")
                  if (ds.root / SPLITS_DIR / f"{n}.txt").is_file()
                  and (ds.root / SPLITS_DIR / f"{n}.txt").read_text().strip()]
        if not splits:
            raise DatasetError(f"{ds.root / SPLITS_DIR}: no non-empty test_day/test_night split; "
                               "give --split or --ids")
    return [(split_label(s), ds.read_split(s)) for s in splits]
