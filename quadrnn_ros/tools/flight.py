"""ROS-free closed loop of what users deploy: the controller node's logic flying the emulated M100.

:func:`fly` is the lockstep sim-in-the-loop (:mod:`quadrnn_ros.tools.sil`) without ROS, in one
Python loop: the :class:`~quadrnn_ros.plant.autopilot.Autopilot` of ``config/sim.yaml``, the
:class:`~quadrnn_ros.control.supervisor.OffboardSupervisor` built exactly as the controller node
builds it (``config/controller.yaml`` by default) and the trajectory of
``config/trajectory.yaml``, each plus the case's overrides. Every control period the physics
advances one period, the telemetry that arrived is handed to the supervisor as the node's
callbacks would (so latency, noise and drops apply), and the setpoint goes back as the node's
float32 Joy axes. Only importing the node modules touches rclpy: no context, no DDS, so flights
run in any number of processes at once. docs/robustness.md, 'The loop'.
"""

import dataclasses
from dataclasses import dataclass
import math
import os
import time

import numpy as np

from quadrnn_ros.common.rotations import body_rates_to_euler_rates, quaternion_to_euler
from quadrnn_ros.control.supervisor import Measurements, MODE_ACTIVE, OffboardSupervisor, Sample

#: Package parameter files the loop starts from, per node.
SIM_FILE = 'sim.yaml'
TRAJECTORY_FILE = 'trajectory.yaml'
CONTROLLER_FILE = 'controller.yaml'
#: A flight stops early once the position error norm exceeds this [m] or turns non-finite.
STOP_ERROR_M = 10.0


def flatten(mapping, prefix=''):
    """Return a ROS parameter-file nesting as dotted names: {'a': {'b': 1}} -> {'a.b': 1}."""
    flat = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f'{prefix}{key}.'))
        else:
            flat[prefix + str(key)] = value
    return flat


def package_parameters(filename, node):
    """Return the flat ``ros__parameters`` of ``node`` in the package's config file ``filename``.

    ``filename`` is a name in the package's config directory (e.g. ``'controller_m100.yaml'``)
    or a path. Raises ValueError when the file or the node's block is missing.
    """
    import yaml
    from quadrnn_ros.common.params import config_dir
    path = filename if os.path.sep in filename else os.path.join(config_dir(), filename)
    if not os.path.isfile(path):
        raise ValueError(f'parameter file not found: {path}')
    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream) or {}
    try:
        return flatten(data[node]['ros__parameters'])
    except (KeyError, TypeError):
        raise ValueError(f'{path} has no {node}: ros__parameters block') from None


def _merged(defaults, base, overrides, what):
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise ValueError(f'unknown {what} parameter(s): {", ".join(unknown)}')
    values = dict(defaults)
    values.update({k: v for k, v in base.items() if k in defaults})
    values.update(overrides)
    for name, default in defaults.items():
        value = values[name]
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            values[name] = float(value)
        elif isinstance(default, list) and isinstance(value, (list, tuple)):
            values[name] = [float(v) if isinstance(default[0], float) and isinstance(v, int)
                            else v for v in value]
    return values


def sim_values(overrides=None):
    """Return the autopilot's flat parameters: config/sim.yaml, then ``overrides``."""
    from quadrnn_ros.plant.autopilot_params import default_params
    defaults = default_params()
    return _merged(defaults, package_parameters(SIM_FILE, 'sim'), dict(overrides or {}), 'sim')


def controller_values(overrides=None, params_file=CONTROLLER_FILE):
    """Return the controller node's parameter values: ``params_file``, then ``overrides``."""
    from quadrnn_ros.nodes import controller_params
    return _merged(controller_params.default_values(),
                   package_parameters(params_file, 'controller'), dict(overrides or {}),
                   'controller')


