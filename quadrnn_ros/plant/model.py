"""Quadrotor plant of the paper (eq. 1, 2): Newton-Euler dynamics, rotor mixing, RK4.

The state vector is laid out as :mod:`quadrnn_ros.common.state` says (POS, VEL, ATT, RATE).

Rotor numbering follows eq. 2: rotor 1 front-left, 2 front-right, 3 back-right,
4 back-left (body FLU). ``u2`` (roll torque) grows with rotors 1 and 4 (the +y side),
``u3`` (pitch torque, nose down positive) with rotors 3 and 4 (the back), and
``u4 = d (w2^2 + w4^2 - w1^2 - w3^2)`` (yaw torque, counter-clockwise positive) means
rotors 2 and 4 spin clockwise seen from above and rotors 1 and 3 counter-clockwise. The
rotors' angular momentum along body +z is therefore ``Jr * w_bar`` with
``w_bar = w1 + w3 - w2 - w4``, and the gyroscopic torque ``-omega x (Jr w_bar e_z)`` gives
``-Jr/Jx * theta_dot * w_bar`` on roll and ``+Jr/Jy * phi_dot * w_bar`` on pitch. The paper's
text lost these signs; this is the physically consistent choice.
The yaw inertia term is ``(Jx - Jy)/Jz * phi_dot * theta_dot`` (eq. 11; eq. 1 has a typo).
"""

import math

import numpy as np

from quadrnn_ros.common.state import PITCH, ROLL, VEL, YAW


class Mixer:
    """Map between the control inputs u1..u4 and rotor speeds (paper eq. 2)."""

    def __init__(self, params):
        """Build the allocation matrix from b, d, l and the speed limits of ``params``."""
        b, d, arm = params.thrust_coefficient, params.drag_coefficient, params.arm_length
        self.allocation = np.array([
            [b, b, b, b],
            [b * arm, -b * arm, -b * arm, b * arm],
            [-b * arm, -b * arm, b * arm, b * arm],
            [-d, d, -d, d],
        ])
        self.inverse = np.linalg.inv(self.allocation)
        self.speed_min = params.rotor_speed_min
        self.speed_max = params.rotor_speed_max

    def rotor_speeds(self, u):
        """Return rotor speeds [rad/s] for u = (u1 [N], u2, u3, u4 [N m]) within the limits.

        When the request does not fit, the mixer keeps the thrust, then as much of the
        roll/pitch torque as fits (scaled, so its direction is kept), then as much of the
        yaw torque as still fits: the priority order of common flight-stack mixers.
        """
        u = np.asarray(u, dtype=float)
        lo, hi = self.speed_min ** 2, self.speed_max ** 2
        squares = self.inverse @ u
        if squares.min() < lo or squares.max() > hi:
            squares = np.full(4, min(max(self.inverse[0, 0] * u[0], lo), hi))
            for part in (self.inverse[:, 1:3] @ u[1:3], self.inverse[:, 3] * u[3]):
                squares = squares + self._fit(squares, part, lo, hi) * part
        return np.sqrt(np.clip(squares, lo, hi))

    @staticmethod
    def _fit(base, part, lo, hi):
        """Largest scale in [0, 1] keeping ``base + scale * part`` inside [lo, hi]."""
        scale = 1.0
        for b_i, p_i in zip(base, part):
            if p_i > 0.0:
                scale = min(scale, (hi - b_i) / p_i)
            elif p_i < 0.0:
                scale = min(scale, (lo - b_i) / p_i)
        return max(scale, 0.0)

    def speeds(self, u, rotor_limits=True):
        """Return the rotor speeds [rad/s] (4,) that produce u = (u1 [N], u2, u3, u4 [N m]).

        With ``rotor_limits`` through :meth:`rotor_speeds`; without, the exact inverse with
        negative squares clipped to zero (ideal actuators).
        """
        if rotor_limits:
            return self.rotor_speeds(u)
        return np.sqrt(np.maximum(self.inverse @ np.asarray(u, dtype=float), 0.0))

    def inputs(self, rotor_speeds):
        """Return u = (u1 [N], u2, u3, u4 [N m]) produced by rotor speeds [rad/s]."""
        w = np.asarray(rotor_speeds, dtype=float)
        return self.allocation @ (w * w)

    @staticmethod
    def gyro_speed(rotor_speeds):
        """Return w_bar = w1 + w3 - w2 - w4 [rad/s], rotor spin along body +z."""
        w1, w2, w3, w4 = rotor_speeds
        return w1 + w3 - w2 - w4


