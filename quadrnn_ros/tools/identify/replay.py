"""Replay a log's commands into the simulated M100, and run the controller's lag estimator on it.

ROS-free. :func:`replay` flies the log's roll / pitch / yaw commands through the sim's own
:class:`~quadrnn_ros.plant.autopilot.Autopilot`, one airborne segment at a time from a hover at
the measured yaw (its own thrust, tilt limit raised so no command is refused, wind and attitude
noise off), and scores what its ``/dji_sdk/attitude`` reports against the log's roll and pitch
(:func:`~quadrnn_ros.tools.identify.fit.fit_percent`). :func:`lag_estimate` folds the log into
:class:`~quadrnn_ros.control.attitude_lag.AttitudeLag` at the command rate, as the controller
does in flight.
"""

import math

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.control.attitude_lag import AttitudeLag, GAIN_BOUNDS
from quadrnn_ros.control.supervisor_config import ADAPTATION_LAG_REFERENCE
from quadrnn_ros.plant import autopilot
from quadrnn_ros.plant.autopilot_config import config_from_params
from quadrnn_ros.plant.presets import ETH_ATTITUDE_LOOP, realistic_params
from quadrnn_ros.tools.identify.analysis import _runs, MIN_WINDOW_S
from quadrnn_ros.tools.identify.fit import fit_percent
from quadrnn_ros.tools.identify.log import quaternions_to_euler

#: The sim's inner-loop models, as overrides of its realistic preset (presets.REALISTIC_M100).
SIM_MODELS = {
    'realistic preset (second order, the default)': {},
    "ETH's M100 loop (the earlier preset)": ETH_ATTITUDE_LOOP,
    'first order (attitude_time_constant default)': {'attitude_emulation': 'first_order'},
    "backstepping (the paper's attitude law)": {'attitude_emulation': 'backstepping'},
}

#: What the replay changes on every model: accept every tilt, no wind, no attitude noise.
REPLAY_OVERRIDES = {'max_tilt': 1.2, 'wind.speed': 0.0, 'wind.turbulence': 0.0,
                    'attitude.noise': 0.0}

_FLAG_YAW_RATE = dji.HORIZONTAL_ANGLE | dji.VERTICAL_VELOCITY | dji.YAW_RATE | dji.HORIZONTAL_BODY
_FLAG_YAW_ANGLE = dji.HORIZONTAL_ANGLE | dji.VERTICAL_VELOCITY | dji.YAW_ANGLE \
    | dji.HORIZONTAL_BODY


def segments(grid, shortest=MIN_WINDOW_S):
    """Return the (start, stop) grid indices of the airborne runs with angle commands."""
    ok = grid.airborne & grid.angle_ok & np.isfinite(grid.roll) & np.isfinite(grid.pitch)
    return [(a, b) for a, b in _runs(ok) if (b - a) * grid.h >= shortest]


def replay(log, grid, overrides, command_limit=None, command_scale=1.0):
    """Fly the log's commands through the sim with ``overrides`` on the realistic preset.

    Args:
        log: the :class:`~quadrnn_ros.tools.identify.log.FlightLog`.
        grid: its :class:`~quadrnn_ros.tools.identify.analysis.Grid`.
        overrides: flat sim parameters over the preset (a model of :data:`SIM_MODELS`, or an
            identified parameter set).
        command_limit: clip roll / pitch commands to +- this [rad] first (a tilt limit).
        command_scale: multiply roll / pitch commands by this first.

    Returns:
        dict: 'roll', 'pitch' fit [%], 'segments', and 'series' (per segment: grid slice, sim
        roll and pitch on it) for plots.
    """
    params = realistic_params(dict(overrides, **REPLAY_OVERRIDES))
    measured, simulated, series = {'roll': [], 'pitch': []}, {'roll': [], 'pitch': []}, []
    for start, stop in segments(grid):
        sim_attitude = _fly_segment(log, params, grid.t[start], grid.t[stop - 1], command_limit,
                                    command_scale)
        if sim_attitude is None:
            continue
        times, eulers = sim_attitude
        t = grid.t[start:stop]
        sim_roll = np.interp(t, times, eulers[:, 0])
        sim_pitch = np.interp(t, times, eulers[:, 1])
        measured['roll'].append(grid.roll[start:stop])
        measured['pitch'].append(grid.pitch[start:stop])
        simulated['roll'].append(sim_roll)
        simulated['pitch'].append(sim_pitch)
        series.append({'start': int(start), 'stop': int(stop), 'roll': sim_roll,
                       'pitch': sim_pitch})
    if not series:
        return {'roll': math.nan, 'pitch': math.nan, 'segments': 0, 'series': []}
    return {'roll': fit_percent(measured['roll'], simulated['roll']),
            'pitch': fit_percent(measured['pitch'], simulated['pitch']),
            'segments': len(series), 'series': series}