def trajectory_values(overrides=None):
    """Return the trajectory node's parameter values: config/trajectory.yaml, then overrides."""
    from quadrnn_ros.nodes import trajectory_node
    defaults = {name: spec[0] for name, spec in trajectory_node.PARAMETERS.items()}
    return _merged(defaults, package_parameters(TRAJECTORY_FILE, 'trajectory'),
                   dict(overrides or {}), 'trajectory')


@dataclass
class FlightRecord:
    """Time histories of one :func:`fly`, one row per control tick.

    Attributes:
        time: (N,) tick times [s].
        position: (N, 3) true position [m], ENU, at the tick (before its setpoint applies).
        ref_position: (N, 3) reference position [m], ENU, of the same instant.
        tilt_command: (N, 2) commanded roll, pitch [rad] (0 on ticks without a setpoint).
        thrust_percent: (N,) commanded thrust [%] (nan on ticks without a setpoint).
        saturated: (N,) bool, the law's thrust or tilt limit active on the tick.
        active: (N,) bool, the supervisor flew its law on the tick (mode 'active').
        position_noise: (N, 3) error of the local_position sample taken at the tick [m], ENU
            (measured minus true position of that instant: the GNSS noise the loop sees; nan
            on ticks without a sample or with a non-finite one).
        weights_max_abs: largest |observer weight| over the flight (0 without observer).
        failsafe_activations: entries of the supervisor into failsafe (brake).
        stopped_early: the flight stopped at an error beyond :data:`STOP_ERROR_M`.
        wall_s: wall time of the loop [s].
    """

    time: np.ndarray
    position: np.ndarray
    ref_position: np.ndarray
    tilt_command: np.ndarray
    thrust_percent: np.ndarray
    saturated: np.ndarray
    active: np.ndarray
    position_noise: np.ndarray
    weights_max_abs: float = 0.0
    failsafe_activations: int = 0
    stopped_early: bool = False
    wall_s: float = 0.0


_NANO = 1_000_000_000
#: Columns of the loop's rows: t, position (3), reference (3), roll, pitch, thrust, saturated,
#: active, position noise (3).
_COLUMNS = 15


def _clock_seconds(seconds):
    """Time [s] as a node reads its clock: whole nanoseconds times 1e-9 (rclpy Time)."""
    return int(round(seconds * _NANO)) * 1e-9


def _stamp_seconds(seconds):
    """Time [s] as a header stamp carries it: ``sec + nanosec * 1e-9`` of whole nanoseconds.

    The loop hands the supervisor the same floats the nodes would (the sim stamps messages in
    whole nanoseconds, the controller converts them back), so it decides exactly as the node.
    """
    nanoseconds = int(round(seconds * _NANO))
    return nanoseconds // _NANO + (nanoseconds % _NANO) * 1e-9


class _Telemetry:
    """The controller node's subscription callbacks, on TelemetrySample objects."""

    def __init__(self):
        self.measurements = Measurements()

    def deliver(self, samples):
        m = self.measurements
        for sample in samples:
            topic, data = sample.topic, sample.data
            stamp = _stamp_seconds(sample.arrival_time)
            if topic == 'local_position':
                m.position = Sample(np.array(data['position']), stamp)
            elif topic == 'velocity':
                m.velocity = Sample(np.array(data['velocity']), stamp)
            elif topic == 'attitude':
                try:
                    euler = np.array(quaternion_to_euler(*data['quaternion']))
                except ValueError:
                    euler = np.full(3, math.nan)
                m.euler = Sample(euler, stamp)
            elif topic == 'imu':
                m.specific_force = Sample(np.array(data['linear_acceleration']), stamp)
                attitude = m.euler
                if attitude is not None:
                    roll, pitch = float(attitude.value[0]), float(attitude.value[1])
                    rates = body_rates_to_euler_rates(roll, pitch,
                                                      np.array(data['angular_velocity']))
                    m.euler_rate = Sample(np.asarray(rates, dtype=float), stamp)
            elif topic == 'flight_status':
                m.flight_status = Sample(int(data['status'][0]), stamp)


