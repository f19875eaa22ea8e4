"""Tests of quadrnn_ros.common.dji: flag bits, thrust map, setpoint validation (plain pytest)."""

import math

import pytest
from quadrnn_ros.common import dji


def test_flag_constants_match_the_dji_sdk_bits():
    assert dji.DEFAULT_FLAG == 0x22
    assert dji.BRAKE_FLAG == 0x49
    assert dji.HORIZONTAL_VELOCITY | dji.HORIZONTAL_POSITION == dji.HORIZONTAL_ANGULAR_RATE
    assert dji.VERTICAL_THRUST | dji.VERTICAL_POSITION == dji.VERTICAL_MASK


def test_decode_default_and_brake_flags():
    assert dji.decode_flag(dji.DEFAULT_FLAG) == dji.FlagModes('angle', 'thrust', 'angle', 'body',
                                                              False)
    assert dji.decode_flag(dji.BRAKE_FLAG) == dji.FlagModes('velocity', 'velocity', 'rate',
                                                            'ground', True)
    assert dji.decode_flag(0x80 | 0x10 | 0x08).horizontal == 'position'
    assert dji.decode_flag(0x10).vertical == 'position'
    assert dji.decode_flag(34.0).vertical == 'thrust'


def test_every_valid_flag_decodes_and_every_other_byte_is_refused():
    valid = 0
    for flag in range(256):
        try:
            modes = dji.decode_flag(flag)
        except ValueError:
            continue
        valid += 1
        assert modes.horizontal != 'angular_rate'
    # 3 horizontal x 3 vertical x 2 yaw x 2 frame x 2 stable patterns.
    assert valid == 3 * 3 * 2 * 2 * 2


@pytest.mark.parametrize('flag, words', [
    (0xC0, 'not supported'),
    (0x30, 'reserved'),
    (0x04, 'reserved'),
    (256, '0..255'),
    (-1, '0..255'),
    (1.5, '0..255'),
    (math.nan, '0..255'),
    (True, '0..255'),
    ('x', '0..255'),
])
def test_decode_flag_refuses_with_a_reason(flag, words):
    with pytest.raises(ValueError, match=words):
        dji.decode_flag(flag)


def test_thrust_map_round_trip_and_clamp():
    thrust_map = dji.ThrustMap()
    for newtons in (5.0, 23.1, 60.0, 100.0):
        assert thrust_map.to_newtons(thrust_map.to_percent(newtons)) == pytest.approx(newtons)
    assert thrust_map.to_percent(23.1) == pytest.approx(8.945 + 0.7389 * 23.1)
    assert thrust_map.to_percent(0.0) == 10.0
    assert thrust_map.to_percent(-50.0) == 10.0
    assert thrust_map.to_percent(1e6) == 100.0
    assert thrust_map.min_newtons == pytest.approx((10.0 - 8.945) / 0.7389)
    assert thrust_map.saturated(0.0) and thrust_map.saturated(1e6)
    assert not thrust_map.saturated(23.1)
    with pytest.raises(ValueError, match='newtons'):
        thrust_map.to_percent(math.nan)


@pytest.mark.parametrize('kwargs, words', [
    ({'slope': 0.0}, 'slope'),
    ({'slope': -1.0}, 'slope'),
    ({'min_percent': 50.0, 'max_percent': 40.0}, 'clamp'),
    ({'max_percent': 120.0}, 'clamp'),
    ({'offset_percent': math.inf}, 'offset_percent'),
])
def test_thrust_map_validates(kwargs, words):
    with pytest.raises(ValueError, match=words):
        dji.ThrustMap(**kwargs)


def test_setpoint_axes_round_trip():
    setpoint = dji.Setpoint(0.1, -0.2, 40.0, 1.5, dji.DEFAULT_FLAG)
    axes = setpoint.to_axes()
    assert axes == [0.1, -0.2, 40.0, 1.5, 34.0]
    assert all(isinstance(value, float) for value in axes)
    assert dji.Setpoint.from_axes(axes) == setpoint
    assert dji.Setpoint.brake().to_axes() == [0.0, 0.0, 0.0, 0.0, float(0x49)]
    assert dji.Setpoint.brake().is_brake and not setpoint.is_brake


@pytest.mark.parametrize('axes, words', [
    ([0.0, 0.0, 40.0, 0.0], '5 entries'),
    ([0.0, 0.0, 40.0, 0.0, 34.0, 0.0], '5 entries'),
    ([math.nan, 0.0, 40.0, 0.0, 34.0], 'axis x must be finite'),
    ([0.0, 0.0, math.inf, 0.0, 34.0], 'axis z must be finite'),
    ([0.0, 0.0, 40.0, 0.0, 192.0], 'not supported'),
    ([0.0, 0.0, 40.0, 0.0, 34.5], '0..255'),
    (None, 'numbers'),
    (['a', 0, 0, 0, 0], 'numbers'),
])
def test_setpoint_from_axes_refuses_with_a_reason(axes, words):
    with pytest.raises(ValueError, match=words):
        dji.Setpoint.from_axes(axes)


def test_setpoint_refuses_nonfinite_fields():
    with pytest.raises(ValueError, match='pitch'):
        dji.Setpoint(0.0, math.inf, 40.0, 0.0)
    with pytest.raises(ValueError, match='flag'):
        dji.Setpoint(0.0, 0.0, 40.0, 0.0, 0xFF)