class FirstOrderLag:
    """First-order lag ``tau dy/dt = target - y`` of a scalar or array, exact per tick.

    The target is held over each tick (zero-order hold), so after ``n`` ticks of a constant
    target the remaining error is ``exp(-n dt / tau)`` of the initial one. ``tau = 0`` passes
    the target through unchanged (no lag).
    """

    def __init__(self, time_constant, dt, initial):
        """Lag of ``time_constant`` [s] >= 0 at tick ``dt`` [s] > 0, starting at ``initial``."""
        if not math.isfinite(time_constant) or time_constant < 0.0:
            raise ValueError(f'time_constant must be finite and >= 0 s, got {time_constant}')
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f'dt must be finite and > 0 s, got {dt}')
        self.time_constant = float(time_constant)
        self.decay = math.exp(-dt / time_constant) if time_constant > 0.0 else 0.0
        self.value = np.array(initial, dtype=float)

    def step(self, target):
        """Advance one tick towards ``target`` (same shape as the value); return the value."""
        target = np.asarray(target, dtype=float)
        if self.decay == 0.0:
            self.value = target.copy()
        else:
            self.value = target + (self.value - target) * self.decay
        return self.value.copy()

    def step_float(self, target):
        """:meth:`step` of a scalar lag with a float target (hot path); return a float.

        The same arithmetic as :meth:`step` (same numbers), without numpy's per-call cost.
        """
        target = float(target)
        if self.decay == 0.0:
            value = target
        else:
            value = target + (float(self.value) - target) * self.decay
        self.value = np.float64(value)
        return value