def _note_position_noise(rows, filled, samples, dt, period_ticks):
    """Write each local_position sample's error (measured - true) [m] into its tick's row.

    Row ``k`` holds control tick ``k + 1`` (physics tick ``(k + 1) * period_ticks``), its true
    position in columns 1-3; rows up to ``filled`` are written. A sample taken between two
    control ticks is not noted.
    """
    for sample in samples:
        if sample.topic != 'local_position':
            continue
        tick = int(round(sample.sample_time / dt))
        row = tick // period_ticks - 1
        if tick % period_ticks == 0 and 0 <= row <= filled:
            measured = np.asarray(sample.data['position'], dtype=float)
            rows[row, 12:15] = measured - rows[row, 1:4]


def fly(sim=None, controller=None, trajectory=None, duration=30.0, seed=0,
        controller_file=CONTROLLER_FILE, start_on_reference=True, true_force=False):
    """Fly one closed loop and return its :class:`FlightRecord`.

    Args:
        sim: flat autopilot parameters over config/sim.yaml (``seed`` defaults to ``seed``).
        controller: controller-node parameters over ``controller_file`` (``expert.rnn.seed``
            defaults to ``seed``; ``auto_enable`` is implied: the supervisor is enabled).
        trajectory: trajectory-node parameters over config/trajectory.yaml.
        duration: simulated time [s], a whole number of control periods.
        seed: the run's seed (sim noise and turbulence, the controller's RNN initialisation),
            as :func:`quadrnn_ros.tools.sil.run_overrides` sets it.
        controller_file: the controller parameter file the values start from.
        start_on_reference: place the vehicle at the reference's position and yaw at t = 0
            (sim ``initial_position``, ``initial_yaw``), unless ``sim`` sets them.
        true_force: a probe, not a controller: hand the law the plant's true horizontal force
            beyond its model every tick, fed forward as an observer's output would be
            (:func:`true_force_reference`); what a perfect disturbance estimate would fly.

    Raises:
        ValueError: for an unknown or invalid parameter (the builders' reasons).
    """
    path, vehicle, supervisor = _build_loop(sim, controller, trajectory, seed, controller_file,
                                            start_on_reference)
    period_ticks = _physics_ticks_per_period(supervisor.config.period, vehicle.dt)
    ticks = int(round(duration / supervisor.config.period))
    telemetry = _Telemetry()
    telemetry.deliver(vehicle.pop_telemetry())
    rows = np.full((ticks, _COLUMNS), math.nan)
    weights_max = 0.0
    stopped = False
    started = time.perf_counter()
    filled = 0
    for _ in range(ticks):
        row, diagnostics = _fly_one_period(vehicle, supervisor, path, telemetry, period_ticks,
                                           rows, filled, true_force)
        weights_max = _largest_weight(weights_max, diagnostics.weight_norms)
        filled += 1
        if not _tracking_error(row) <= STOP_ERROR_M:
            stopped = True
            break
    rows = rows[:filled]
    return FlightRecord(
        time=rows[:, 0], position=rows[:, 1:4], ref_position=rows[:, 4:7],
        tilt_command=rows[:, 7:9], thrust_percent=rows[:, 9], saturated=rows[:, 10] > 0.5,
        active=rows[:, 11] > 0.5, position_noise=rows[:, 12:15], weights_max_abs=weights_max,
        failsafe_activations=int(supervisor.failsafe_activations), stopped_early=stopped,
        wall_s=time.perf_counter() - started)


def _build_loop(sim, controller, trajectory, seed, controller_file, start_on_reference):
    """Return (path, vehicle, supervisor) built as the three nodes build them (see :func:`fly`).

    The supervisor is enabled.
    """
    from quadrnn_ros.nodes.controller_params import build_nominal, build_supervisor_config
    from quadrnn_ros.nodes.trajectory_node import build_trajectory
    from quadrnn_ros.plant.autopilot import Autopilot
    from quadrnn_ros.plant.autopilot_config import config_from_params

    sim = dict(sim or {})
    controller = dict(controller or {})
    sim.setdefault('seed', int(seed))
    controller.setdefault('expert.rnn.seed', int(seed))
    path = build_trajectory(trajectory_values(trajectory))
    if start_on_reference:
        start = path.sample(0.0)
        sim.setdefault('initial_position', [float(v) for v in start.position])
        sim.setdefault('initial_yaw', float(start.yaw))
    vehicle = Autopilot(config_from_params(sim_values(sim)))
    values = controller_values(controller, controller_file)
    supervisor = OffboardSupervisor(build_nominal(values), build_supervisor_config(values))
    supervisor.enable(True)
    return path, vehicle, supervisor


