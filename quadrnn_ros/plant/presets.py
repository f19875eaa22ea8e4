"""Named sets of sim-parameter overrides (flat names of :data:`autopilot_params.PARAMETERS`).

:data:`REALISTIC_M100` describes a real Matrice 100 flying outdoors: a lagging attitude loop,
motor lag, rotor and quadratic drag, link latency, a wandering GNSS position and a thrust map
that does not quite match the controller's. Each value says where it comes from: measured or
published (with the source) or our guess. It is the sim node's default plant (its ``plant``
parameter, :data:`PLANTS`); the core's own defaults stay the ideal vehicle, so ROS-free callers
pass the preset explicitly (:func:`realistic_params`, to
:func:`~quadrnn_ros.plant.autopilot_config.config_from_params`).
Wind is not part of it: scenarios set their own.
"""

from quadrnn_ros.plant.autopilot_params import default_params, validate_params

#: The controller's thrust map slope [%/N] (:class:`quadrnn_ros.common.dji.ThrustMap`).
_CONTROLLER_THRUST_SLOPE = 0.7389

#: A real M100 outdoors (flat sim-parameter overrides; everything else keeps its default).
REALISTIC_M100 = {
    # Inner attitude loop: second order per Euler angle, roll and pitch as identified on the
    # real M100 logs flown unscaled (`make validate`, docs/results.md: exp03 and exp04, wn
    # 10.7-11.9 rad/s, damping 0.79-0.88, gain 0.95-0.99, 94-100 ms from command to IMU, fit
    # 90.6-97 %); yaw wn 4.0 rad/s as ETH Zurich identified it (mav_dji_ros_interface).
    'attitude_emulation': 'second_order',
    'attitude.natural_frequency': [11.5, 11.5, 4.0],
    'attitude.damping': [0.84, 0.84, 1.0],
    # Steady-state gain: the logs' 0.97 on roll and pitch (ETH measured ~1.1 on their M100:
    # the matrix flies both). Yaw: 1.0 (an angle command must be reached).
    'attitude.gain': [0.97, 0.97, 1.0],
    # Command transport delay before the inner loop: the logs' 100 ms from command to IMU,
    # less the telemetry latency below (30 ms), so 70 ms.
    'attitude.delay': 0.07,
    # Rotor speed lag of 13-inch props on the M100's E-series ESCs: our guess, 30 ms (the
    # usual range for 2-3 kg multirotors is 20-50 ms).
    'motor.time_constant': 0.03,
    # Rotor (induced) drag, linear model of Faessler et al. 2018 / Kai et al. 2017: our guess,
    # scaled so that at hover (4 rotors at ~500 rad/s, sum 2000 rad/s) it gives 0.4 N per
    # m/s of airspeed in the rotor plane, the typical size for a 2.4 kg quadrotor.
    'drag.rotor_coefficient': 2.0e-4,
    # Parasitic drag 0.5 rho Cd A: our guess, rho 1.225 kg/m^3, Cd ~1.1, frontal area
    # ~0.07 m^2 (body, battery, gear), top area ~0.1 m^2 -> 0.05 / 0.05 / 0.07 N s^2/m^2.
    'drag.quadratic': [0.05, 0.05, 0.07],
    # Telemetry link latency: 20-40 ms is what a real Onboard-SDK link shows; we take 30 ms.
    'telemetry.latency': 0.03,
    # Fused GNSS/IMU local position: our guess, 2.5 cm standard deviation wandering with a
    # 1.5 s correlation time (not white: GNSS errors drift).
    'local_position.noise': 0.025,
    'local_position.noise_correlation_time': 1.5,
    # Fused velocity and attitude: our guesses, white.
    'velocity.noise': 0.02,
    'attitude.noise': 0.003,
    # IMU specific force: our guess, 0.3 m/s^2 white per axis (a MEMS accelerometer on a
    # vibrating airframe after the flight controller's own filtering; raw it reads 0.5-2).
    'imu.accel_noise': 0.3,
    # Thrust map 10 % off: the autopilot's slope is 1.1 x the controller's 0.7389 %/N, so a
    # percent gives 1/1.1 = 91 % of the thrust the controller expects. Our choice of sign: the
    # weaker vehicle is the harder case (it sinks on the feed-forward, and the thrust headroom
    # for tilted flight and gusts shrinks), as with a sagging battery or a heavier airframe.
    'thrust_map.slope': round(_CONTROLLER_THRUST_SLOPE * 1.1, 5),
}

#: ETH Zurich's identification of an M100's attitude loop (mav_dji_ros_interface: roll/pitch
#: wn 7.07 rad/s, damping 1.0, gain ~1.1, yaw 4.0 rad/s) with our guess of 20 ms of command
#: delay: the realistic preset's inner loop before the real logs were identified (flat
#: overrides of :data:`REALISTIC_M100`). The log replay flies it; grid A of the robustness
#: matrix takes its damping and gain, its last cells its natural frequency.
ETH_ATTITUDE_LOOP = {
    'attitude.natural_frequency': [7.07, 7.07, 4.0],
    'attitude.damping': [1.0, 1.0, 1.0],
    'attitude.gain': [1.1, 1.1, 1.0],
    'attitude.delay': 0.02,
}

#: The sim node's plants (its ``plant`` parameter): name -> overrides of the core's defaults.
#: 'ideal' is the core's defaults: the paper's attitude law as the inner loop, perfect sensors,
#: no latency, lag or drag, the thrust map the controller assumes.
PLANTS = {'realistic': REALISTIC_M100, 'ideal': {}}
#: The plant of a sim node that is not told otherwise.
DEFAULT_PLANT = 'realistic'


def plant_params(plant=DEFAULT_PLANT):
    """Return a fresh dict of every setting's default on the named plant (a :data:`PLANTS` key).

    Raises:
        ValueError: for an unknown plant name.
    """
    if plant not in PLANTS:
        raise ValueError(f'plant must be one of {list(PLANTS)}, got {plant!r}')
    params = default_params()
    params.update({name: (list(value) if isinstance(value, list) else value)
                   for name, value in PLANTS[plant].items()})
    return params


def realistic_params(overrides=None, **more):
    """Return a new flat dict: :data:`REALISTIC_M100` updated with the given overrides.

    Args:
        overrides: optional mapping of flat parameter names to values.
        **more: further overrides; ``__`` in a keyword stands for ``.`` (``attitude__delay``
            for ``attitude.delay``).

    Raises:
        ValueError: for an unknown parameter name or an invalid value (named).
    """
    params = {name: (list(value) if isinstance(value, list) else value)
              for name, value in REALISTIC_M100.items()}
    changes = dict(overrides or {})
    changes.update({key.replace('__', '.'): value for key, value in more.items()})
    for name, value in changes.items():
        params[name] = list(value) if isinstance(value, (list, tuple)) else value
    validate_params(params)
    return params
