"""The reference shaper of the offboard supervisor: what position the law is asked to track.

:class:`ReferenceShaper` turns the latest reference sample (a
:class:`~quadrnn_ros.control.supervisor.Sample` of a
:class:`~quadrnn_ros.common.trajectory.Reference`, ENU [m], [m/s], [m/s^2], yaw [rad]) into the
tick's target: extrapolated over its age while fresh (``reference_timeout``), held when old,
the hover point when missing or implausible; a step larger than ``max_reference_jump`` is
absorbed and, like the offset at engagement, ramped out at ``ramp_speed``; the last
``ramp_speed * RAMP_TAIL_TIME`` of an offset decay exponentially (time constant
:data:`RAMP_TAIL_TIME`), so a small offset (a position-noise sample at engagement) asks for a
small velocity, not a ``ramp_speed`` step.
"""

import math
from typing import NamedTuple

import numpy as np

from quadrnn_ros.common.rotations import wrap_angle
from quadrnn_ros.common.trajectory import Reference
from quadrnn_ros.control.state_monitor import finite_stamp, norm3

#: Reference acceleration [m/s^2] and yaw rate [rad/s] beyond which a reference is implausible.
MAX_REFERENCE_ACCELERATION = 100.0
MAX_REFERENCE_YAW_RATE = 100.0
#: Time constant [s] of the exponential tail of a ramp offset; an offset below 0.1 mm is done
#: (snapping it to zero then moves the reference by less than 5 mm/s over one 50 Hz tick).
#: The real-drone position loop's own time constant (1 / k1 = 1 s horizontally): an offset
#: asked out faster than the loop can follow (a GNSS error of several centimetres at
#: engagement) comes back as overshoot behind the lagging attitude loop (docs/method.md).
RAMP_TAIL_TIME = 1.0
_RAMP_DONE = 1e-4

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


def ramp_time(offset, ramp_speed, left):
    """Return the time [s] the ramp takes to bring an ``offset`` [m] down to ``left`` [m].

    At ``ramp_speed`` [m/s] down to ``ramp_speed * RAMP_TAIL_TIME``, exponentially (time
    constant :data:`RAMP_TAIL_TIME`) after that; 0 for an offset already within ``left``
    (> 0). E.g. the time a controller flying again after a brake takes to rejoin the path.
    """
    if offset <= left:
        return 0.0
    tail = ramp_speed * RAMP_TAIL_TIME
    linear = max(0.0, offset - tail) / ramp_speed
    return linear + RAMP_TAIL_TIME * math.log(min(offset, tail) / left)


