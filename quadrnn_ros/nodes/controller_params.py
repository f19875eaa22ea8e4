"""The controller node's parameter schema and builders, ROS-free.

:data:`PARAMETERS` is the one table of the node's ROS parameters (name -> default, description,
range, read-only); its defaults are the core's (:class:`~quadrnn_ros.control.supervisor_config.
SupervisorConfig`), written once there. The builders turn a mapping of parameter values into
the supervisor and the controller's nominal vehicle, raising ValueError with a one-line reason;
the node, the ROS-free loop (:mod:`quadrnn_ros.tools.flight`) and the tests all use them.
"""

import math

from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.control import envelope
from quadrnn_ros.control.backstepping import PositionGains
from quadrnn_ros.control.geofence import FenceConfig
from quadrnn_ros.control.guards import GuardConfig
from quadrnn_ros.control.rnn import RNNConfig
from quadrnn_ros.control.supervisor import OffboardSupervisor
from quadrnn_ros.control.supervisor_config import CONTROLLER_KINDS, SupervisorConfig

_D = SupervisorConfig()  # the defaults are the core's, written once there


def _floats(values):
    """Return a sequence of numbers as a list of Python floats (a ROS double array)."""
    return [float(value) for value in values]


def _degrees(angle):
    """Return an angle [rad] in degrees, rounded to 1e-9 deg (30.0, not 29.999999999999996)."""
    return round(math.degrees(angle), 9)


