"""Mission commands on a reference trajectory: start, hold, resume, stop (ROS-free, clock-free).

:class:`Mission` wraps a :class:`~quadrnn_ros.common.trajectory.Trajectory` and gives the
reference of each tick at time ``t`` [s] (the caller's clock). States: ``idle`` (no reference:
nothing moves until start), ``joining`` (a smooth straight line from the vehicle's position to
the path, peak speed ``join_speed`` [m/s], zero velocity at both ends), ``flying`` (the path;
after a resume its clock speeds up from rest over ``resume_ramp`` [s], so the reference velocity
is continuous), ``held`` (hover at the vehicle's position when hold came; resume rejoins the
path where it was left) and ``stopped`` (hover at the vehicle's position; a start flies the
path from its beginning again). Positions ENU [m], yaw ENU [rad]; the join keeps the path's yaw.
"""

import math

import numpy as np

from quadrnn_ros.common.trajectory import Hover, Reference

IDLE, JOINING, FLYING, HELD, STOPPED = 'idle', 'joining', 'flying', 'held', 'stopped'
#: Peaks of the first and second derivatives of the quintic smoothstep 10u^3 - 15u^4 + 6u^5.
_QUINTIC_PEAK = 1.875
_QUINTIC_ACCELERATION_PEAK = 10.0 / 3.0 ** 0.5
#: Largest acceleration [m/s^2] of a join (a short join is slowed down to it).
JOIN_ACCELERATION = 0.5


def _quintic(u):
    """Return (s, s', s'') of the quintic smoothstep at u in [0, 1] (clipped)."""
    u = min(1.0, max(0.0, u))
    s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    ds = 30.0 * u * u * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, dds


