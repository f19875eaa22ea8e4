"""The emulated M100's telemetry: what its sensors read of the true state, and when it arrives.

ROS-free and clock-free. :func:`measurements` turns the true state into the payload of every
channel (:data:`~quadrnn_ros.plant.sensors.FIELDS`: attitude quaternion, IMU body rates and
specific force, position, velocity, height, flight status, and the ground truth);
:class:`Telemetry` holds one :class:`~quadrnn_ros.plant.sensors.TelemetryChannel` per topic at
the M100 rates (plus the ground truth at ``ground_truth_period``), applies the configured
imperfections and sensor faults, and hands out what has arrived.
"""

import math

from quadrnn_ros.common.rotations import euler_rates_to_body_rates, euler_to_quaternion
from quadrnn_ros.common.state import PITCH, POS, RATE, ROLL, VEL, YAW
from quadrnn_ros.plant import sensors


def measurements(x, acceleration, gravity, status, wind, inputs):
    """Return {topic: payload} of every channel for the true state.

    Args:
        x: the state vector (:mod:`quadrnn_ros.common.state` layout).
        acceleration: (3,) true acceleration [m/s^2] ENU.
        gravity: [m/s^2] (the IMU reads the specific force, +g on z at hover).
        status: the flight status to report.
        wind: (3,) wind [m/s] ENU applied over the last tick.
        inputs: (u1 [N], u2, u3, u4 [N m]) applied over the last tick.
    """
    roll, pitch, yaw = float(x[ROLL]), float(x[PITCH]), float(x[YAW])
    position = tuple(float(v) for v in x[POS])
    velocity = tuple(float(v) for v in x[VEL])
    rates = tuple(float(v) for v in x[RATE])
    quaternion = tuple(float(v) for v in euler_to_quaternion(roll, pitch, yaw))
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # Specific force (a - g_vec) with g_vec = (0, 0, -G), rotated world -> body (R^T).
    fx, fy = float(acceleration[0]), float(acceleration[1])
    fz = float(acceleration[2]) + gravity
    specific = (
        cy * cp * fx + sy * cp * fy - sp * fz,
        (cy * sp * sr - sy * cr) * fx + (sy * sp * sr + cy * cr) * fy + cp * sr * fz,
        (cy * sp * cr + sy * sr) * fx + (sy * sp * cr - cy * sr) * fy + cp * cr * fz,
    )
    return {
        'attitude': {'euler': (roll, pitch, yaw)},
        'imu': {'quaternion': quaternion,
                'angular_velocity': tuple(
                    float(v) for v in euler_rates_to_body_rates(roll, pitch, rates)),
                'linear_acceleration': specific},
        'local_position': {'position': position},
        'velocity': {'velocity': velocity},
        'height_above_takeoff': {'height': (position[2],)},
        'flight_status': {'status': (status,)},
        sensors.GROUND_TRUTH: {
            'position': position, 'velocity': velocity, 'euler': (roll, pitch, yaw),
            'euler_rate': rates, 'wind': tuple(float(v) for v in wind),
            'inputs': tuple(float(v) for v in inputs)},
    }


class Telemetry:
    """The telemetry channels of one vehicle, on the physics tick grid.

    Args:
        config: the :class:`~quadrnn_ros.plant.autopilot_config.AutopilotConfig` (seed,
            ground-truth period, channel settings and sensor faults).
        dt: physics tick [s].
    """

    def __init__(self, config, dt):
        """Build a channel per telemetry topic and the ground truth, configured by ``config``."""
        self.dt = dt
        self.channels = []
        topics = sensors.TELEMETRY_TOPICS + (sensors.GROUND_TRUTH,)
        for index, topic in enumerate(topics):
            period = (config.ground_truth_period if topic == sensors.GROUND_TRUTH
                      else 1.0 / sensors.RATES_HZ[topic])
            self.channels.append(sensors.TelemetryChannel(
                topic, int(round(period / dt)), dt, config.channel(topic),
                seed=config.seed, index=100 + index))
        self.configure(config)
        #: The next tick at which a channel takes a sample.
        self.next_sample_tick = 0

    def configure(self, config):
        """Apply the channel settings and sensor-fault windows of ``config`` (not to the truth)."""
        faults = config.faults
        for channel in self.channels:
            if channel.topic == sensors.GROUND_TRUTH:
                continue
            windows = [window if window.applies_to(channel.topic) else sensors.FaultWindow()
                       for window in (faults.nan, faults.freeze, faults.blackout)]
            channel.configure(config.channel(channel.topic), *windows)

    def sample(self, tick, measure):
        """Take every channel's sample due at ``tick``; ``measure()`` returns the payloads.

        ``measure`` is called once, and only if a sample is due.
        """
        data = None
        for channel in self.channels:
            if channel.next_tick != tick:
                continue
            if data is None:
                data = measure()
            channel.sample(tick, data[channel.topic])
        self.next_sample_tick = min(channel.next_tick for channel in self.channels)

    def pop(self, tick):
        """Return the :class:`~quadrnn_ros.plant.sensors.TelemetrySample` s arrived by ``tick``.

        Ordered by arrival time, then in the order of :data:`sensors.TELEMETRY_TOPICS` with the
        ground truth last.
        """
        dt = self.dt
        out = []
        for channel in self.channels:
            for arrival, sample_time, data in channel.pop(tick):
                out.append(sensors.TelemetrySample(channel.topic, sample_time, arrival * dt,
                                                   data))
        if len(out) > 1:
            out.sort(key=lambda s: s.arrival_time)
        return out

    def next_event_tick(self):
        """Return the next tick at which telemetry arrives or a sample is taken."""
        return min(channel.next_arrival_tick() for channel in self.channels)

    def counts(self):
        """Return {topic: (sampled, dropped, pending)} for every channel."""
        return {c.topic: (c.sampled, c.dropped, c.pending) for c in self.channels}