def _physics_ticks_per_period(period, dt):
    """Return how many physics ticks of ``dt`` [s] make a control ``period`` [s].

    Raises ValueError unless it is a whole number.
    """
    ratio = period / dt
    if abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(f'the control period {period} s is not a whole number of physics '
                         f'ticks ({dt} s)')
    return int(round(ratio))


def _fly_one_period(vehicle, supervisor, path, telemetry, period_ticks, rows, filled,
                    true_force=False):
    """Advance one control period and run the supervisor's tick; return (row, diagnostics).

    Writes row ``filled`` of ``rows`` (see :func:`_note_position_noise` for the columns) and
    sends the tick's setpoint to the vehicle.
    """
    vehicle.step_ticks(period_ticks)
    samples = vehicle.pop_telemetry()
    telemetry.deliver(samples)
    t = _clock_seconds(vehicle.tick * vehicle.dt)
    reference = path.sample(t)
    sent = true_force_reference(reference, vehicle, supervisor.nominal) if true_force \
        else reference
    result = supervisor.step(t, telemetry.measurements, Sample(sent, _stamp_seconds(t)))
    row = rows[filled]
    row[0] = t
    row[1:4] = vehicle.state.position
    row[4:7] = reference.position
    _note_position_noise(rows, filled, samples, vehicle.dt, period_ticks)
    _send_setpoint(vehicle, result.setpoint, row)
    row[10] = float(result.diagnostics.saturated)
    row[11] = float(result.diagnostics.mode == MODE_ACTIVE)
    return row, result.diagnostics


def true_force_reference(reference, vehicle, nominal):
    """Return ``reference`` with the plant's unmodelled horizontal force fed forward.

    The law flies ``feedback - f - D_hat + a_ref`` with ``f`` its model's damping and gravity;
    subtracting the true horizontal acceleration beyond that model from ``a_ref`` is giving it
    ``D_hat`` exact and without delay (x and y; the vertical stays the law's).
    """
    velocity = vehicle.state.velocity
    modelled = -np.asarray(nominal.damping_translational, dtype=float) * velocity / nominal.mass
    unknown = vehicle.external_acceleration() - modelled
    unknown[2] = 0.0
    return dataclasses.replace(reference, acceleration=reference.acceleration - unknown)


def _send_setpoint(vehicle, setpoint, row):
    """Send ``setpoint`` (None: nothing) as the node's float32 Joy axes; note it in ``row``.

    Columns 7-9: roll, pitch [rad] and the thrust axis [%] (roll and pitch 0 for no setpoint
    and for a brake, the thrust nan).
    """
    from quadrnn_ros.common import dji
    row[7] = row[8] = 0.0
    if setpoint is None:
        return
    vehicle.command(np.asarray(setpoint.to_axes(), dtype=np.float32).tolist())
    if setpoint.flag != dji.BRAKE_FLAG:
        row[7], row[8], row[9] = setpoint.roll, setpoint.pitch, setpoint.z


def _largest_weight(largest, norms):
    """Return the largest |observer weight| so far: inf once a tick's turned non-finite."""
    if not norms:
        return largest
    value = norms['max_abs']
    return max(largest, value) if math.isfinite(value) else math.inf


def _tracking_error(row):
    """Return the norm [m] of a row's position error (true minus reference position)."""
    error = row[1:4] - row[4:7]
    return math.sqrt(float(error @ error))