class Mission:
    """Start / hold / resume / stop on a trajectory (see the module docstring).

    Args:
        trajectory: the path (its own time: ``start_time`` is where start joins it).
        join_speed: peak speed [m/s] of the join from the vehicle to the path (> 0).
        resume_ramp: time [s] over which the path's clock speeds up after a resume (>= 0).
        path_start: path time [s] at which start joins the path (its start point).
        started: True to fly the path on the caller's clock at once (no start needed).

    """

    def __init__(self, trajectory, join_speed=0.5, resume_ramp=5.0, path_start=0.0,
                 started=False):
        """Start idle (or flying on the caller's clock with ``started``)."""
        if not (math.isfinite(join_speed) and join_speed > 0.0):
            raise ValueError(f'join_speed must be > 0 m/s, got {join_speed}')
        if not (math.isfinite(resume_ramp) and resume_ramp >= 0.0):
            raise ValueError(f'resume_ramp must be >= 0 s, got {resume_ramp}')
        self.trajectory = trajectory
        self.join_speed = float(join_speed)
        self.resume_ramp = float(resume_ramp)
        self.path_start = float(path_start)
        self.state = FLYING if started else IDLE
        self._hover = None          # Reference held (held, stopped)
        self._join = None           # (t0, duration, from, to) of the join
        # The path's clock while flying: tau = tau0 + warped time since t0 (ramp of resume).
        self._clock = (0.0, 0.0, 0.0) if started else None   # (t0, tau0, ramp)
        self._paused_tau = None     # path time at which hold came

    def _yaw(self, tau):
        return self.trajectory.sample(tau).yaw

    def path_time(self, t):
        """Return the path time [s] at ``t`` [s] while flying (None otherwise)."""
        if self._clock is None:
            return None
        t0, tau0, ramp = self._clock
        s = max(0.0, t - t0)
        if ramp <= 0.0 or s >= ramp:
            return tau0 + s - 0.5 * ramp
        u = s / ramp
        return tau0 + ramp * (u ** 3 - 0.5 * u ** 4)

    def _rate(self, t):
        """Return (r, dr/dt) of the path's clock rate at ``t`` (1, 0 without a ramp)."""
        t0, _, ramp = self._clock
        s = max(0.0, t - t0)
        if ramp <= 0.0 or s >= ramp:
            return 1.0, 0.0
        u = s / ramp
        return 3.0 * u * u - 2.0 * u ** 3, (6.0 * u - 6.0 * u * u) / ramp

    def _begin_join(self, t, vehicle_position, tau, ramp):
        target = self.trajectory.sample(tau).position
        start = np.asarray(vehicle_position, dtype=float)
        distance = float(np.linalg.norm(target - start))
        duration = max(_QUINTIC_PEAK * distance / self.join_speed,
                       math.sqrt(_QUINTIC_ACCELERATION_PEAK * distance / JOIN_ACCELERATION))
        self._join = (t, duration, start, target, tau, ramp)
        self.state = JOINING
        return distance

    def _hover_at(self, vehicle_position, tau):
        yaw = self._yaw(tau if tau is not None else self.path_start)
        self._hover = Hover(np.asarray(vehicle_position, dtype=float), yaw).sample(0.0)

    # -- commands: each returns (accepted, reason) ----------------------------------------------
    def start(self, t, vehicle_position):
        """Join the path's start from ``vehicle_position`` [m] at ``t`` [s]."""
        if self.state in (JOINING, FLYING):
            return False, f'refused: already {self.state} (stop first to start again)'
        if self.state == HELD:
            return False, 'refused: held (resume continues the path, stop ends it)'
        distance = self._begin_join(t, vehicle_position, self.path_start, 0.0)
        return True, (f'started: joining the path {distance:.2f} m away at up to '
                      f'{self.join_speed:g} m/s')

    def hold(self, t, vehicle_position):
        """Freeze the reference at ``vehicle_position`` [m] (resume continues the path)."""
        if self.state not in (JOINING, FLYING):
            return False, f'refused: {self.state}, nothing to hold'
        tau = self.path_time(t) if self.state == FLYING else self._join[4]
        self._paused_tau = tau
        self._hover_at(vehicle_position, tau)
        self._clock = None
        self.state = HELD
        return True, 'holding at the vehicle position'

    def resume(self, t, vehicle_position):
        """Rejoin the path where hold left it, from ``vehicle_position`` [m]."""
        if self.state != HELD:
            return False, f'refused: {self.state}, only a hold can be resumed'
        ramp = self.resume_ramp if self._paused_tau > self.path_start else 0.0
        distance = self._begin_join(t, vehicle_position, self._paused_tau, ramp)
        return True, f'resuming: rejoining the path {distance:.2f} m away'

    def stop(self, t, vehicle_position):
        """End the mission: hover at ``vehicle_position`` [m]; start flies the path anew."""
        if self.state in (IDLE, STOPPED):
            return False, f'refused: {self.state}, nothing to stop'
        self._hover_at(vehicle_position, self._paused_tau)
        self._clock = None
        self._paused_tau = None
        self.state = STOPPED
        return True, 'stopped: hovering at the vehicle position'

    # -- the tick ------------------------------------------------------------------------------
    def sample(self, t):
        """Return the Reference at ``t`` [s], or None while idle (publish nothing)."""
        if self.state == IDLE:
            return None
        if self.state in (HELD, STOPPED):
            return self._hover
        if self.state == JOINING:
            t0, duration, start, target, tau, ramp = self._join
            if duration > 0.0 and t < t0 + duration:
                s, ds, dds = _quintic((t - t0) / duration)
                delta = target - start
                zero = np.zeros(3)
                return Reference(start + s * delta, delta * ds / duration,
                                 delta * dds / duration ** 2, zero, self._yaw(tau))
            self._clock = (t0 + duration, tau, ramp)
            self.state = FLYING
        return self._path_sample(t)

    def _path_sample(self, t):
        tau = self.path_time(t)
        ref = self.trajectory.sample(tau)
        rate, rate_dot = self._rate(t)
        if rate == 1.0 and rate_dot == 0.0:
            return ref
        # Time warp: d/dt p(tau(t)) = r v, d2/dt2 = r^2 a + r' v (jerk left at r^3 j).
        return Reference(ref.position, rate * ref.velocity,
                         rate * rate * ref.acceleration + rate_dot * ref.velocity,
                         rate ** 3 * ref.jerk, ref.yaw, rate * ref.yaw_rate,
                         rate * rate * ref.yaw_acceleration + rate_dot * ref.yaw_rate)