def _fly_segment(log, params, t_a, t_b, command_limit, command_scale):
    """Fly the log's commands from ``t_a`` to ``t_b`` [s] in a sim built from ``params``.

    Returns (times [s] on the log's clock, (N, 3) ZYX Euler [rad]) of the sim's attitude, or
    None when the segment has no command or too few samples.
    """
    k0 = np.searchsorted(log.t_att, t_a)
    yaw0 = float(log.attitude[min(k0, len(log.t_att) - 1), 2])
    config = config_from_params(dict(params, initial_yaw=yaw0))
    vehicle = autopilot.Autopilot(config)
    dt = vehicle.dt
    times, eulers = [], []
    picks = np.flatnonzero((log.t_cmd >= t_a - 0.3) & (log.t_cmd <= t_b))
    if len(picks) == 0:
        return None
    # The first command of the segment is flown from the start (the sim is in its hover).
    origin = t_now = log.t_cmd[picks[0]]
    for i in picks:
        ticks = int(round((log.t_cmd[i] - t_now) / dt))
        if ticks > 0:
            vehicle.step_ticks(ticks)
            t_now += ticks * dt
            _collect(vehicle, times, eulers, origin)
        axes = _command_axes(log, i, command_limit, command_scale)
        if axes is not None:
            vehicle.command(axes)
    ticks = int(round((t_b + 0.05 - t_now) / dt))
    if ticks > 0:
        vehicle.step_ticks(ticks)
        _collect(vehicle, times, eulers, origin)
    if len(times) < 2:
        return None
    return np.array(times), np.array(eulers)


def _command_axes(log, i, command_limit, command_scale):
    """Return the Joy axes of the log's command ``i``, scaled and clipped (None: not finite)."""
    roll, pitch = log.roll_cmd[i], log.pitch_cmd[i]
    if not (math.isfinite(roll) and math.isfinite(pitch)):
        return None
    roll, pitch = roll * command_scale, pitch * command_scale
    if command_limit is not None:
        roll = min(max(roll, -command_limit), command_limit)
        pitch = min(max(pitch, -command_limit), command_limit)
    yaw = log.yaw_cmd[i] if math.isfinite(log.yaw_cmd[i]) else 0.0
    flag = _FLAG_YAW_RATE if log.yaw_is_rate[i] else _FLAG_YAW_ANGLE
    return [roll, pitch, 0.0, yaw, float(flag)]


def _collect(vehicle, times, eulers, origin):
    """Append the sim's attitude samples that arrived: times on the log's clock, ZYX Euler.

    ``origin``: the log time at which the sim's clock started.
    """
    for sample in vehicle.pop_telemetry():
        if sample.topic != 'attitude':
            continue
        data = sample.data
        if 'quaternion' in data:
            euler = quaternions_to_euler(np.array(data['quaternion']))[0]
        else:
            euler = np.array(data['euler'])
        times.append(sample.arrival_time + origin)
        eulers.append(euler)


def lag_estimate(log, grid, reference=ADAPTATION_LAG_REFERENCE):
    """Fold the airborne part of the log into AttitudeLag; return its readings.

    Returns:
        dict: 'lag' [s] and 'gain' at the end, 'lag_mean' over the last half of the airborne
        samples, 'used' (False when the gain never came inside the estimator's bounds, so the
        lag stayed at its prior), 'reference', 'samples'.
    """
    estimator = AttitudeLag(reference)
    att_roll, att_pitch = log.attitude[:, 0], log.attitude[:, 1]
    lags, gains = [], []
    for start, stop in segments(grid):
        t_a, t_b = grid.t[start], grid.t[stop - 1]
        picks = np.flatnonzero((log.t_cmd >= t_a) & (log.t_cmd <= t_b))
        previous = None
        for i in picks:
            k = np.searchsorted(log.t_att, log.t_cmd[i], side='right') - 1
            if k < 0:
                continue
            measured = (att_roll[k], att_pitch[k])
            if previous is None:
                estimator.fold(0.0, (log.roll_cmd[i], log.pitch_cmd[i]), measured)
            else:
                sent = (log.roll_cmd[previous], log.pitch_cmd[previous])
                if all(math.isfinite(v) for v in sent):
                    estimator.fold(log.t_cmd[i] - log.t_cmd[previous], sent, measured)
                else:
                    estimator.fold(log.t_cmd[i] - log.t_cmd[previous], None, measured)
                lags.append(estimator.lag)
                gains.append(estimator.gain)
            previous = i
    if not lags:
        return {'lag': math.nan, 'gain': math.nan, 'lag_mean': math.nan, 'used': False,
                'reference': reference, 'samples': 0}
    half = len(lags) // 2
    return {'lag': float(estimator.lag), 'gain': float(estimator.gain),
            'lag_mean': float(np.mean(lags[half:])), 'gain_mean': float(np.mean(gains[half:])),
            'used': bool(estimator.lag != reference or estimator.gain != 1.0),
            'gain_bounds': list(GAIN_BOUNDS), 'reference': reference,
            'samples': int(estimator.samples)}
