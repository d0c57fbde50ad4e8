import pytest
from gatedepth.gates import GateConfig, SliceGate, default_gates, delay_to_range_m, range_to_delay_ns


def test_ring_fields_round_trip_keeps_settings_and_id():
    g = default_gates()
    fields = g.as_ring_fields()
    assert len(fields) == 3 and all(len(f) == 4 for f in fields)
    assert all(isinstance(v, int) for f in fields for v in f)
    back = GateConfig.from_ring_fields(fields, config_id=77)
    assert back.config_id == 77 and back.same_settings(g) and back.as_ring_fields() == fields


def test_default_gates_are_integer_ns_as_the_firmware_needs():
    for s in default_gates().slices:
        for v in (s.delay_ns, s.gate_width_ns, s.pulse_width_ns):
            assert float(v).is_integer() and v > 0 or v == 0
        assert s.pulse_count > 0


def test_one_metre_of_range_is_6_67_ns():
    assert range_to_delay_ns(1.0) == pytest.approx(6.671, abs=1e-3)
    assert delay_to_range_m(range_to_delay_ns(42.0)) == pytest.approx(42.0)


def test_bad_configs_are_rejected():
    s = SliceGate(100, 200, 100, 10)
    with pytest.raises(ValueError):
        GateConfig(slices=(s, s), config_id=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        GateConfig(slices=(s, s, s), config_id=70000)
    with pytest.raises(ValueError):
        SliceGate(100, 0, 100, 10)
    with pytest.raises(ValueError):
        GateConfig.from_ring_fields([[1, 2, 3]] * 3, 1)


def test_delay_only_change_is_detected():
    g = default_gates()
    moved = GateConfig.from_ring_fields([[f[0] + 20, *f[1:]] for f in g.as_ring_fields()], 2)
    assert moved.only_delays_differ(g) and not moved.same_settings(g)
    wider = GateConfig.from_ring_fields([[f[0], f[1] + 5, *f[2:]] for f in g.as_ring_fields()], 3)
    assert not wider.only_delays_differ(g)
