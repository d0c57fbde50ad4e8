"""The Python ring reader's constants come from frame_ring.h; the fallback copy must equal them."""

from __future__ import annotations

from gatedepth import RING_HEADER, ring


def test_header_is_parsed_into_every_define():
    parsed = ring.parse_layout(RING_HEADER)
    assert parsed["GD_RING_TOTAL_SIZE"] == 4096 + 8 * (4096 + 4 * 1280 * 720 * 2)
    assert parsed["GD_RING_MAGIC"] == int.from_bytes(b"GDRG", "little")
    assert "GD_RING_DEFAULT_NAME" not in parsed  # a string define, skipped


def test_fallback_copy_equals_the_header():
    parsed = ring.parse_layout(RING_HEADER)
    assert parsed == ring.FALLBACK_LAYOUT


def test_default_name_matches_the_header():
    text = RING_HEADER.read_text()
    assert f'#define GD_RING_DEFAULT_NAME "{ring.DEFAULT_NAME}"' in text


def test_expressions_of_earlier_defines(tmp_path):
    h = tmp_path / "x.h"
    h.write_text("#define GD_A 3u\n#define GD_B (GD_A * 4u + 0x10) /* c */\n#define GD_C GD_MISSING\n")
    assert ring.parse_layout(h) == {"GD_A": 3, "GD_B": 28}


def test_shm_names_resolve_to_dev_shm():
    assert str(ring.resolve_path("/gatedepth-ring")) == "/dev/shm/gatedepth-ring"
    assert str(ring.resolve_path("shm:x")) == "/dev/shm/x"
    assert str(ring.resolve_path("/sys/bus/pci/devices/0000:00:05.0/resource2")).endswith("resource2")
