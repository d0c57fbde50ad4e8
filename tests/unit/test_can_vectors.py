"""The Python CAN side against the golden vectors the C unit tests use (firmware/tests/vectors)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from gatedepth import REPO_ROOT
from gatedepth.can import cantsyn, dbc, secoc

VECTORS = REPO_ROOT / "firmware" / "tests" / "vectors" / "can_vectors.txt"
GENERATOR = REPO_ROOT / "firmware" / "tests" / "vectors" / "make_can_vectors.py"


def lines(kind: str) -> list[list[str]]:
    out = [ln.split() for ln in VECTORS.read_text().splitlines() if ln.split()[:1] == [kind]]
    assert out, f"no {kind} lines in {VECTORS}"
    return out


def test_vector_file_is_up_to_date():
    done = subprocess.run([sys.executable, str(GENERATOR), "--check", str(VECTORS)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_codec_vectors_encode_and_decode_with_the_dbc():
    db = dbc.load()
    names = set()
    for tok in lines("codec"):
        msg = db.get_message_by_name(tok[1])
        assert msg.frame_id == int(tok[2], 16)
        want = bytes.fromhex(tok[3])
        vals = {k: int(v) for k, v in (t.split("=") for t in tok[4:])}
        assert msg.encode(vals, scaling=False, strict=False) == want
        back = msg.decode(want, scaling=False, decode_choices=False)
        assert {k: int(v) for k, v in back.items()} == vals
        names.add(tok[1])
    assert names == {m.name for m in db.messages}


def test_rx_table_and_data_ids_come_from_the_dbc():
    for tok in lines("rx_msg"):
        assert dbc.message(tok[1]).frame_id == int(tok[2], 16)
        if tok[1] in dbc.SECURED:
            assert dbc.secoc_data_id(tok[1]) == int(tok[4])
    sync, fup = (ln for ln in lines("tsyn_ids"))
    assert [int(v, 16) for v in sync[2:]] == dbc.tsyn_data_ids("Sync")
    assert [int(v, 16) for v in fup[2:]] == dbc.tsyn_data_ids("Fup")
    assert dbc.tsyn_data_ids("Sync")[0] == 0x3A


def test_crc8h2f_vectors():
    for _, data, crc in lines("crc8h2f"):
        assert cantsyn.crc8h2f(bytes.fromhex(data)) == int(crc, 16)
    assert cantsyn.crc8h2f(b"123456789") == 0xDF  # CRC-8/AUTOSAR check value


def test_cmac_vectors_are_rfc4493():
    got = [(k, m, mac) for _, k, m, mac in lines("cmac")]
    assert len(got) == 4
    for k, m, mac in got:
        msg = b"" if m == "-" else bytes.fromhex(m)
        assert secoc.cmac(bytes.fromhex(k), msg) == bytes.fromhex(mac)


def test_secoc_sequence_replays_the_same_way():
    verifier = None
    results = []
    for _, key, name, data_id, frame, want, fv in lines("secoc"):
        verifier = verifier or secoc.Verifier(bytes.fromhex(key))
        assert dbc.secoc_data_id(name) == int(data_id)
        result, got_fv = verifier.verify(int(data_id), bytes.fromhex(frame))
        assert result.value == want
        if want == "ok":
            assert got_fv == int(fv)
        results.append(want)
    assert {"ok", "replay", "authentication"} <= set(results)


def test_tsyn_vectors_decode_to_the_expected_vehicle_time():
    for _, sync_hex, fup_hex, t_sync, t_fup, query, vehicle in lines("tsyn"):
        sync, fup = bytes.fromhex(sync_hex), bytes.fromhex(fup_hex)
        msg = dbc.message("TimeSync")
        s = msg.decode(sync, decode_choices=False)
        f = msg.decode(fup, decode_choices=False)
        assert s["Type"] == cantsyn.TYPE_SYNC and f["Type"] == cantsyn.TYPE_FUP
        seq = s["SequenceCounter"]
        assert sync[1] == cantsyn.frame_crc(sync, dbc.tsyn_data_ids("Sync")[seq])
        assert fup[1] == cantsyn.frame_crc(fup, dbc.tsyn_data_ids("Fup")[seq])
        sec = s["SyncTimeSec"] + (f["FupOverflowSec"] << 32)
        at_fup = sec * cantsyn.NSEC + f["FupTimeNsec"] + (int(t_fup) - int(t_sync))
        expect = at_fup + (int(query) - int(t_fup))
        assert expect == int(vehicle)


@pytest.mark.parametrize("kind", ["Sync", "Fup"])
def test_each_data_id_list_entry_secures_its_counter(kind: str):
    ids = dbc.tsyn_data_ids(kind)
    build = cantsyn.build_sync if kind == "Sync" else cantsyn.build_fup
    for seq in range(16):
        frame = build(12345, seq)
        assert frame[1] == cantsyn.frame_crc(frame, ids[seq])
        assert frame[1] != cantsyn.frame_crc(frame, ids[(seq + 1) % 16])