# name -> (default, description, (min, max) or None, read_only). Ranges are enforced by the
# descriptor for scalars and by the on-set callback for arrays; cross-field checks are done by
# building the supervisor's configuration (SupervisorConfig, ThrustMap, RNNConfig, PositionGains
# raise ValueError with a reason).
PARAMETERS = {
    'control_rate': (_D.control_rate,
                     'control and setpoint rate [Hz] (DJI recommends 50, its maximum)',
                     (1.0, 100.0), True),
    'controller': (_D.controller,
                   "position law: 'rnn' (adaptive, RNN observer), 'classical' (same law without "
                   "observer) or 'pid' (flight-stack baseline; k1, k2, chi unused)", None, False),
    'k1': (_floats(_D.gains.k1), 'position gain K1 [1/s] per ENU axis x, y, z', (0.01, 50.0),
           False),
    'k2': (_floats(_D.gains.k2), 'velocity-error gain K2 [1/s] per ENU axis', (0.01, 50.0), False),
    'chi': (_floats(_D.gains.chi),
            'robust gain chi [1/s] per ENU axis (rnn only)', (0.0, 50.0), False),
    'ki': (_floats(_D.gains.ki),
           'integral gain Ki [1/s^2] on the position error per ENU axis (rnn and classical; 0 = no'
           ' integrator, as in the paper)', (0.0, 50.0), False),
    'integral_limit': (_D.gains.integral_limit,
                       'anti-windup clamp [m/s] on Ki times the integral of the position error, '
                       'per axis', (0.01, 50.0), False),
    'gamma': (_floats(_D.gains.gamma),
              'per-axis scaling [-] of the RNN observer adaptation (the update laws integrate '
              'gamma * e2; 1 = the paper; rnn only)', (0.0, 100.0), False),
    'lead_time': (_floats(_D.gains.lead_time),
                  'phase lead T [s] per ENU axis on the feedback terms of the law, (1 + T s) / '
                  '(1 + lead_ratio T s), against the lag of the attitude loop (rnn and '
                  'classical; 0 = none, as in the paper)', (0.0, 2.0), False),
    'lead_ratio': (_D.gains.lead_ratio,
                   'pole-to-zero ratio [-] of the phase lead (its high-frequency gain is '
                   '1 / lead_ratio; 1 = no lead)', (0.05, 1.0), False),
    'rnn.neurons': (_D.rnn.neurons, 'hidden neurons of the RNN observer', (1, 50), False),
    'rnn.eta_v': (_D.rnn.eta_v, 'learning rate of the output weights v', (0.0, 1000.0), False),
    'rnn.eta_b': (_D.rnn.eta_b, 'learning rate of the widths b', (0.0, 100.0), False),
    'rnn.eta_c': (_D.rnn.eta_c, 'learning rate of the centres c', (0.0, 100.0), False),
    'rnn.eta_w': (_D.rnn.eta_w,
                  'learning rate of the self-feedback weights w', (0.0, 100.0), False),
    'rnn.eta_delta': (_D.rnn.eta_delta,
                      'learning rate of the robust bound Delta [1/s^2 per m/s]',
                      (0.0, 1000.0), False),
    'rnn.b_init': (_D.rnn.b_init, 'initial Gaussian width [m/s]', (0.01, 100.0), False),
    'rnn.b_min': (_D.rnn.b_min, 'floor on the widths [m/s]', (0.001, 100.0), False),
    'rnn.sigma': (_D.rnn.sigma,
                  'sigma-modification leak [1/s] (0 = paper-faithful)', (0.0, 100.0), False),
    'rnn.weight_bound': (_D.rnn.weight_bound,
                         'projection bound on every weight and on Delta', (1.0, 1.0e6), False),
    'rnn.delta_bound': (_D.rnn.delta_bound,
                        'projection bound [m/s^2] on each axis of the robust bound Delta (a '
                        'physical bound; above weight_bound it changes nothing)',
                        (0.01, 1.0e6), False),
    'rnn.init_range': (_D.rnn.init_range,
                       'initial v, c, w uniform in +-init_range', (0.0, 100.0), False),
    'rnn.seed': (_D.rnn.seed, 'seed of the initial weights', (0, 2 ** 31 - 1), False),
    'rnn.zero_output_init': (_D.rnn.zero_output_init,
                             'start the output weights v at zero, so engaging commands no tilt '
                             'from the untrained network (false: the paper, v random)',
                             None, False),
    'thrust_map.offset_percent': (_D.thrust_map.offset_percent,
                                  'thrust command at zero thrust [%]', (-100.0, 100.0), False),
    'thrust_map.slope': (_D.thrust_map.slope,
                         'thrust command per newton [%/N]', (0.001, 100.0), False),
    'thrust_map.min_percent': (_D.thrust_map.min_percent,
                               'lowest thrust command [%] (DJI advises >= 10)',
                               (0.0, 100.0), False),
    'thrust_map.max_percent': (_D.thrust_map.max_percent,
                               'highest thrust command [%]', (0.0, 100.0), False),
    'thrust_max_fraction': (_D.thrust_max_fraction,
                            "law's thrust ceiling as a fraction of the rotors' maximum",
                            (0.1, 1.0), False),
    'tilt_max_deg': (_degrees(_D.tilt_max),
                     'largest commanded tilt [deg] (DJI M100: 30-35)', (1.0, 45.0), False),
    'tilt_slew_rate': (_D.tilt_slew_rate,
                       'largest rate [rad/s] of the roll and pitch commands after enable, a brake '
                       'or reset_observer, until they meet the law (bumpless)',
                       (0.01, 100.0), False),
    'yaw_rate_max_deg': (_degrees(_D.yaw_rate_max),
                         'largest yaw-rate command [deg/s] (YAW_RATE flag only)',
                         (1.0, 300.0), False),
    'yaw_gain': (_D.yaw_gain, 'yaw-error gain [1/s] of the YAW_RATE command', (0.01, 20.0), False),
    'state_timeout': (0.0,
                      'largest state age [s] before braking; 0 = 3 control periods',
                      (0.0, 5.0), False),
    'reference_timeout': (_D.reference_timeout,
                          'reference age [s] after which its last point is held',
                          (0.01, 60.0), False),
    'max_reference_jump': (_D.max_reference_jump,
                           'reference step [m] above which the step is ramped',
                           (0.01, 100.0), False),
    'ramp_speed': (_D.ramp_speed,
                   'speed [m/s] of the ramp after enabling, resuming or a jump',
                   (0.01, 10.0), False),
    'max_position': (_D.max_position,
                     'largest plausible |position| per axis [m]', (1.0, 1.0e6), False),
    'max_speed': (_D.max_speed,
                  'largest plausible |velocity| per axis [m/s]', (0.1, 1000.0), False),
    'measurement_delay': (_D.measurement_delay,
                          'telemetry transport delay [s] the stamps do not show (dji_sdk stamps on'
                          ' reception); added to the age for the state prediction',
                          (0.0, 1.0), False),
    'acceleration_filter_gain': (_D.acceleration_filter_gain,
                                 'low-pass gain of the acceleration estimate (velocity '
                                 'differences) that predicts the state over its age; 0 = off',
                                 (0.0, 1.0), False),
    'status_timeout': (0.0,
                       'largest flight-status age [s] (it only gates engagement); 0 = the larger '
                       'of 0.5 s and state_timeout', (0.0, 10.0), False),
    'frozen_timeout': (_D.frozen_timeout,
                       'how long [s] position, velocity or attitude may repeat exactly while '
                       'moving before it counts as a stuck sensor (brake); 0 = off',
                       (0.0, 10.0), False),
    'max_state_tilt_deg': (_degrees(_D.max_state_tilt),
                           'largest plausible measured tilt [deg]; a larger one (e.g. upside down)'
                           ' is invalid state (brake); >= tilt_max_deg', (1.0, 180.0), False),
    'min_toggle_interval': (_D.min_toggle_interval,
                            'shortest time [s, node clock] between two accepted enable/disable '
                            'changes; 0 = no limit', (0.0, 60.0), False),
    'min_reset_interval': (_D.min_reset_interval,
                           'shortest time [s, node clock] between two accepted ~/reset_observer '
                           'calls; 0 = no limit', (0.0, 60.0), False),
    'allow_unvalidated_gains': (False,
                                'accept gains and learning rates outside the validated region '
                                '(docs/safety.md) with a warning instead of refusing; launch '
                                'time only (read-only)', None, True),
    'setpoint_flag': (_D.flag,
                      'dji_sdk flag; must be HORIZONTAL_ANGLE | VERTICAL_THRUST (0x22 default: + '
                      'YAW_ANGLE | HORIZONTAL_BODY)', (0, 255), False),
    'require_in_air': (_D.require_in_air,
                       'publish only while /dji_sdk/flight_status is 3 (in air)', None, False),
    'warm_start': (_D.warm_start,
                   'rnn: on the first engagement from a hover start the robust term at the '
                   'horizontal disturbance the measured tilt holds against (false: at zero, the '
                   "paper's)", None, False),
    'thrust_estimate_time_constant': (
        _D.thrust_estimate_time_constant,
        'time constant [s] of the thrust-effectiveness estimate from /dji_sdk/imu specific force '
        "(the law's thrust is divided by it, every law); 0 = off (the paper's)",
        (0.0, 10.0), False),
    'adaptation_lag_reference': (
        _D.adaptation_lag_reference,
        'rnn: attitude-loop lag [s] up to which the horizontal adaptation runs at the gamma '
        'rate; above it the rate falls with the cube of the lag measured in flight (to half '
        'at least); 0 = off', (0.0, 2.0), False),
    'reference_lead_rate': (
        _D.reference_lead_rate,
        'rnn: learning rate [1/s] of the adaptive lead on the reference jerk for a lagging '
        'attitude loop (docs/method.md); 0 = off (as in the paper); classical and pid ignore it',
        (0.0, 1.0), False),
    'observer_training': (
        _D.observer_training,
        "rnn: what the position observer learns from: 'residual' (input the velocity, trained "
        'on the acceleration the IMU measures beyond the model; docs/method.md) or '
        "'error' (the paper's: input and training signal e2)", None, False),
    'gain_schedule_max': (
        _D.gain_schedule_max,
        'rnn: largest factor [-] on the horizontal k1, k2 for an attitude loop measured faster '
        'than adaptation_lag_reference (the factor is that lag over the measured one); 1 = off',
        (1.0, 2.5), False),
    'auto_enable': (False,
                    'enable at start (for sim-in-the-loop); else call ~/enable', None, True),
    'use_odometry': (False,
                     'read position, velocity, attitude and rates from odometry_topic '
                     '(nav_msgs/Odometry, REP-105) instead of the dji_sdk topics', None, True),
    'odometry_topic': (dji.TOPIC_ODOMETRY,
                       'Odometry topic used when use_odometry is true', None, True),
    'vehicle': ('m100', "vehicle parameter set: 'm100', 'literature' or a YAML path", None, True),
    'model_error': (0.0,
                    "relative error of the controller's m, J, damping against the vehicle (-0.2: "
                    'nominal 20 % below it)', (-0.9, 1.0), True),
    # The geofence and the guards (docs/safety.md): launch time only, like every safety switch.
    'geofence.enabled': (_D.fence.enabled, 'clamp references into the geofence and hold or '
                         'brake a vehicle outside it', None, True),
    'geofence.ceiling': (_D.fence.ceiling, 'highest reference ENU z [m] (our first-flight '
                         'default)', (0.5, 500.0), True),
    'geofence.floor': (_D.fence.floor, 'lowest reference ENU z [m] while the controller flies '
                       "(DJI's take-off and landing are not ours)", (-10.0, 100.0), True),
    'geofence.radius': (_D.fence.radius, 'largest horizontal reference distance [m] from the '
                        'local reference', (0.5, 5000.0), True),
    'geofence.hold_margin': (_D.fence.hold_margin, 'a vehicle this far [m] outside the fence '
                             'holds at the nearest point inside', (0.05, 100.0), True),
    'geofence.runaway_margin': (_D.fence.runaway_margin, 'a vehicle this far [m] outside the '
                                "fence is a runaway (DJI's brake, latched)", (0.1, 200.0), True),
    'guards.frame_jump': (_D.guards.frame_jump, 'position step [m] beyond the measured velocity '
                          'that is a local-frame reset (hold in the new frame); 0 = off',
                          (0.0, 100.0), True),
    'guards.max_position_error': (_D.guards.max_position_error, 'position error [m] that is a '
                                  'runaway after guards.runaway_time; 0 = off', (0.0, 100.0),
                                  True),
    'guards.max_climb_error': (_D.guards.max_climb_error, 'vertical velocity error [m/s] that '
                               'is a runaway after guards.runaway_time; 0 = off', (0.0, 50.0),
                               True),
    'guards.runaway_time': (_D.guards.runaway_time, 'how long [s] an error must exceed its '
                            'bound to be a runaway', (0.0, 5.0), True),
}


