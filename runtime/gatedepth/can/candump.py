"""candump log format (`candump -l`): one frame a line, `(1700000000.123456) can0 123#DEADBEEF`."""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

_LINE = re.compile(r"^\((\d+)\.(\d{6})\)\s+(\S+)\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)\s*$")


@dataclass(frozen=True)
class LogFrame:
    timestamp_us: int  # microseconds since the epoch (integer: no float rounding in round trips)
    channel: str
    can_id: int
    data: bytes
    extended: bool = False

    @property
    def timestamp(self) -> float:
        return self.timestamp_us / 1e6


def format_line(f: LogFrame) -> str:
    ident = f"{f.can_id:08X}" if f.extended else f"{f.can_id:03X}"
    sec, us = divmod(f.timestamp_us, 1_000_000)
    return f"({sec}.{us:06d}) {f.channel} {ident}#{f.data.hex().upper()}"


def parse_line(line: str, where: str = "<line>") -> LogFrame:
    m = _LINE.match(line.strip())
    if not m:
        raise ValueError(f"{where}: not a candump log line: {line.strip()!r}")
    sec, us, channel, ident, data = m.groups()
    if len(data) % 2 or len(data) > 16:
        raise ValueError(f"{where}: data must be 0..8 whole bytes: {data!r}")
    return LogFrame(int(sec) * 1_000_000 + int(us), channel, int(ident, 16), bytes.fromhex(data),
                    extended=len(ident) == 8)


def read_log(path: Path) -> Iterator[LogFrame]:
    with path.open() as fh:
        for n, line in enumerate(fh, 1):
            if line.strip():
                yield parse_line(line, f"{path}:{n}")


def write_log(path: Path, frames: Iterable[LogFrame]) -> int:
    count = 0
    with path.open("w") as fh:
        for f in frames:
            fh.write(format_line(f) + "\n")
            count += 1
    return count
