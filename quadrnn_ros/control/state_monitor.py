"""The state monitor of the offboard supervisor: whether the measured state is fit to fly on.

:class:`StateMonitor` checks each tick's measurements (a
:class:`~quadrnn_ros.control.supervisor.Sample` each, stamped [s] on the tick's clock): present,
finite, plausible, fresh, not a stuck sensor (a value repeated while the vehicle moves), and
predicts position and velocity over their age plus the known ``measurement_delay``. It keeps
the repeat records and the acceleration estimate; it never decides a mode (the supervisor
does). Frames: ENU world, ZYX Euler angles.
"""

import math

import numpy as np

#: Stamps within this many seconds of the timeout count as at the timeout (float rounding).
STAMP_TOLERANCE = 1e-6
#: Bound [m/s^2] of the acceleration estimate used to predict the state over its age.
MAX_ESTIMATED_ACCELERATION = 20.0
#: Relative tolerance of the tilt checks: the Joy axes are float32, so an angle at the limit
#: may come back one float32 rounding above it.
FLOAT32_TOLERANCE = 4.0 * float(np.finfo(np.float32).eps)

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


def norm3(vector):
    """Euclidean norm of a (3,) array."""
    return math.sqrt(float(vector @ vector))


def finite_vector3(value):
    """Return value as a float (3,) array, or None if it is not 3 finite numbers."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.shape != (3,) or not np.isfinite(arr).all():
        return None
    return arr


def finite_stamp(sample):
    """Return the finite stamp [s] of a Sample, or None."""
    try:
        stamp = float(sample.stamp)
    except (TypeError, ValueError, AttributeError):
        return None
    return stamp if math.isfinite(stamp) else None


class _Repeat:
    """How long one sensor has repeated its value: stamps [s] and durations [s]."""

    __slots__ = ('value', 'last', 'checked', 'moving', 'rest', 'stuck')

    def __init__(self, value, first, last):
        self.value = value          # the repeated value (tuple)
        self.last = last            # stamp of the newest sample with it
        self.checked = first        # stamp up to which the tick's check has counted
        self.moving = 0.0           # time it repeated while the vehicle moved
        self.rest = 0.0             # time it repeated at rest since it was last suspect
        self.stuck = False          # latched stuck


class StateMonitor:
    """Checks and predicts the measured state for :class:`OffboardSupervisor` (see module).

    Args:
        config: the supervisor's :class:`~quadrnn_ros.control.supervisor.SupervisorConfig`
            (state_timeout, status_timeout, max_position, max_speed, max_state_tilt,
            frozen_timeout, frozen_speed, frozen_rate, measurement_delay,
            acceleration_filter_gain).
    """

    def __init__(self, config):
        """Start with no history (no repeat records, zero acceleration estimate)."""
        self.config = config
        self._accel = np.zeros(3)       # filtered acceleration estimate [m/s^2], ENU
        self._last_velocity = None      # (velocity, stamp) of the last new velocity sample
        # name -> _Repeat: how long the sensor has repeated its value
        self._repeats = {}

    def ages(self, t, measurements):
        """Return {name: age [s] at t} of each measurement (nan when missing)."""
        ages = {}
        for name in ('position', 'velocity', 'euler', 'euler_rate', 'flight_status'):
            sample = getattr(measurements, name)
            stamp = None if sample is None else finite_stamp(sample)
            ages[name] = math.nan if stamp is None else t - stamp
        return ages

    def age_problem(self, name, t, sample, timeout=None):
        """Return why ``sample`` is unusable at ``t`` (missing, stale, ahead), or None.

        Stale means an age of ``state_timeout`` or more (to within 1 us): with the default of
        3 periods, three control periods without a new message brake.
        """
        if sample is None:
            return f'{name} missing'
        stamp = finite_stamp(sample)
        if stamp is None:
            return f'{name} stamp not finite'
        age = t - stamp
        timeout = self.config.state_timeout if timeout is None else timeout
        if age >= timeout - STAMP_TOLERANCE:
            return f'{name} stale ({age * 1e3:.0f} ms >= {timeout * 1e3:.0f} ms)'
        if age <= -timeout:
            return f'{name} stamped {-age * 1e3:.0f} ms ahead of the clock'
        return None

    def status(self, t, measurements):
        """Return the fresh flight status as an int, or None if missing/stale/invalid."""
        sample = measurements.flight_status
        if self.age_problem('flight_status', t, sample,
                            self.config.status_timeout) is not None:
            return None
        try:
            value = int(sample.value)
        except (TypeError, ValueError, OverflowError):
            return None
        return value

    def valid_state(self, t, measurements):
        """Return ((position, velocity, euler), None) or (None, problem description)."""
        cfg = self.config
        # Euler angles beyond 100 rad cannot come from a real attitude estimate.
        bounds = {'position': cfg.max_position, 'velocity': cfg.max_speed, 'euler': 100.0}
        values = {}
        for name in ('position', 'velocity', 'euler'):
            sample = getattr(measurements, name)
            problem = self.age_problem(name, t, sample)
            if problem is not None:
                return None, problem
            value = finite_vector3(sample.value)
            if value is None:
                return None, f'{name} not finite or not 3 numbers'
            if np.abs(value).max() > bounds[name]:
                return None, f'{name} implausible ({value.tolist()}, bound {bounds[name]})'
            values[name] = (value, max(0.0, t - float(sample.stamp)))
        position, position_age = values['position']
        velocity, velocity_age = values['velocity']
        euler = values['euler'][0]
        tilt = math.acos(max(-1.0, min(1.0, math.cos(euler[0]) * math.cos(euler[1]))))
        if tilt > cfg.max_state_tilt * (1.0 + FLOAT32_TOLERANCE):
            return None, (f'attitude implausible: tilt {math.degrees(tilt):.1f} deg beyond '
                          f'max_state_tilt {math.degrees(cfg.max_state_tilt):g} deg')
        problem = self._frozen_problem(measurements, velocity)
        if problem is not None:
            return None, problem
        delay = self.config.measurement_delay
        accel = self._acceleration(velocity, measurements.velocity.stamp)
        # Measurement-age compensation (age clipped to [0, state_timeout] above), plus the
        # known transport delay the stamps do not show.
        horizon = position_age + delay
        position = position + velocity * horizon + 0.5 * accel * horizon * horizon
        velocity = velocity + accel * (velocity_age + delay)
        return (position, velocity, euler), None

    def observe(self, name, value, stamp):
        """Update the repeat record of ``name`` with one sample; return the record."""
        try:
            value = tuple(np.asarray(value, dtype=float).tolist())
            stamp = float(stamp)
        except (TypeError, ValueError):
            self._repeats.pop(name, None)
            return None
        record = self._repeats.get(name)
        if record is None or record.value != value:
            record = _Repeat(value, stamp, stamp)
            self._repeats[name] = record
        elif stamp > record.last:
            record.last = stamp
        return record

    def _frozen_problem(self, measurements, velocity):
        """Return why a measurement looks stuck (see the module docstring, 2.), or None.

        A record counts the time a value repeated while the vehicle moved (``suspect``); at
        ``frozen_timeout`` the sensor is latched stuck. The latch clears when the value changes
        (a new record) or once the vehicle has been at rest for ``frozen_timeout`` (a value that
        repeats at rest proves nothing).
        """
        cfg = self.config
        if cfg.frozen_timeout <= 0.0:
            return None
        moving = norm3(velocity) >= cfg.frozen_speed
        rates = measurements.euler_rate
        rate_value = None if rates is None else finite_vector3(rates.value)
        turning = rate_value is not None and float(np.abs(rate_value).max()) >= cfg.frozen_rate
        timeout = cfg.frozen_timeout - STAMP_TOLERANCE
        for name, suspect in (('position', moving), ('velocity', moving), ('euler', turning)):
            sample = getattr(measurements, name)
            record = self.observe(name, sample.value, sample.stamp)
            if record is None:
                continue
            elapsed = record.last - record.checked
            record.checked = record.last
            if suspect:
                record.moving += elapsed
                record.rest = 0.0
            else:
                record.rest += elapsed
                if not record.stuck or record.rest >= timeout:
                    # Repeating while at rest proves nothing: restart the window.
                    record.moving = 0.0
                    record.stuck = False
            if record.moving >= timeout:
                record.stuck = True
            if record.stuck:
                return (f'{name} frozen: the same value for {record.moving * 1e3:.0f} ms '
                        'while moving (stuck sensor)')
        return None

    def _acceleration(self, velocity, stamp):
        """Return the filtered acceleration [m/s^2] ENU from successive velocity samples.

        A first-order low-pass of the finite difference of each new velocity sample (by stamp),
        gain ``acceleration_filter_gain`` per sample, clipped to +-20 m/s^2; restarts after a
        gap longer than ``state_timeout``. Zero when the gain is 0.
        """
        gain = self.config.acceleration_filter_gain
        if gain <= 0.0:
            return _ZERO3
        last = self._last_velocity
        stamp = float(stamp)
        if last is None or stamp < last[1]:
            self._last_velocity = (velocity, stamp)
            self._accel = np.zeros(3)
        elif stamp > last[1]:
            dt = stamp - last[1]
            raw = (velocity - last[0]) / dt
            if np.isfinite(raw).all() and dt <= self.config.state_timeout:
                accel = self._accel + gain * (raw - self._accel)
                self._accel = np.clip(accel, -MAX_ESTIMATED_ACCELERATION,
                                      MAX_ESTIMATED_ACCELERATION)
            self._last_velocity = (velocity, stamp)
        return self._accel
