"""Where the runtime finds its C libraries (built beside gatedd by ``make firmware``, loaded with ctypes).

Each is looked up in its environment variable, then ``<root>/lib/<name>`` (an installed slot), then
``<root>/build/firmware/<machine>/<name>`` (a source tree). The variable set to ``python`` means
"no library": the runtime's own fallback (tests).
"""

from __future__ import annotations

import ctypes
import os
import platform
from collections.abc import Mapping
from pathlib import Path

from gatedepth import REPO_ROOT


def library_candidates(name: str, env: str) -> list[Path]:
    explicit = os.environ.get(env)
    if explicit:
        return [] if explicit == "python" else [Path(explicit)]
    return [REPO_ROOT / "lib" / name, REPO_ROOT / "build" / "firmware" / platform.machine() / name]


def find_library(name: str, env: str) -> Path | None:
    return next((p for p in library_candidates(name, env) if p.is_file()), None)


def load_checked(path: Path, name: str, signatures: Mapping[str, tuple[list, object]], size_symbol: str,
                 struct_name: str, mirror: type[ctypes.Structure],
                 error: type[Exception]) -> ctypes.CDLL:
    """``path`` (library ``name``) loaded with errno kept, each symbol given its (argtypes, restype).
    ``error`` if it cannot be loaded, lacks a symbol, or its ``size_symbol()`` (sizeof its
    ``struct_name``) differs from the ctypes ``mirror``'s: library and runtime from different versions."""
    try:
        lib = ctypes.CDLL(str(path), use_errno=True)
        for symbol, (argtypes, restype) in {size_symbol: ([], ctypes.c_size_t), **signatures}.items():
            fn = getattr(lib, symbol)
            fn.argtypes, fn.restype = argtypes, restype
    except (OSError, AttributeError) as exc:
        raise error(f"{path}: not a usable {name} ({exc})") from exc
    size = getattr(lib, size_symbol)()
    if size != ctypes.sizeof(mirror):
        raise error(f"{path}: {struct_name} is {size} bytes, the runtime's mirror "
                    f"{ctypes.sizeof(mirror)}: library and runtime are from different versions")
    return lib
