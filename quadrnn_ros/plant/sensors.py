"""Telemetry channels of the simulated M100: sampling, noise, drops, latency and sensor faults.

ROS-free and clock-free: time counts integer physics ticks, so sampling never drifts and every
run is reproducible from its seeds. A :class:`TelemetryChannel` stands for one dji_sdk topic: it
samples the vehicle every ``period_ticks`` ticks, then drops a sample (``drop_probability``, or
inside a blackout), holds it (freeze), replaces it by NaN (burst), adds noise (white, or
Gauss-Markov with ``noise_correlation_time``; units :data:`NOISE_UNITS`) and delays it by
``latency + U(0, jitter)`` in order. Each channel draws from its own generator, the same numbers
whatever the configuration, so noise on one topic does not change the drops of another.

Payloads are dicts of named float tuples (:data:`FIELDS`, ENU world / FLU body).
docs/interfaces.md, 'Telemetry imperfections and faults'.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.checks import finite_number as _finite
from quadrnn_ros.common.rotations import euler_to_quaternion

#: The telemetry topics of the M100 that the sim publishes (short names, see TOPIC_NAMES).
TELEMETRY_TOPICS = ('attitude', 'imu', 'local_position', 'velocity', 'height_above_takeoff',
                    'flight_status')
#: Fault topic meaning every telemetry topic.
ALL_TOPICS = 'all'
#: The sim's own truth channel (no noise, no delay, no faults).
GROUND_TRUTH = 'ground_truth'

#: Short name -> ROS topic name.
TOPIC_NAMES = {
    'attitude': dji.TOPIC_ATTITUDE,
    'imu': dji.TOPIC_IMU,
    'local_position': dji.TOPIC_LOCAL_POSITION,
    'velocity': dji.TOPIC_VELOCITY,
    'height_above_takeoff': dji.TOPIC_HEIGHT,
    'flight_status': dji.TOPIC_FLIGHT_STATUS,
    GROUND_TRUTH: dji.TOPIC_SIM_GROUND_TRUTH,
}

#: Short name -> M100 broadcast rate [Hz].
RATES_HZ = {
    'attitude': dji.RATE_ATTITUDE_HZ,
    'imu': dji.RATE_IMU_HZ,
    'local_position': dji.RATE_LOCAL_POSITION_HZ,
    'velocity': dji.RATE_VELOCITY_HZ,
    'height_above_takeoff': dji.RATE_HEIGHT_HZ,
    'flight_status': dji.RATE_FLIGHT_STATUS_HZ,
}

#: Short name -> payload fields (name, size) of its samples:
#: quaternion (x, y, z, w) body FLU -> world ENU; angular_velocity (p, q, r) [rad/s] body FLU;
#: linear_acceleration [m/s^2] body FLU, specific force (reads +g on z at hover, as an IMU);
#: position [m] ENU; velocity [m/s] ENU; height [m] above the take-off point (z = 0);
#: status: M100 flight status code. Ground truth: position, velocity (ENU), euler (roll,
#: pitch, yaw) [rad], euler_rate [rad/s], wind [m/s] ENU, inputs (u1 [N], u2, u3, u4 [N m]).
FIELDS = {
    'attitude': (('quaternion', 4),),
    'imu': (('quaternion', 4), ('angular_velocity', 3), ('linear_acceleration', 3)),
    'local_position': (('position', 3),),
    'velocity': (('velocity', 3),),
    'height_above_takeoff': (('height', 1),),
    'flight_status': (('status', 1),),
    GROUND_TRUTH: (('position', 3), ('velocity', 3), ('euler', 3), ('euler_rate', 3),
                   ('wind', 3), ('inputs', 4)),
}

#: What the ``noise`` of each channel is the standard deviation of.
NOISE_UNITS = {
    'attitude': 'rad, added to each Euler angle before the quaternion is formed',
    'imu': 'rad/s, added to each body rate (the accelerometer has accel_noise [m/s^2])',
    'local_position': 'm, per ENU axis',
    'velocity': 'm/s, per ENU axis',
    'height_above_takeoff': 'm',
    'flight_status': 'unused (a status code carries no noise)',
}

# Random numbers drawn per sample: drop, delay, then up to 6 normals (imu: 3 gyro + 3 accel).
_NORMALS_PER_SAMPLE = 6


def _non_negative(name, value):
    """Return ``value`` as a finite float >= 0 or raise ValueError naming ``name``."""
    value = _finite(name, value)
    if value < 0.0:
        raise ValueError(f'{name} must be >= 0, got {value}')
    return value


@dataclass(frozen=True)
class ChannelConfig:
    """Imperfections of one telemetry topic.

    Attributes:
        noise: standard deviation of the additive Gaussian noise (units per
            :data:`NOISE_UNITS`), >= 0.
        accel_noise: imu only: standard deviation on the linear acceleration [m/s^2], >= 0.
        latency: fixed delay from sampling to arrival [s], >= 0.
        jitter: extra delay drawn uniformly in [0, jitter] per sample [s], >= 0.
        drop_probability: probability that a sample never arrives, in [0, 1).
        noise_correlation_time: 0 for white noise; > 0 [s] makes the noise a first-order
            Gauss-Markov process of this correlation time whose stationary standard
            deviation is ``noise`` (``accel_noise`` on the imu), >= 0.
    """

    noise: float = 0.0
    accel_noise: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    drop_probability: float = 0.0
    noise_correlation_time: float = 0.0

    def __post_init__(self):
        """Validate the fields; raise ValueError naming the offending one."""
        for name in ('noise', 'accel_noise', 'latency', 'jitter', 'noise_correlation_time'):
            object.__setattr__(self, name, _non_negative(name, getattr(self, name)))
        p = _finite('drop_probability', self.drop_probability)
        if not 0.0 <= p < 1.0:
            raise ValueError(f'drop_probability must be in [0, 1), got {p}')
        object.__setattr__(self, 'drop_probability', p)


@dataclass(frozen=True)
class FaultWindow:
    """A time window [start, start + duration) of simulated time [s] on one topic.

    Attributes:
        topic: short telemetry topic name (:data:`TELEMETRY_TOPICS`), ``'all'`` for every
            telemetry topic, or '' for none.
        start: window start [s] of simulated time.
        duration: window length [s], >= 0 (inf: until the end of the run).
    """

    topic: str = ''
    start: float = 0.0
    duration: float = 0.0

    def __post_init__(self):
        """Validate the fields; raise ValueError naming the offending one."""
        if self.topic not in ('', ALL_TOPICS) + TELEMETRY_TOPICS:
            raise ValueError(f'fault topic must be one of {list(TELEMETRY_TOPICS)}, '
                             f'{ALL_TOPICS!r} or empty, got {self.topic!r}')
        object.__setattr__(self, 'start', _finite('start', self.start))
        duration = float(self.duration)
        if math.isnan(duration) or duration < 0.0:
            raise ValueError(f'duration must be >= 0 s, got {self.duration!r}')
        object.__setattr__(self, 'duration', duration)

    @property
    def active(self):
        """True if this window can ever apply (a topic and a positive duration)."""
        return bool(self.topic) and self.duration > 0.0

    def contains(self, t):
        """Return True if simulated time ``t`` [s] lies inside the window."""
        return self.active and self.start - 1e-9 <= t < self.start + self.duration - 1e-9

    def applies_to(self, topic):
        """Return True if this window concerns telemetry ``topic`` (short name)."""
        return self.topic in (topic, ALL_TOPICS) and topic in TELEMETRY_TOPICS


class TelemetrySample(NamedTuple):
    """One sample of one topic, ready to publish.

    Attributes:
        topic: short topic name.
        sample_time: simulated time [s] at which the vehicle was measured.
        arrival_time: simulated time [s] at which it reaches the companion computer (what
            dji_sdk stamps its messages with).
        data: field name -> tuple of floats (see :data:`FIELDS`).
    """

    topic: str
    sample_time: float
    arrival_time: float
    data: dict


class TelemetryChannel:
    """Sampling schedule and imperfections of one topic (see the module docstring)."""

    def __init__(self, topic, period_ticks, dt, config=None, seed=0, index=0):
        """Create the channel.

        Args:
            topic: short name (:data:`FIELDS` key).
            period_ticks: sampling period in physics ticks (>= 1).
            dt: physics tick [s].
            config: :class:`ChannelConfig` (None: a perfect channel).
            seed: run seed (int >= 0); with ``index`` it seeds this channel's generator.
            index: channel index, to give each channel its own random stream.
        """
        if topic not in FIELDS:
            raise ValueError(f'unknown telemetry topic {topic!r}')
        if isinstance(period_ticks, bool) or int(period_ticks) != period_ticks \
                or period_ticks < 1:
            raise ValueError(f'period_ticks must be an integer >= 1, got {period_ticks!r}')
        self.topic = topic
        self.period_ticks = int(period_ticks)
        self.dt = float(dt)
        self.config = config if config is not None else ChannelConfig()
        self._rng = np.random.default_rng([int(seed), int(index)])
        self.nan_window = FaultWindow()
        self.freeze_window = FaultWindow()
        self.blackout_window = FaultWindow()
        self._frozen = None
        self._markov = None
        self._queue = deque()
        self._last_arrival = -1
        self.next_tick = 0
        self.sampled = 0
        self.dropped = 0
        self._draw()

    def configure(self, config=None, nan_window=None, freeze_window=None,
                  blackout_window=None):
        """Change the imperfections from the next sample on (None keeps the current one)."""
        if config is not None:
            if config.noise_correlation_time != self.config.noise_correlation_time:
                self._markov = None
            self.config = config
        if blackout_window is not None:
            self.blackout_window = blackout_window
        if nan_window is not None:
            self.nan_window = nan_window
        if freeze_window is not None:
            self.freeze_window = freeze_window
            self._frozen = None

    def _draw(self):
        """Draw the fate of the next sample: dropped?, delay [ticks], noise normals."""
        uniforms = self._rng.random(2)
        self._normals = self._rng.standard_normal(_NORMALS_PER_SAMPLE)
        cfg = self.config
        self._next_dropped = bool(uniforms[0] < cfg.drop_probability)
        delay = cfg.latency + cfg.jitter * float(uniforms[1])
        self._next_delay = int(round(delay / self.dt))

    def next_arrival_tick(self):
        """Return the earliest tick at which a sample of this channel can arrive (int)."""
        if self._next_dropped:
            tick = self.next_tick
        else:
            tick = max(self.next_tick + self._next_delay, self._last_arrival)
        queue = self._queue
        return min(queue[0][0], tick) if queue else tick

    def sample(self, tick, data):
        """Take the sample due at ``tick`` (== :attr:`next_tick`) from clean ``data``."""
        t = tick * self.dt
        self.next_tick = tick + self.period_ticks
        self.sampled += 1
        dropped, delay, normals = self._next_dropped, self._next_delay, self._normals
        self._draw()
        tau = self.config.noise_correlation_time
        if tau > 0.0:
            normals = self._correlated(normals, tau)
        if self.freeze_window.contains(t):
            if self._frozen is None:
                self._frozen = self._finish(data, normals)
            data = self._frozen
        else:
            self._frozen = None
            data = self._finish(data, normals)
            if self.nan_window.contains(t):
                data = _nan_like(data)
        arrival = max(tick + delay, self._last_arrival)
        if dropped or self.blackout_window.contains(arrival * self.dt):
            self.dropped += 1
            return
        self._last_arrival = arrival
        self._queue.append((arrival, t, data))

    def _correlated(self, normals, tau):
        """Advance the unit-variance Gauss-Markov state by one period with fresh ``normals``."""
        if self._markov is None:
            self._markov = np.array(normals, dtype=float)
        else:
            a = math.exp(-self.period_ticks * self.dt / tau)
            self._markov = a * self._markov + math.sqrt(1.0 - a * a) * normals
        return self._markov

    def _finish(self, data, normals):
        """Return the published payload of clean ``data`` with this channel's noise added.

        The attitude channel gets ``euler`` (roll, pitch, yaw) [rad] and publishes the
        quaternion (x, y, z, w) of the noisy angles; other payloads keep their fields.
        """
        cfg = self.config
        topic = self.topic
        if topic == 'attitude':
            roll, pitch, yaw = data['euler']
            if cfg.noise > 0.0:
                roll += cfg.noise * normals[0]
                pitch += cfg.noise * normals[1]
                yaw += cfg.noise * normals[2]
            return {'quaternion': _quaternion(roll, pitch, yaw)}
        if cfg.noise == 0.0 and cfg.accel_noise == 0.0:
            return data
        out = dict(data)
        if topic == 'imu':
            out['angular_velocity'] = tuple(
                v + cfg.noise * n for v, n in zip(data['angular_velocity'], normals[0:3]))
            out['linear_acceleration'] = tuple(
                v + cfg.accel_noise * n
                for v, n in zip(data['linear_acceleration'], normals[3:6]))
        elif topic in ('local_position', 'velocity', 'height_above_takeoff'):
            name = FIELDS[topic][0][0]
            out[name] = tuple(v + cfg.noise * n for v, n in zip(data[name], normals))
        return out

    def pop(self, tick):
        """Remove and return ``(arrival_tick, sample_time, data)`` items arrived by ``tick``."""
        out = []
        queue = self._queue
        while queue and queue[0][0] <= tick:
            out.append(queue.popleft())
        return out

    @property
    def pending(self):
        """Number of samples taken but not yet arrived."""
        return len(self._queue)


def _quaternion(roll, pitch, yaw):
    """Return the quaternion (x, y, z, w) of ZYX Euler angles [rad] (body FLU -> world ENU)."""
    return tuple(float(v) for v in euler_to_quaternion(roll, pitch, yaw))


def _nan_like(data):
    """Return a copy of a payload with every float field replaced by NaN (status kept)."""
    nan = math.nan
    return {name: (values if name == 'status' else tuple(nan for _ in values))
            for name, values in data.items()}
