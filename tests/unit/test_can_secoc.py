"""SecOC in Python: RFC 4493 CMAC, freshness reconstruction, replay rejection, key file rules."""

from __future__ import annotations

from pathlib import Path

import pytest
from gatedepth.can import secoc

KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
M64 = bytes.fromhex("6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
                    "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710")


@pytest.mark.parametrize(("length", "mac"), [
    (0, "bb1d6929e95937287fa37d129b756746"),
    (16, "070a16b46b4d4144f79bdd9dd04a287c"),
    (40, "dfa66747de9ae63030ca32611497c827"),
    (64, "51f0bebf7e3b9d92fc49741779363cfe"),
])
def test_rfc4493_examples(length: int, mac: str):
    assert secoc.cmac(KEY, M64[:length]).hex() == mac


def test_reconstruct_follows_autosar_rule():
    assert secoc.reconstruct(0, 1) == 1
    assert secoc.reconstruct(0x1FF, 0x00) == 0x200
    assert secoc.reconstruct(0x150, 0x50) == 0x250
    assert secoc.reconstruct(0x150, 0x51) == 0x151


def test_frame_layout_and_replay():
    frame = secoc.sign(KEY, 0x1200, b"\x01\x02\x03\x04", 0x1FF)
    assert frame[:4] == b"\x01\x02\x03\x04" and frame[4] == 0xFF and len(frame) == 8
    assert frame[5:] == secoc.cmac(KEY, bytes.fromhex("1200") + b"\x01\x02\x03\x04" +
                                   (0x1FF).to_bytes(8, "big"))[:3]
    v = secoc.Verifier(KEY)
    v.last[0x1200] = 0x1FE
    assert v.verify(0x1200, frame) == (secoc.Result.OK, 0x1FF)
    assert v.verify(0x1200, frame)[0] is secoc.Result.REPLAY
    nxt = secoc.sign(KEY, 0x1200, b"\x01\x02\x03\x04", 0x200)  # low byte wraps to 0
    assert v.verify(0x1200, nxt) == (secoc.Result.OK, 0x200)
    forged = bytes([frame[0] ^ 0x80]) + secoc.sign(KEY, 0x1200, b"\x01\x02\x03\x04", 0x201)[1:]
    assert v.verify(0x1200, forged)[0] is secoc.Result.AUTH
    assert v.verify(0x1201, secoc.sign(KEY, 0x1200, b"abcd", 0x202))[0] is secoc.Result.AUTH


def _key(tmp_path: Path, data: bytes, mode: int) -> Path:
    p = tmp_path / "k.key"
    p.write_bytes(data)
    p.chmod(mode)
    return p


def test_key_file_raw_and_hex(tmp_path: Path):
    assert secoc.load_key(_key(tmp_path, KEY, 0o600)) == KEY
    assert secoc.load_key(_key(tmp_path, KEY.hex().encode() + b"\n", 0o400)) == KEY


def test_key_file_refused_when_readable_by_others_or_wrong_size(tmp_path: Path):
    with pytest.raises(PermissionError, match="group/world"):
        secoc.load_key(_key(tmp_path, KEY, 0o644))
    with pytest.raises(ValueError, match="15 bytes"):
        secoc.load_key(_key(tmp_path, KEY[:15], 0o600))
    with pytest.raises(ValueError, match="not hex"):
        secoc.load_key(_key(tmp_path, b"zz" * 16, 0o600))
