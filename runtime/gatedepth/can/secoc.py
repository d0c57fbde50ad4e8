"""SecOC-style authentication of gatedepth frames (the same scheme as firmware/src/secoc.c).

Frame: bytes 0..3 payload, byte 4 = low 8 bits of the 64-bit freshness value, bytes 5..7 =
AES-128-CMAC(key, DataId (2 B, BE) | payload | freshness (8 B, BE))[:3].
"""

from __future__ import annotations

import hmac
from enum import Enum
from pathlib import Path

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

KEY_LEN = 16
MAC_LEN = 3


def cmac(key: bytes, msg: bytes) -> bytes:
    """Full 16-byte AES-128-CMAC (RFC 4493)."""
    c = CMAC(algorithms.AES(key))
    c.update(msg)
    return c.finalize()


def authenticator(key: bytes, data_id: int, payload: bytes, freshness: int) -> bytes:
    """The 3 MAC bytes of a frame."""
    if len(payload) != 4:
        raise ValueError(f"SecOC payload must be 4 bytes, got {len(payload)}")
    msg = data_id.to_bytes(2, "big") + payload + freshness.to_bytes(8, "big")
    return cmac(key, msg)[:MAC_LEN]


def sign(key: bytes, data_id: int, payload: bytes, freshness: int) -> bytes:
    """The 8 frame bytes: payload | freshness low byte | MAC."""
    return bytes(payload) + bytes([freshness & 0xFF]) + authenticator(key, data_id, payload, freshness)


def reconstruct(last: int, trunc: int) -> int:
    """Receiver's full freshness from the truncated byte (AUTOSAR: > low bits of last -> same upper)."""
    upper = last & ~0xFF
    return upper | trunc if trunc > (last & 0xFF) else (upper + 0x100) | trunc


class Result(Enum):
    OK = "ok"
    AUTH = "authentication"
    REPLAY = "replay"


class Verifier:
    """Receiver side with one freshness value per DataId (mirror of gd_secoc_verify)."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.last: dict[int, int] = {}

    def verify(self, data_id: int, frame: bytes) -> tuple[Result, int]:
        last = self.last.get(data_id, 0)
        payload, trunc, mac = frame[:4], frame[4], frame[5:8]
        cand = reconstruct(last, trunc)
        if hmac.compare_digest(authenticator(self.key, data_id, payload, cand), mac):
            self.last[data_id] = cand
            return Result.OK, cand
        old = (last & ~0xFF) | trunc
        if old <= last and hmac.compare_digest(authenticator(self.key, data_id, payload, old), mac):
            return Result.REPLAY, old
        return Result.AUTH, cand


def load_key(path: Path) -> bytes:
    """16 raw bytes or 32 hex digits; refused if group/world accessible (like the daemon)."""
    st = path.stat()
    if st.st_mode & 0o077:
        raise PermissionError(f"key file {path}: mode {st.st_mode & 0o7777:04o} is group/world "
                              "accessible; chmod 600 it")
    raw = path.read_bytes()
    if len(raw) == KEY_LEN:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) != 2 * KEY_LEN:
        raise ValueError(f"key file {path}: {len(raw)} bytes; need 16 raw bytes or 32 hex digits")
    try:
        return bytes.fromhex(text)
    except ValueError as exc:
        raise ValueError(f"key file {path}: not hex: {exc}") from None
