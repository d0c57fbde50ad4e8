"""The faster equivalent of a shipped INT8 graph, prepared where the onnx package is installed.

Two rewrites, each exact (:mod:`gatedepth.gated_input`, :mod:`gatedepth.graph_layout`):
- the input transform cut out, for libgdinput.so to do on the raw frames;
- the upsampling in NHWC.

Deriving them edits the graph, which needs the onnx package. The ECU's slot does not carry it
(74 MB with its test data). ``make dist`` therefore prepares the derived graphs on the build host
and ships them beside the model, in ``<model stem>.fast/``:
- ``graph.onnx``: the network to run;
- ``input_part.onnx``: the cut-out steps the tables are read from, with onnxruntime on the target;
- ``fast_graph.json``: the model's sha256, the rewrites, the quantisation scalars and each file's
  sha256.

Either way the decoder uses a faster graph only after checking it against the graph as shipped, on
the target, bit for bit (:class:`gatedepth.model_runtime.ModelDecoder`).

    python -m gatedepth.fast_graph MODEL.onnx OUT_DIR   # writes OUT_DIR/<stem>.fast/
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from gatedepth.card_file import sha256_of
from gatedepth.gated_input import GatedInputError, InputCut, cut_model
from gatedepth.graph_layout import LayoutError, upsampling_in_nhwc

FORMAT = "gatedepth-fast-graph/2"  # /2: the input cut in either form (gatedepth.gated_input)
INPUT_CUT = "input transform cut out"
NHWC = "upsampling in NHWC"
# InputCut's fields beside its part graph, in fast_graph.json, and their types
CUT_SCALARS = {"form": int, "sum_scale": float, "sum_zero": int, "ratio_scale": float, "ratio_zero": int,
               "eps": float, "out_scale": float, "out_zero": int}


class FastGraphError(RuntimeError):
    """No faster graph: none of the rewrites applies, or a prepared one is unusable (says why)."""


@dataclass(frozen=True)
class FastGraph:
    model_sha256: str
    graph: bytes  # input "gated_u8" (N, H, W, 4) uint8 where ``cut`` is set, else the model's own
    cut: InputCut | None
    done: tuple[str, ...]
    not_done: tuple[str, ...] = field(default=())


def derive(model_bytes: bytes, cut_input: bool = True) -> FastGraph:
    """Both rewrites where they apply (the input cut only with ``cut_input``); ImportError without
    the onnx package, FastGraphError where neither applies."""
    import onnx  # noqa: F401  (ImportError here, before any partial work)

    done, not_done = [], []
    cut, graph = None, model_bytes
    if cut_input:
        try:
            cut, graph = cut_model(model_bytes)
            done.append(INPUT_CUT)
        except GatedInputError as exc:
            not_done.append(str(exc))
    try:
        graph = upsampling_in_nhwc(graph)
        done.append(NHWC)
    except LayoutError as exc:
        not_done.append(str(exc))
    if not done:
        raise FastGraphError("; ".join(not_done))
    return FastGraph(sha256_of(model_bytes), graph, cut, tuple(done), tuple(not_done))


def folder_for(model_path: Path) -> Path:
    return Path(model_path).with_suffix(".fast")


def save(fg: FastGraph, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    files = {"graph.onnx": fg.graph}
    meta: dict = {"format": FORMAT, "model_sha256": fg.model_sha256, "done": list(fg.done), "input": None}
    if fg.cut is not None:
        files["input_part.onnx"] = fg.cut.part
        meta["input"] = {k: getattr(fg.cut, k) for k in CUT_SCALARS}
    for name, data in files.items():
        (folder / name).write_bytes(data)
    meta["files"] = {name: sha256_of(data) for name, data in files.items()}
    (folder / "fast_graph.json").write_text(json.dumps(meta, indent=1) + "\n")
    return folder


def load(folder: Path, model_sha256: str) -> FastGraph:
    """A prepared faster graph for the model with ``model_sha256``; FastGraphError if there is none,
    it was prepared for another model, or a file is not the one its json names."""
    meta_path = folder / "fast_graph.json"
    if not meta_path.exists():
        raise FastGraphError(f"no prepared faster graph ({meta_path} missing)")
    try:
        meta = json.loads(meta_path.read_text())
        if meta.get("format") != FORMAT:
            raise FastGraphError(f"{meta_path}: format {meta.get('format')!r}, expected {FORMAT}")
        if meta["model_sha256"] != model_sha256:
            raise FastGraphError(f"{meta_path}: prepared for model {meta['model_sha256'][:16]}, "
                                 f"this one is {model_sha256[:16]}")
        data = {}
        for name, digest in meta["files"].items():
            blob = (folder / name).read_bytes()
            if sha256_of(blob) != digest:
                raise FastGraphError(f"{folder / name}: sha256 differs from {meta_path.name}")
            data[name] = blob
        cut = None
        if meta["input"] is not None:
            q = meta["input"]
            cut = InputCut(part=data["input_part.onnx"],
                           **{k: cast(q[k]) for k, cast in CUT_SCALARS.items()})
        return FastGraph(model_sha256, data["graph.onnx"], cut, tuple(meta["done"]))
    except FastGraphError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FastGraphError(f"{folder}: not a usable prepared faster graph ({exc!r})") from exc


def prepare(model_path: Path, out_dir: Path) -> Path:
    """``out_dir/<stem>.fast/`` for the model (what ``make dist`` ships beside it)."""
    fg = derive(Path(model_path).read_bytes())
    return save(fg, out_dir / folder_for(Path(model_path)).name)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gatedepth.fast_graph", description=__doc__.split("\n\n")[0])
    p.add_argument("model", type=Path, help="the INT8 ONNX model")
    p.add_argument("out", type=Path, help="folder to write <stem>.fast/ into")
    args = p.parse_args(argv)
    try:
        folder = prepare(args.model, args.out)
    except (OSError, FastGraphError, ImportError) as exc:
        print(f"fast_graph: {args.model}: {exc}", file=sys.stderr)
        return 1
    print(f"fast_graph: {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
