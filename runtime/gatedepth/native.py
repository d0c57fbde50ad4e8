"""Where the runtime finds its C libraries (built beside gatedd by ``make firmware``, loaded with ctypes).

Each is looked up in its environment variable, then ``<root>/lib/<name>`` (an installed slot), then
``<root>/build/firmware/<machine>/<name>`` (a source tree). The variable set to ``python`` means
"no library": the runtime's own fallback (tests).
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

from gatedepth import REPO_ROOT


def library_candidates(name: str, env: str) -> list[Path]:
    explicit = os.environ.get(env)
    if explicit:
        return [] if explicit == "python" else [Path(explicit)]
    return [REPO_ROOT / "lib" / name, REPO_ROOT / "build" / "firmware" / platform.machine() / name]


def find_library(name: str, env: str) -> Path | None:
    return next((p for p in library_candidates(name, env) if p.is_file()), None)