class QuadrotorModel:
    """The plant: paper eq. 1 with wind-relative drag and additive disturbances.

    Drag on the air-relative velocity ``v_air = v - wind`` [m/s] (ENU) is the vehicle's linear
    damping ``-rho_t v_air`` per world axis, plus two optional terms (zero by default):

    * rotor (induced) drag, the usual linear model of blade flapping and induced drag
      (Faessler et al., RA-L 2018; Kai et al., IFAC 2017): a force in the rotor plane, i.e.
      the body x-y plane, ``F_b,xy = -k_rd * sum_i(w_i) * v_air_b,xy`` with ``v_air_b`` the
      air-relative velocity in body FLU and ``w_i`` the rotor speeds [rad/s];
    * quadratic (parasitic) drag per world axis, ``F_i = -c_i |v_air,i| v_air,i``.

    ``derivative`` is written with plain floats: it runs four times per physics step.
    """

    def __init__(self, params, rotor_limits=True, rotor_drag=0.0,
                 quadratic_drag=(0.0, 0.0, 0.0)):
        """Store ``params`` (:class:`~quadrnn_ros.common.params.VehicleParams`).

        With ``rotor_limits=False`` the commanded u1..u4 are applied as they are (ideal
        actuators, as in the paper's section V simulation); otherwise they pass through
        the mixer and its rotor-speed limits. ``rotor_drag`` [N s^2/(m rad)] and
        ``quadratic_drag`` (3,) [N s^2/m^2] are the optional drag terms (class docstring).
        """
        self.params = params
        self.rotor_limits = bool(rotor_limits)
        self.mixer = Mixer(params)
        p = params
        self._m = p.mass
        self._g = p.gravity
        self._jx, self._jy, self._jz = p.inertia
        self._jr = p.rotor_inertia
        self._rho_t = p.damping_translational
        self._rho_r = p.damping_rotational
        self.set_drag(rotor_drag, quadratic_drag)

    def set_drag(self, rotor_coefficient, quadratic):
        """Set the rotor-drag coefficient [N s^2/(m rad)] and quadratic drag (3,) [N s^2/m^2].

        Both must be finite and >= 0.
        """
        k = float(rotor_coefficient)
        c = tuple(float(v) for v in quadratic)
        if len(c) != 3:
            raise ValueError(f'quadratic drag must have 3 entries (x, y, z), got {len(c)}')
        for name, value in (('rotor drag coefficient', k),) + tuple(
                (f'quadratic drag {axis}', v) for axis, v in zip('xyz', c)):
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f'{name} must be finite and >= 0, got {value}')
        self._k_rd = k
        self._c_quad = c
        self._extra_drag = k > 0.0 or any(v > 0.0 for v in c)

    @property
    def rotor_drag(self):
        """Rotor-drag coefficient k [N s^2/(m rad)]."""
        return self._k_rd

    @property
    def quadratic_drag(self):
        """Quadratic drag coefficients (3,) [N s^2/m^2] per ENU axis."""
        return self._c_quad

    def hover_trim(self, yaw=0.0, wind=(0.0, 0.0, 0.0), tolerance=1e-9, iterations=30):
        """Return (roll [rad], pitch [rad], u1 [N]) that hold the vehicle still in a steady wind.

        The equilibrium a position-holding autopilot settles into: zero ground velocity and body
        rates, yaw ``yaw`` [rad] ENU, every drag term acting on the air-relative velocity
        ``-wind`` [m/s] ENU, the rotor speeds those of ``u1`` with zero torques. Solved by
        Newton's method on the translational acceleration (the rotor drag makes it nonlinear).

        Raises:
            ValueError: if the equilibrium is not found (a wind beyond what the rotors hold).
        """
        x = [0.0] * 12
        x[YAW] = float(yaw)
        wind = tuple(float(w) for w in wind)

        def acceleration(p):
            x[ROLL], x[PITCH] = p[0], p[1]
            u = (p[2], 0.0, 0.0, 0.0)
            speed_sum = 0.0
            if self._k_rd > 0.0:
                speed_sum = float(np.sum(self.mixer.speeds(u, self.rotor_limits)))
            return np.array(self._derivative(tuple(x), u, 0.0, wind, (0.0,) * 3, (0.0,) * 3,
                                             speed_sum)[3:6])

        p = np.array([0.0, 0.0, self._m * self._g])
        for _ in range(int(iterations)):
            residual = acceleration(p)
            if np.abs(residual).max() <= tolerance:
                if abs(p[0]) < 0.5 * math.pi and abs(p[1]) < 0.5 * math.pi and p[2] > 0.0:
                    return float(p[0]), float(p[1]), float(p[2])
                break
            jacobian = np.empty((3, 3))
            for i in range(3):
                step = np.zeros(3)
                step[i] = 1e-6 * (1.0 + abs(p[i]))
                jacobian[:, i] = (acceleration(p + step) - residual) / step[i]
            p = p - np.linalg.solve(jacobian, residual)
            if not np.isfinite(p).all():
                break
        raise ValueError(f'no hover equilibrium found in a wind of {list(wind)} m/s')

    def drag_force(self, x, wind=(0.0, 0.0, 0.0), speed_sum=0.0):
        """Return the rotor plus quadratic drag force (3,) [N] ENU (without linear damping).

        Args:
            x: 12-vector state (velocity and attitude are used).
            wind: wind velocity (3,) [m/s] ENU.
            speed_sum: sum of the four rotor speeds [rad/s].
        """
        v = [float(value) - float(w) for value, w in zip(x[VEL], wind)]
        phi, theta, psi = float(x[ROLL]), float(x[PITCH]), float(x[YAW])
        trig = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi),
                math.sin(psi))
        return np.array(self._drag(v, trig, float(speed_sum)))

    def _drag(self, v_air, trig, speed_sum):
        """Plain-float rotor + quadratic drag [N] ENU of air-relative velocity ``v_air``.

        ``trig`` = (cos, sin) of roll, pitch and yaw, in that order.
        """
        vx, vy, vz = v_air
        cx, cy_, cz = self._c_quad
        fx = -cx * abs(vx) * vx
        fy = -cy_ * abs(vy) * vy
        fz = -cz * abs(vz) * vz
        k = self._k_rd * speed_sum
        if k != 0.0:
            cr, sr, cp, sp, cy, sy = trig
            # Body x and y axes in ENU (first two columns of R, body FLU -> world ENU).
            bx = (cy * cp, sy * cp, -sp)
            by = (cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr)
            vbx = bx[0] * vx + bx[1] * vy + bx[2] * vz
            vby = by[0] * vx + by[1] * vy + by[2] * vz
            fx -= k * (vbx * bx[0] + vby * by[0])
            fy -= k * (vbx * bx[1] + vby * by[1])
            fz -= k * (vbx * bx[2] + vby * by[2])
        return fx, fy, fz

    def set_mass(self, mass):
        """Change the plant mass [kg] (payload step); must be positive."""
        if not math.isfinite(mass) or mass <= 0.0:
            raise ValueError(f'mass must be a finite positive number, got {mass}')
        self._m = float(mass)

    @property
    def mass(self):
        """Current plant mass [kg]."""
        return self._m

    def derivative(self, x, u, w_bar, wind=(0.0, 0.0, 0.0), d_p=(0.0, 0.0, 0.0),
                   d_a=(0.0, 0.0, 0.0), speed_sum=0.0):
        """Return dx/dt (12-vector) for state vector ``x`` (see module docstring).

        Args:
            x: 12-vector POS, VEL, ATT, RATE.
            u: (u1 [N], u2, u3, u4 [N m]) actually produced by the rotors.
            w_bar: rotor gyroscopic speed [rad/s] (:meth:`Mixer.gyro_speed`).
            wind: wind velocity (3,) [m/s] ENU; drag acts on the air-relative velocity.
            d_p: translational disturbance (3,) [m/s^2] ENU.
            d_a: rotational disturbance (3,) [rad/s^2] on the Euler-angle accelerations.
            speed_sum: sum of the four rotor speeds [rad/s] (rotor drag only).
        """
        return np.array(self._derivative(tuple(float(v) for v in x), tuple(u), float(w_bar),
                                         tuple(wind), tuple(d_p), tuple(d_a),
                                         float(speed_sum)))

    def _derivative(self, x, u, w_bar, wind, d_p, d_a, speed_sum=0.0):
        """Plain-float version of :meth:`derivative` (tuples in, tuple out)."""
        _, _, _, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi = x
        u1, u2, u3, u4 = u
        m, jx, jy, jz, jr = self._m, self._jx, self._jy, self._jz, self._jr
        rtx, rty, rtz = self._rho_t
        rrx, rry, rrz = self._rho_r
        cphi, sphi = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        cpsi, spsi = math.cos(psi), math.sin(psi)
        a = u1 / m
        ax = a * (cphi * sth * cpsi + sphi * spsi) - rtx * (vx - wind[0]) / m + d_p[0]
        ay = a * (cphi * sth * spsi - sphi * cpsi) - rty * (vy - wind[1]) / m + d_p[1]
        az = a * cphi * cth - self._g - rtz * (vz - wind[2]) / m + d_p[2]
        if self._extra_drag:
            fx, fy, fz = self._drag((vx - wind[0], vy - wind[1], vz - wind[2]),
                                    (cphi, sphi, cth, sth, cpsi, spsi), speed_sum)
            ax += fx / m
            ay += fy / m
            az += fz / m
        ddphi = ((jy - jz) / jx * dtheta * dpsi - jr / jx * dtheta * w_bar
                 - rrx / jx * dphi + u2 / jx + d_a[0])
        ddtheta = ((jz - jx) / jy * dphi * dpsi + jr / jy * dphi * w_bar
                   - rry / jy * dtheta + u3 / jy + d_a[1])
        ddpsi = (jx - jy) / jz * dphi * dtheta - rrz / jz * dpsi + u4 / jz + d_a[2]
        return (vx, vy, vz, ax, ay, az, dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi)

    def actuate(self, u_cmd):
        """Return (u actually produced, w_bar [rad/s]) for commanded u1..u4 [N, N m].

        Instant rotors; the autopilot adds motor lag and faults around :meth:`Mixer.speeds`.
        """
        if not self.rotor_limits:
            u = np.asarray(u_cmd, dtype=float)
            speeds = np.sqrt(np.maximum(self.mixer.inverse @ u, 0.0))
            return u, Mixer.gyro_speed(speeds)
        speeds = self.mixer.rotor_speeds(u_cmd)
        return self.mixer.inputs(speeds), Mixer.gyro_speed(speeds)

    def step(self, x, u, w_bar, dt, t=0.0, wind=(0.0, 0.0, 0.0), disturbance=None,
             speed_sum=0.0):
        """Advance ``x`` by ``dt`` [s] with one classical RK4 step; return the new state.

        ``u`` (u1 [N], u2..u4 [N m]) and ``w_bar`` [rad/s] are what :meth:`actuate`
        returned; they, the wind [m/s] and ``speed_sum`` (sum of the rotor speeds [rad/s],
        for the rotor drag) are held over the step (zero-order hold).
        ``disturbance`` is None or an object with ``translational(t)`` [m/s^2] and
        ``rotational(t)`` [rad/s^2] (or ``at(t) -> (d_p, d_a)``, preferred when present),
        evaluated at each RK4 stage time.
        """
        x0 = tuple(np.asarray(x, dtype=float).tolist())
        u = tuple(u.tolist()) if isinstance(u, np.ndarray) else tuple(float(v) for v in u)
        w_bar = float(w_bar)
        wind = tuple(wind.tolist()) if isinstance(wind, np.ndarray) \
            else tuple(float(v) for v in wind)
        f = self._derivative
        if disturbance is None:
            zero = (0.0, 0.0, 0.0)
            d_mid = d_0 = d_1 = (zero, zero)
        else:
            sample = getattr(disturbance, 'at', None)
            if sample is None:
                def sample(ts):
                    return (tuple(disturbance.translational(ts)),
                            tuple(disturbance.rotational(ts)))
            d_0, d_mid, d_1 = sample(t), sample(t + 0.5 * dt), sample(t + dt)
        half = 0.5 * dt
        s = float(speed_sum)
        k1 = f(x0, u, w_bar, wind, *d_0, s)
        k2 = f(tuple(a + half * b for a, b in zip(x0, k1)), u, w_bar, wind, *d_mid, s)
        k3 = f(tuple(a + half * b for a, b in zip(x0, k2)), u, w_bar, wind, *d_mid, s)
        k4 = f(tuple(a + dt * b for a, b in zip(x0, k3)), u, w_bar, wind, *d_1, s)
        sixth = dt / 6.0
        return np.array([a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                         for a, b1, b2, b3, b4 in zip(x0, k1, k2, k3, k4)])
