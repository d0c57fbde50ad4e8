"""The onnxruntime session options of every INT8 session the project runs, so that one model gives
the same depth on every CPU.

On x86 CPUs without VNNI (SSE4.1, AVX2, AVX-512 without VNNI) onnxruntime's u8s8 convolution and
matrix kernels add pairs of products in 16 bits with saturation (VPMADDUBSW); a weight outside
[-64, 63] against a large activation overflows and the layer's output is wrong. The session key
``session.x64quantprecision`` makes onnxruntime turn such weights into u8u8 work that is exact, as it
is on aarch64 (the ECU) and on VNNI CPUs, where the key changes nothing. On a 2-core AVX2 host the
shipped real-time model's depth differed from the ECU's by 0.43 m (median) without it, by nothing
with it.
"""

from __future__ import annotations

from pathlib import Path

import onnxruntime as ort

EXACT_INT8_KEY = "session.x64quantprecision"


def session_options(threads: int = 0, spin: bool = True, exact_int8: bool = True,
                    model: bytes | None = None) -> ort.SessionOptions:
    """All graph optimisations. ``threads``: intra-op threads (0 = onnxruntime's choice, all cores).
    ``spin``: let them busy-wait between runs. ``exact_int8=False``: onnxruntime's own default
    (benchmarks compare the two). ``model``: the serialised model the options are for; the exact
    key is left out where it would abort onnxruntime (:func:`exact_int8_is_safe`)."""
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    if not spin:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if exact_int8 and (model is None or exact_int8_is_safe(model)):
        opts.add_session_config_entry(EXACT_INT8_KEY, "1")
    return opts


def exact_int8_is_safe(model: bytes) -> bool:
    """Whether the exact-INT8 key may be set for this serialised model: onnxruntime 1.23 aborts the
    whole process (a C++ assertion, nothing to catch) when the key meets a MatMulInteger node
    without its optional zero-point inputs. Such a model runs without the key; the project's own
    models (QDQ convolutions) hold no MatMulInteger."""
    return b"MatMulInteger" not in model


def cpu_has_vnni() -> bool | None:
    """Whether this x86 CPU has an int8 dot product with 32-bit sums (VNNI; None: not x86 Linux)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    if "flags" not in flags:
        return None
    return "vnni" in flags
