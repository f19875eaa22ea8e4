"""Setpoint interpretation of the emulated M100: what a Joy setpoint asks the autopilot to fly.

ROS-free. :func:`validate` checks the Joy axes ``[x, y, z, yaw, flag]`` as the M100's autopilot
would (see :mod:`quadrnn_ros.plant.autopilot` for the rules and their sources) and returns a
:class:`CommandResult`; :func:`beyond_clamp` tells whether a velocity or yaw-rate axis will be
clamped; :func:`decode` turns an accepted setpoint into the :class:`ActiveCommand` the onboard
loops fly on every physics tick; :data:`BRAKE` and :data:`LEVEL_HOLD` are the autopilot's own
holds.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

from quadrnn_ros.common import dji

#: Reasons a setpoint can be rejected (keys of ``Autopilot.stats['rejected_by_reason']``).
REJECT_REASONS = ('axes_count', 'nonfinite', 'flag', 'unsupported', 'thrust', 'tilt', 'gps')
#: Slack [rad] on the max_tilt check (float rounding of a setpoint exactly at the limit).
TILT_TOLERANCE = 1e-6

#: The autopilot's own hold with GPS: DJI's brake (zero ground velocity and yaw rate).
BRAKE = dji.Setpoint.brake()
#: The autopilot's own hold without GPS (assumption: the M100 cannot hold a horizontal velocity
#: then, so it holds a level attitude and drifts with the wind, as in its ATTI mode).
LEVEL_HOLD = dji.Setpoint.level_hold()


class CommandResult(NamedTuple):
    """Outcome of :meth:`Autopilot.command`.

    Attributes:
        accepted: True if the setpoint now drives the vehicle.
        reason: '' if accepted, else why it was rejected (human readable).
        category: '' or one of :data:`REJECT_REASONS`.
        setpoint: the parsed :class:`~quadrnn_ros.common.dji.Setpoint` (None if it did not parse).
    """

    accepted: bool
    reason: str
    category: str
    setpoint: object


@dataclass
class ActiveCommand:
    """The command the autopilot is flying (decoded once, used every physics tick)."""

    setpoint: object
    horizontal: str
    vertical: str
    yaw: str
    frame: str
    stable: bool
    brake: bool
    direct: object = None


def decode(setpoint, brake=False, thrust_map=None):
    """Return the :class:`ActiveCommand` of a setpoint.

    For angle + thrust + yaw angle in the body frame (the controller's 0x22) the targets do not
    depend on the state, so (thrust [N], desired (roll, pitch, yaw) [rad]) is computed once here.
    """
    modes = setpoint.modes
    active = ActiveCommand(setpoint, modes.horizontal, modes.vertical, modes.yaw, modes.frame,
                           modes.stable, brake)
    if thrust_map is not None and (modes.horizontal, modes.vertical, modes.yaw, modes.frame) == (
            'angle', 'thrust', 'angle', 'body'):
        thrust = max(0.0, thrust_map.to_newtons(setpoint.z))
        active.direct = (thrust, np.array([setpoint.roll, setpoint.pitch, setpoint.yaw]))
    return active


def gps_usable(config, gps_health):
    """Return True when horizontal velocity control is available (GPS health >= 3 or Guidance)."""
    return config.guidance or gps_health >= dji.GPS_HEALTH_FOR_VELOCITY


def beyond_clamp(setpoint, loop):
    """Return True if a velocity or yaw-rate axis of ``setpoint`` will be clamped.

    ``loop``: the :class:`~quadrnn_ros.plant.autopilot_config.VelocityLoopConfig` in force.
    """
    modes = setpoint.modes
    return ((modes.horizontal == 'velocity'
             and max(abs(setpoint.roll), abs(setpoint.pitch)) > loop.max_horizontal_speed)
            or (modes.vertical == 'velocity' and abs(setpoint.z) > loop.max_vertical_speed)
            or (modes.yaw == 'rate' and abs(setpoint.yaw) > loop.max_yaw_rate))


def validate(axes, config, gps_health):
    """Return the :class:`CommandResult` of the Joy axes under ``config`` and ``gps_health``.

    Args:
        axes: the Joy axes ``[x, y, z, yaw, flag]``.
        config: the :class:`~quadrnn_ros.plant.autopilot_config.AutopilotConfig` in force.
        gps_health: GPS health 0..5 now (horizontal velocity needs >= 3 or Guidance).
    """
    try:
        values = list(axes)
    except TypeError:
        return CommandResult(False, f'axes must be a sequence, got {type(axes).__name__}',
                             'axes_count', None)
    if len(values) != dji.AXES_COUNT:
        return CommandResult(False, f'axes must have {dji.AXES_COUNT} entries [x, y, z, '
                             f'yaw, flag], got {len(values)}', 'axes_count', None)
    try:
        setpoint = dji.Setpoint.from_axes(values)
    except ValueError as error:
        category = 'flag'
        try:
            if not all(math.isfinite(float(v)) for v in values):
                category = 'nonfinite'
        except (TypeError, ValueError):
            category = 'nonfinite'
        return CommandResult(False, str(error), category, None)
    modes = setpoint.modes
    if modes.horizontal == 'position':
        return CommandResult(False, f'flag 0x{setpoint.flag:02X}: HORIZONTAL_POSITION is not '
                             'emulated by the sim', 'unsupported', setpoint)
    low, high = config.thrust_range
    if modes.vertical == 'thrust' and not low <= setpoint.z <= high:
        return CommandResult(False, f'thrust {setpoint.z:.4g} % outside [{low:g}, '
                             f'{high:g}] %', 'thrust', setpoint)
    if modes.horizontal in ('velocity', 'position') and not gps_usable(config, gps_health):
        return CommandResult(False, f'flag 0x{setpoint.flag:02X}: horizontal '
                             f'{modes.horizontal} needs GPS health >= '
                             f'{dji.GPS_HEALTH_FOR_VELOCITY} or Guidance (health '
                             f'{gps_health})', 'gps', setpoint)
    if modes.horizontal == 'angle':
        tilt = math.acos(max(-1.0, min(1.0, math.cos(setpoint.roll)
                                       * math.cos(setpoint.pitch))))
        if tilt > config.max_tilt + TILT_TOLERANCE \
                or abs(setpoint.roll) > 0.5 * math.pi \
                or abs(setpoint.pitch) > 0.5 * math.pi:
            return CommandResult(False, f'tilt {tilt:.3f} rad (roll {setpoint.roll:.3f}, '
                                 f'pitch {setpoint.pitch:.3f}) beyond max_tilt '
                                 f'{config.max_tilt:.3f} rad', 'tilt', setpoint)
    return CommandResult(True, '', '', setpoint)