def check_array_ranges(values):
    """Return the reason an array parameter is out of range or mis-sized, or None."""
    for name, (_, _, value_range, _) in PARAMETERS.items():
        if not isinstance(PARAMETERS[name][0], list) or name not in values:
            continue
        array = list(values[name])
        if len(array) != 3:
            return f'{name} must have 3 entries (x, y, z), got {len(array)}'
        low, high = value_range
        for value in array:
            if not (math.isfinite(value) and low <= value <= high):
                return f'{name} entries must be in [{low}, {high}], got {array}'
    return None


def build_supervisor_config(values):
    """Return the SupervisorConfig of a mapping of parameter values (raises ValueError)."""
    reason = check_array_ranges(values)
    if reason is not None:
        raise ValueError(reason)
    if values['controller'] not in CONTROLLER_KINDS:
        raise ValueError(f'controller must be one of {CONTROLLER_KINDS}, got '
                         f"{values['controller']!r}")
    rnn = RNNConfig(**{key: values['rnn.' + key] for key in (
        'neurons', 'eta_v', 'eta_b', 'eta_c', 'eta_w', 'eta_delta', 'b_init', 'b_min', 'sigma',
        'weight_bound', 'delta_bound', 'init_range', 'seed', 'zero_output_init')})
    thrust_map = dji.ThrustMap(**{key: values['thrust_map.' + key] for key in (
        'offset_percent', 'slope', 'min_percent', 'max_percent')})
    timeout = values['state_timeout']
    return SupervisorConfig(
        control_rate=values['control_rate'], controller=values['controller'],
        gains=PositionGains(k1=tuple(values['k1']), k2=tuple(values['k2']),
                            chi=tuple(values['chi']), ki=tuple(values['ki']),
                            integral_limit=values['integral_limit'],
                            gamma=tuple(values['gamma']),
                            lead_time=tuple(values['lead_time']),
                            lead_ratio=values['lead_ratio']),
        rnn=rnn, thrust_map=thrust_map, tilt_max=math.radians(values['tilt_max_deg']),
        thrust_max_fraction=values['thrust_max_fraction'],
        yaw_rate_max=math.radians(values['yaw_rate_max_deg']), yaw_gain=values['yaw_gain'],
        state_timeout=timeout if timeout > 0.0 else None,
        reference_timeout=values['reference_timeout'],
        max_reference_jump=values['max_reference_jump'], ramp_speed=values['ramp_speed'],
        require_in_air=values['require_in_air'], warm_start=values['warm_start'],
        thrust_estimate_time_constant=values['thrust_estimate_time_constant'],
        adaptation_lag_reference=values['adaptation_lag_reference'],
        reference_lead_rate=values['reference_lead_rate'],
        observer_training=values['observer_training'],
        gain_schedule_max=values['gain_schedule_max'],
        flag=values['setpoint_flag'],
        max_position=values['max_position'], max_speed=values['max_speed'],
        measurement_delay=values['measurement_delay'],
        acceleration_filter_gain=values['acceleration_filter_gain'],
        frozen_timeout=values['frozen_timeout'], tilt_slew_rate=values['tilt_slew_rate'],
        status_timeout=values['status_timeout'] if values['status_timeout'] > 0.0 else None,
        max_state_tilt=math.radians(values['max_state_tilt_deg']),
        min_toggle_interval=values['min_toggle_interval'],
        min_reset_interval=values['min_reset_interval'],
        fence=FenceConfig(**{key: values['geofence.' + key] for key in (
            'enabled', 'ceiling', 'floor', 'radius', 'hold_margin', 'runaway_margin')}),
        guards=GuardConfig(**{key: values['guards.' + key] for key in (
            'frame_jump', 'max_position_error', 'max_climb_error', 'runaway_time')}))


def build_supervisor(values, nominal):
    """Return (OffboardSupervisor, warning or None) of parameter values inside the envelope.

    Raises ValueError with a one-line reason for a configuration outside the flight envelope
    (:mod:`quadrnn_ros.control.envelope`: thrust range around hover, validated gains).
    """
    supervisor = OffboardSupervisor(nominal, build_supervisor_config(values))
    refusal, warning = envelope.gains_problem(values, values['controller'],
                                              values['allow_unvalidated_gains'])
    if refusal is not None:
        raise ValueError(refusal)
    return supervisor, warning


def build_nominal(values):
    """Return the controller's nominal vehicle: the vehicle scaled by model_error (m, J, rho)."""
    error = values['model_error']
    return load_vehicle(values['vehicle']).scaled(error, error, error)
