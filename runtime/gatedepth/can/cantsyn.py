"""AUTOSAR CanTSyn on classic CAN: CRC8H2F, SYNC/FUP frames and a simulated time master.

SYNC (Type 0x20): byte 1 CRC, byte 2 = TimeDomain << 4 | SequenceCounter, byte 3 user byte 0,
bytes 4..7 seconds (BE). FUP (Type 0x28): byte 3 = reserved | SGW << 2 | overflow seconds,
bytes 4..7 nanoseconds (BE). CRC = CRC8H2F(bytes 2..7 | DataID[SequenceCounter]).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gatedepth.can import dbc

TYPE_SYNC = 0x20
TYPE_FUP = 0x28
NSEC = 1_000_000_000


def _table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x2F) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return table


_TABLE = _table()


def crc8h2f(data: bytes, start: int = 0xFF, first: bool = True) -> int:
    """AUTOSAR CRC8H2F (poly 0x2F, init 0xFF, xor-out 0xFF); continue with start=previous, first=False."""
    crc = 0xFF if first else start ^ 0xFF
    for b in data:
        crc = _TABLE[crc ^ b]
    return crc ^ 0xFF


def frame_crc(frame: bytes, data_id: int) -> int:
    return crc8h2f(bytes(frame[2:8]) + bytes([data_id]))


def build_sync(seconds: int, seq: int, domain: int = 0, user_byte0: int = 0,
               data_ids: list[int] | None = None) -> bytes:
    ids = data_ids or dbc.tsyn_data_ids("Sync")
    body = bytearray([TYPE_SYNC, 0, (domain & 0xF) << 4 | (seq & 0xF), user_byte0 & 0xFF])
    body += (seconds & 0xFFFFFFFF).to_bytes(4, "big")
    body[1] = frame_crc(body, ids[seq & 0xF])
    return bytes(body)


def build_fup(nanoseconds: int, seq: int, domain: int = 0, overflow_sec: int = 0, sgw: int = 0,
              data_ids: list[int] | None = None) -> bytes:
    ids = data_ids or dbc.tsyn_data_ids("Fup")
    body = bytearray([TYPE_FUP, 0, (domain & 0xF) << 4 | (seq & 0xF), (sgw & 1) << 2 | (overflow_sec & 3)])
    body += (nanoseconds & 0xFFFFFFFF).to_bytes(4, "big")
    body[1] = frame_crc(body, ids[seq & 0xF])
    return bytes(body)


def split_time(global_ns: int) -> tuple[int, int, int]:
    """(seconds low 32 bits, overflow seconds 0..3, nanoseconds) of a global time."""
    sec, ns = divmod(global_ns, NSEC)
    if sec >> 34:
        raise ValueError(f"global time {global_ns} ns exceeds the CanTSyn range (2^34 s)")
    return sec & 0xFFFFFFFF, sec >> 32, ns


@dataclass
class TimeMaster:
    """Vehicle time master for the simulator: global = offset + local * (1 + drift_ppm * 1e-6).

    pair(local_ns, fup_delay_ns) gives the SYNC frame (stamped with the master's time at that
    instant, seconds only as CanTSyn does) and the FUP frame carrying the nanoseconds of that
    same instant; the slave adds its own SYNC->FUP reception interval.
    """

    offset_ns: int = 1_700_000_000 * NSEC
    drift_ppm: float = 0.0
    domain: int = 0
    seq: int = field(default=0)

    def global_time(self, local_ns: int) -> int:
        return self.offset_ns + local_ns + round(local_ns * self.drift_ppm * 1e-6)

    def pair(self, local_ns: int) -> tuple[bytes, bytes]:
        sec, ovs, ns = split_time(self.global_time(local_ns))
        seq = self.seq
        self.seq = (self.seq + 1) & 0xF
        return (build_sync(sec, seq, self.domain), build_fup(ns, seq, self.domain, overflow_sec=ovs))