class Target(NamedTuple):
    """A reference point at the tick time: (3,) m, m/s, m/s^2 ENU; yaw rad, yaw_rate rad/s."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    yaw_rate: float


class ReferenceShaper:
    """The commanded reference of :class:`OffboardSupervisor` (see module).

    Args:
        config: the supervisor's :class:`~quadrnn_ros.control.supervisor.SupervisorConfig`
            (reference_timeout, max_reference_jump, ramp_speed, max_position, max_speed).
    """

    def __init__(self, config):
        """Start with no hover point and no ramp."""
        self.config = config
        self._offset = np.zeros(3)
        self._last_command = None       # (t, position, velocity) of the last commanded ref
        self._hover = None              # (position, yaw) held without any reference
        self._plausible_cache = (None, False)   # (last Reference seen, its verdict)
        # Safety hooks (quadrnn_ros.control.geofence, guards): the fence every command is
        # clamped into (None: none), a point held instead of any reference, the last clamp.
        self.fence = config.fence if config.fence.enabled else None
        self.hold_point = None
        self.clamped = False

    def _fenced(self, target):
        """Return ``target`` clamped into the fence (zero velocity there); set ``clamped``.

        Clamped before the ramp: from inside the (convex) fence the ramp's straight line stays
        inside; from outside it ramps in to the nearest point, at ramp_speed.
        """
        self.clamped = False
        if self.fence is None:
            return target
        position, self.clamped = self.fence.clamp(target.position)
        if not self.clamped:
            return target
        return Target(position, _ZERO3, _ZERO3, target.yaw, target.yaw_rate)

    def last_command(self):
        """Return (position, velocity) [m], [m/s] ENU of the last command, or None."""
        return None if self._last_command is None else self._last_command[1:]

    def engage(self, t, position, yaw, reference):
        """Start (or resume) at the measured ``position`` [m] and ``yaw`` [rad]: ramp from it."""
        self._hover = (position.copy(), float(yaw))
        target = self._fenced(self.target(t, reference)[0])
        self._offset = position - target.position
        self._last_command = None

    def target(self, t, reference):
        """Return (_Target at t, source, age) from the latest reference sample."""
        cfg = self.config
        if self.hold_point is not None:
            return Target(self.hold_point, _ZERO3, _ZERO3, self._hover[1], 0.0), 'hold', math.nan
        if reference is not None and self.plausible(reference.value):
            stamp = finite_stamp(reference)
            if stamp is not None:
                ref = reference.value
                age = t - stamp
                if abs(age) <= cfg.reference_timeout:
                    dt = age
                    position = ref.position + ref.velocity * dt + 0.5 * ref.acceleration * dt * dt
                    velocity = ref.velocity + ref.acceleration * dt
                    yaw = wrap_angle(ref.yaw + ref.yaw_rate * dt)
                    live = Target(position, velocity, ref.acceleration, yaw, ref.yaw_rate)
                    return live, 'live', age
                return Target(ref.position, _ZERO3, _ZERO3, ref.yaw, 0.0), 'held', age
        position, yaw = self._hover
        return Target(position, _ZERO3, _ZERO3, yaw, 0.0), 'hover', math.nan

    def plausible(self, ref):
        """Return True for a Reference inside max_position and max_speed.

        The verdict is kept for the last Reference object seen: the node hands the same
        (immutable) Reference to every tick until a new message arrives.
        """
        if ref is self._plausible_cache[0]:
            return self._plausible_cache[1]
        verdict = self._check_plausible(ref)
        self._plausible_cache = (ref, verdict)
        return verdict

    def _check_plausible(self, ref):
        cfg = self.config
        return (isinstance(ref, Reference)
                and max(map(abs, ref.position.tolist())) <= cfg.max_position
                and max(map(abs, ref.velocity.tolist())) <= cfg.max_speed
                and max(map(abs, ref.acceleration.tolist())) <= MAX_REFERENCE_ACCELERATION
                and abs(ref.yaw_rate) <= MAX_REFERENCE_YAW_RATE)

    def command(self, t, reference):
        """Apply the jump detector and the ramp offset to the target reference."""
        cfg = self.config
        target, source, age = self.target(t, reference)
        target = self._fenced(target)
        if self._last_command is not None:
            last_t, last_position, last_velocity = self._last_command
            dt = max(0.0, t - last_t)
            expected = last_position + last_velocity * dt
            jump = norm3(target.position + self._offset - expected)
            if jump > cfg.max_reference_jump:
                # Absorb the jump: continue from where the command was, then ramp.
                self._offset = expected - target.position
            # Decay the offset towards zero at ramp_speed [m/s], exponentially in its tail.
            norm = norm3(self._offset)
            ramp_velocity = np.zeros(3)
            if norm > 0.0 and dt > 0.0:
                left = max(norm - cfg.ramp_speed * dt, norm * math.exp(-dt / RAMP_TAIL_TIME))
                if left < _RAMP_DONE:
                    left = 0.0
                new_offset = self._offset * (left / norm)
                ramp_velocity = (new_offset - self._offset) / dt
                self._offset = new_offset
        else:
            ramp_velocity = np.zeros(3)
        ramping = bool(np.any(self._offset != 0.0))
        position = target.position + self._offset
        velocity = target.velocity + (ramp_velocity if ramping else 0.0)
        self._last_command = (t, position, velocity)
        commanded = Target(position, velocity, target.acceleration, target.yaw,
                           target.yaw_rate)
        return commanded, source, age, ramping
