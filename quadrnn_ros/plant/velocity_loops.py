"""The emulated DJI onboard loops above the attitude loop: velocity, height and yaw.

ROS-free. :class:`VelocityLoops` turns the :class:`~quadrnn_ros.plant.setpoints.ActiveCommand`
and the true state into what the attitude loop flies on one physics tick: the collective
thrust [N] and the desired (roll, pitch, yaw) [rad]. The velocity loops are a PI per ENU axis
with the airframe's own mass, plus a position hold in stable mode while the commanded velocity
is zero; VERTICAL_POSITION closes a height loop around the vertical one; a yaw rate is
integrated into a yaw target. They stand in for DJI's; their gains and limits are the
configuration's :class:`~quadrnn_ros.plant.autopilot_config.VelocityLoopConfig`.
"""

import math

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.rotations import wrap_angle
from quadrnn_ros.common.state import VZ, X, Y, YAW, Z
from quadrnn_ros.control.contract import thrust_vector_to_attitude


class VelocityLoops:
    """The integrators, holds and yaw target of the emulated loops of one vehicle.

    Args:
        plant: the vehicle's true parameters (mass [kg] and gravity [m/s^2] are used).
        dt: physics tick [s].
        config: the :class:`~quadrnn_ros.plant.autopilot_config.AutopilotConfig` in force
            (its ``velocity_loop`` and ``thrust_map``); the owner replaces it on a
            reconfiguration.
        limits: the :class:`~quadrnn_ros.control.contract.Limits` of the velocity loops
            (thrust range, tilt limit); replaced with the configuration.
    """

    def __init__(self, plant, dt, config, limits):
        """Store the vehicle and settings; the loops start at rest (call :meth:`reset`)."""
        self.plant = plant
        self.dt = dt
        self.config = config
        self.limits = limits
        self._integral = [0.0, 0.0, 0.0]
        self._initial_integral = [0.0, 0.0, 0.0]
        self._hold_xy = None
        self._hold_z = None
        self._yaw_target = 0.0

    def reset(self, x):
        """Restart the loops from the state vector ``x``: no hold, integrators zero.

        The first reset after :meth:`start_integrals` starts the integrators at its values.
        """
        # The velocity loop's integrators start at zero, except on the first reset after a
        # trimmed start (they then hold the trim, as the position hold that flew it would).
        self._integral = self._initial_integral
        self._initial_integral = [0.0, 0.0, 0.0]
        self._hold_xy = None
        self._hold_z = None
        self._yaw_target = float(x[YAW])

    def start_integrals(self, values):
        """Start the integrators at ``values`` (3 accelerations [m/s^2], ENU) on the next reset.

        Each is held within ``integral_limit``, as the integrators themselves are.
        """
        limit = self.config.velocity_loop.integral_limit
        self._initial_integral = [max(-limit, min(limit, float(v))) for v in values]

    def _velocity_loop(self, active, x):
        """Return (ax, ay, az) [m/s^2] ENU from the velocity/height commands (None if not used)."""
        loop = self.config.velocity_loop
        sp = active.setpoint
        dt = self.dt
        accel = [None, None, None]
        if active.horizontal == 'velocity':
            limit = loop.max_horizontal_speed
            vx_d = max(-limit, min(limit, sp.roll))
            vy_d = max(-limit, min(limit, sp.pitch))
            if active.frame == 'body':
                c, s = math.cos(x[YAW]), math.sin(x[YAW])
                vx_d, vy_d = c * vx_d - s * vy_d, s * vx_d + c * vy_d
            if active.stable and vx_d == 0.0 and vy_d == 0.0:
                if self._hold_xy is None:
                    self._hold_xy = (float(x[X]), float(x[Y]))
                vx_d = loop.position_hold_gain * (self._hold_xy[0] - x[X])
                vy_d = loop.position_hold_gain * (self._hold_xy[1] - x[Y])
            else:
                self._hold_xy = None
            for axis, v_d in ((0, vx_d), (1, vy_d)):
                error = v_d - x[3 + axis]
                accel[axis] = loop.horizontal_gain * error + self._integrate(
                    axis, loop.horizontal_integral * error * dt, loop.integral_limit)
        if active.vertical in ('velocity', 'position'):
            if active.vertical == 'position':
                vz_d = loop.height_gain * (sp.z - x[Z])
            else:
                vz_d = sp.z
                if active.stable and vz_d == 0.0:
                    if self._hold_z is None:
                        self._hold_z = float(x[Z])
                    vz_d = loop.position_hold_gain * (self._hold_z - x[Z])
                else:
                    self._hold_z = None
            vz_d = max(-loop.max_vertical_speed, min(loop.max_vertical_speed, vz_d))
            error = vz_d - x[VZ]
            accel[2] = loop.vertical_gain * error + self._integrate(
                2, loop.vertical_integral * error * dt, loop.integral_limit)
        return accel

    def _integrate(self, axis, increment, limit):
        value = max(-limit, min(limit, self._integral[axis] + increment))
        self._integral[axis] = value
        return value

    def targets(self, active, x):
        """Return (thrust u1 [N], desired (roll, pitch, yaw) [rad]) for this tick."""
        if active.direct is not None:
            return active.direct
        sp = active.setpoint
        loop = self.config.velocity_loop
        if active.yaw == 'angle':
            yaw_d = sp.yaw
        else:
            rate = max(-loop.max_yaw_rate, min(loop.max_yaw_rate, sp.yaw))
            self._yaw_target = float(wrap_angle(self._yaw_target + rate * self.dt))
            yaw_d = self._yaw_target
        ax, ay, az = self._velocity_loop(active, x)
        mass, gravity = self.plant.mass, self.plant.gravity
        thrust = None
        if active.vertical == 'thrust':
            thrust = max(0.0, self.config.thrust_map.to_newtons(sp.z))
        if active.horizontal == 'velocity':
            up = gravity + (az if az is not None else 0.0)
            u1, roll, pitch, _, _ = thrust_vector_to_attitude(
                (mass * ax, mass * ay, mass * up), float(x[YAW]), self.limits)
            if thrust is None:
                thrust = u1
        else:
            roll, pitch = sp.roll, sp.pitch
            if active.frame == 'ground':
                roll, pitch = dji.ground_to_body_angles(roll, pitch, x[YAW])
            if thrust is None:
                tilt_cos = max(math.cos(roll) * math.cos(pitch), 0.5)
                thrust = mass * (gravity + az) / tilt_cos
                thrust = min(max(thrust, self.limits.thrust_min), self.limits.thrust_max)
        return thrust, np.array([roll, pitch, yaw_d])
