"""CanTSyn master of the vehicle simulator: frame layout, CRC, offset/drift and overflow seconds."""

from __future__ import annotations

import pytest
from gatedepth.can import cantsyn, dbc


def test_sync_and_fup_layout_match_the_dbc():
    sync = cantsyn.build_sync(0x6553F105, seq=9, domain=2, user_byte0=0x77)
    fup = cantsyn.build_fup(123_456_789, seq=9, domain=2, overflow_sec=1, sgw=1)
    msg = dbc.message("TimeSync")
    s = msg.decode(sync, decode_choices=False)
    f = msg.decode(fup, decode_choices=False)
    assert (s["Type"], s["TimeDomain"], s["SequenceCounter"], s["SyncUserByte0"], s["SyncTimeSec"]) == \
        (0x20, 2, 9, 0x77, 0x6553F105)
    assert (f["Type"], f["FupSgw"], f["FupOverflowSec"], f["FupTimeNsec"]) == (0x28, 1, 1, 123_456_789)
    assert sync[4:] == (0x6553F105).to_bytes(4, "big")  # seconds big-endian in bytes 4..7
    assert sync[2] == 0x29


def test_crc_covers_bytes_2_to_7_and_the_data_id():
    frame = bytearray(cantsyn.build_sync(100, seq=3))
    for i in range(2, 8):
        bad = bytearray(frame)
        bad[i] ^= 0x10
        assert cantsyn.frame_crc(bad, dbc.tsyn_data_ids("Sync")[3]) != frame[1]
    frame[0] = 0x99  # the type byte is not covered
    assert cantsyn.frame_crc(frame, dbc.tsyn_data_ids("Sync")[3]) == frame[1]


def test_incremental_crc_equals_one_shot():
    data = bytes(range(20))
    for split in range(len(data) + 1):
        first = cantsyn.crc8h2f(data[:split])
        assert cantsyn.crc8h2f(data[split:], start=first, first=False) == cantsyn.crc8h2f(data)


def test_master_offset_drift_and_counter():
    m = cantsyn.TimeMaster(offset_ns=10 * cantsyn.NSEC, drift_ppm=100.0)
    assert m.global_time(cantsyn.NSEC) == 11 * cantsyn.NSEC + 100_000
    seqs = [m.pair(i * cantsyn.NSEC)[0][2] & 0xF for i in range(18)]
    assert seqs == [i % 16 for i in range(18)]
    sync, fup = cantsyn.TimeMaster(offset_ns=(5 << 32) * cantsyn.NSEC // 2 + 7).pair(0)
    sec, ovs, ns = cantsyn.split_time((5 << 32) * cantsyn.NSEC // 2 + 7)
    assert (ovs, ns) == (2, 7) and fup[3] & 3 == 2 and int.from_bytes(sync[4:], "big") == sec


def test_time_beyond_the_cantsyn_range_is_refused():
    with pytest.raises(ValueError, match="2\\^34"):
        cantsyn.split_time((1 << 34) * cantsyn.NSEC)
