"""candump log format: round trip, extended ids, empty frames, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest
from gatedepth.can.candump import LogFrame, format_line, parse_line, read_log, write_log


def test_round_trip_through_a_file(tmp_path: Path):
    frames = [LogFrame(1_700_000_000_123_456, "can0", 0x123, bytes.fromhex("DEADBEEF")),
              LogFrame(1_700_000_000_200_000, "slcan0", 0x80, bytes(range(8))),
              LogFrame(5, "vcan0", 0x1ABCDE0F, b"", extended=True)]
    path = tmp_path / "x.log"
    assert write_log(path, frames) == 3
    assert path.read_text().splitlines()[0] == "(1700000000.123456) can0 123#DEADBEEF"
    assert path.read_text().splitlines()[2] == "(0.000005) vcan0 1ABCDE0F#"
    assert list(read_log(path)) == frames


def test_parses_candump_l_output():
    f = parse_line("(1436509052.249713) vcan0 044#2A366C2BBA\n")
    assert (f.can_id, f.data, f.channel, f.timestamp_us) == (0x44, bytes.fromhex("2A366C2BBA"), "vcan0",
                                                             1436509052249713)
    assert format_line(f) == "(1436509052.249713) vcan0 044#2A366C2BBA"


@pytest.mark.parametrize("bad", ["can0 123#00", "(1.5) can0 123#00", "(1.000000) can0 12#00",
                                 "(1.000000) can0 123#0", "(1.000000) can0 123#" + "00" * 9])
def test_bad_lines_are_rejected_with_the_line(bad: str):
    with pytest.raises(ValueError, match="here:7"):
        parse_line(bad, "here:7")
