"""External disturbances and wind for the plant.

ENU world frame and SI units unless a docstring says otherwise. The plant takes additive
accelerations, ``d_p`` [m/s^2] (ENU) and ``d_a`` [rad/s^2] on the Euler angles, as in paper
eq. 13-14 (:class:`SinusoidalDisturbance`), and a wind velocity ``v_wind`` [m/s, ENU] that it
turns into drag itself (:class:`Wind`, :class:`DrydenTurbulence`, :class:`GustStep`). The
Dryden filters' discretisation is :mod:`quadrnn_ros.plant.dryden`; the controller-side
parametric error :class:`~quadrnn_ros.plant.model_error.ModelError`.

Time comes in as arguments; nothing reads a clock. Random processes use a seeded
``numpy.random.Generator`` and are reproducible.
"""

import math

import numpy as np

from quadrnn_ros.common.checks import finite_number as _finite, finite_vector
from quadrnn_ros.plant.dryden import (C1, C2, first_order_coefficients, P11, P21, P22,
                                      second_order_coefficients)

#: Wind of the paper's hardware run (section VI): 10.26 km/h, in m/s.
PAPER_WIND_SPEED_MPS = 10.26 / 3.6
#: Direction the paper's wind blew towards (south-west), ENU azimuth [deg] from east, CCW.
PAPER_WIND_BLOWING_TOWARDS_DEG = 225.0

_FOOT_M = 0.3048
_LOW_ALTITUDE_MIN_FT = 10.0
_LOW_ALTITUDE_MAX_FT = 1000.0
# Standard normals drawn per step: 1 (u) + 2 (v) + 2 (w) filter inputs.
_NOISE_PER_STEP = 5
_NOISE_BLOCK = 256


def _positive(name, value):
    """Return ``value`` as a finite float > 0 or raise ValueError naming ``name``."""
    value = _finite(name, value)
    if value <= 0.0:
        raise ValueError(f'{name} must be > 0, got {value}')
    return value


def _floats3(name, value):
    """Unpack a length-3 sequence into three finite floats, cheaply (hot path)."""
    try:
        if isinstance(value, np.ndarray):
            value = value.tolist()
        a, b, c = value
        a, b, c = float(a), float(b), float(c)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be 3 finite numbers, got {value!r}') from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f'{name} must be finite, got {[a, b, c]}')
    return a, b, c


def _flag(name, value):
    """Return ``value`` if it is a bool, else raise ValueError naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f'{name} must be True or False, got {value!r}')
    return bool(value)


class SinusoidalDisturbance:
    """The paper's simulation disturbance ``amplitude * sin(omega t)`` on every axis.

    Section V applies ``0.2 sin(0.6 t)`` to each axis of both subsystems: the
    same value on x, y, z [m/s^2, ENU] and on roll, pitch, yaw [rad/s^2].

    Args:
        amplitude: peak value, >= 0, in m/s^2 (translational) and rad/s^2 (rotational).
        omega: angular frequency [rad/s], >= 0.
        translational: whether ``translational(t)`` is non-zero.
        rotational: whether ``rotational(t)`` is non-zero.

    """

    def __init__(self, amplitude=0.2, omega=0.6, translational=True, rotational=True):
        """Validate and store the parameters (see the class docstring)."""
        self._amplitude = _finite('amplitude', amplitude)
        if self._amplitude < 0.0:
            raise ValueError(f'amplitude must be >= 0, got {self._amplitude}')
        self._omega = _finite('omega', omega)
        if self._omega < 0.0:
            raise ValueError(f'omega must be >= 0 rad/s, got {self._omega}')
        self._translational = _flag('translational', translational)
        self._rotational = _flag('rotational', rotational)

    @property
    def amplitude(self) -> float:
        """Peak value [m/s^2 translational, rad/s^2 rotational]."""
        return self._amplitude

    @property
    def omega(self) -> float:
        """Angular frequency [rad/s]."""
        return self._omega

    @property
    def translational_enabled(self) -> bool:
        """Whether the translational disturbance is applied."""
        return self._translational

    @property
    def rotational_enabled(self) -> bool:
        """Whether the rotational disturbance is applied."""
        return self._rotational

    def _value(self, t, enabled):
        """Return the (3,) disturbance at ``t`` [s], or zeros when not ``enabled``."""
        t = _finite('t', t)
        if not enabled:
            return np.zeros(3)
        return np.full(3, self._amplitude * math.sin(self._omega * t))

    def translational(self, t: float) -> np.ndarray:
        """Return ``d_p(t)``, (3,) acceleration [m/s^2] in ENU; zeros when disabled."""
        return self._value(t, self._translational)

    def at(self, t: float) -> tuple:
        """Return ``(d_p, d_a)`` at ``t`` [s] as two 3-tuples of floats (the plant's fast path).

        Units as :meth:`translational` [m/s^2, ENU] and :meth:`rotational` [rad/s^2].
        """
        value = self._amplitude * math.sin(self._omega * t)
        d_p = (value, value, value) if self._translational else (0.0, 0.0, 0.0)
        d_a = (value, value, value) if self._rotational else (0.0, 0.0, 0.0)
        return d_p, d_a

    def rotational(self, t: float) -> np.ndarray:
        """Return ``d_a(t)``, (3,) [rad/s^2] on (roll, pitch, yaw); zeros when disabled."""
        return self._value(t, self._rotational)


class DrydenTurbulence:
    """Dryden turbulence (MIL-F-8785C form), discrete, stateful and seeded.

    Continuous model, with ``V`` the airspeed [m/s] and white noise input::

        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2
        H_w(s) = sigma_w sqrt(L_w / (pi V)) (1 + sqrt(3) (L_w / V) s) / (1 + (L_w / V) s)^2

    Discretisation: each filter is written in the dimensionless distance
    ``xi / L`` (Taylor's frozen-turbulence hypothesis: the gust field is fixed
    in the air and flown through at ``V``) as a state-space model with unit
    output variance, and is discretised exactly over the step
    ``lam = V dt / L``: the transition is the matrix exponential and the
    discrete noise has the exact covariance of the integrated continuous noise.
    At constant ``V`` the samples are therefore exact samples of the continuous
    process at any ``dt``, with stationary standard deviation ``sigma``; the
    state is also started from the stationary distribution. Because the state's
    stationary covariance does not depend on ``V``, a varying airspeed only
    changes how fast the field is traversed. Coefficients are cached and only
    recomputed when ``dt`` changes or ``V`` drifts by more than
    ``airspeed_rtol`` (relative) from the value they were computed for.

    Frame (a simplification, documented here once): the output ``(u, v, w)`` is
    in the mean-wind axes: ``u`` horizontal along the mean wind, ``v``
    horizontal and 90 deg counter-clockwise (to the left looking downwind),
    ``w`` vertical up. MIL-F-8785C defines them on the aircraft's relative-wind
    axes; for a slow multirotor the mean wind dominates the relative wind, and
    :class:`Wind` rotates ``(u, v, w)`` into ENU. Without a mean wind, ``u, v,
    w`` coincide with east, north, up.

    Args:
        sigma: (3,) turbulence intensities ``(sigma_u, sigma_v, sigma_w)`` [m/s], >= 0.
        length_scale: (3,) scale lengths ``(L_u, L_v, L_w)`` [m], > 0.
        airspeed_floor: lower bound [m/s], > 0, applied to ``V`` (Dryden is
            singular at ``V = 0``, e.g. in hover without wind).
        seed: integer seed, >= 0, of the ``numpy.random.Generator``.
        airspeed_rtol: relative airspeed change, >= 0, that triggers a
            recomputation of the coefficients (0 recomputes on every change).

    """

    def __init__(self, sigma, length_scale, airspeed_floor=1.0, seed=0, airspeed_rtol=0.01):
        """Validate the parameters and reset the state (see the class docstring)."""
        self._sigma = finite_vector('sigma', sigma)
        if (self._sigma < 0.0).any():
            raise ValueError(f'sigma must be >= 0 m/s, got {self._sigma.tolist()}')
        self._length_scale = finite_vector('length_scale', length_scale)
        if (self._length_scale <= 0.0).any():
            raise ValueError(f'length_scale must be > 0 m, got {self._length_scale.tolist()}')
        self._airspeed_floor = _positive('airspeed_floor', airspeed_floor)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f'seed must be an integer >= 0, got {seed!r}')
        self._seed = int(seed)
        self._airspeed_rtol = _finite('airspeed_rtol', airspeed_rtol)
        if self._airspeed_rtol < 0.0:
            raise ValueError(f'airspeed_rtol must be >= 0, got {self._airspeed_rtol}')
        self._su, self._sv, self._sw = (float(v) for v in self._sigma)
        self._inv_l = tuple(1.0 / float(v) for v in self._length_scale)
        self._cache_dt = None
        self._cache_v = None
        self._coef = None
        self.reset()

    @staticmethod
    def low_altitude_defaults(altitude_m, wind_speed_at_6m) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(sigma [m/s], length_scale [m])``, each (3,) in (u, v, w) order.

        MIL-F-8785C low-altitude model (also MIL-HDBK-1797 for this form), with
        ``h`` the altitude in feet and ``W20`` the mean wind speed at 20 ft (6 m)::

            L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2          [ft]
            sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

        ``h`` is converted from metres; below 10 ft the model is evaluated at
        10 ft (as e.g. MATLAB's Dryden block does), and above 1000 ft the
        low-altitude model does not apply (ValueError). The sigmas come out in
        the units of ``wind_speed_at_6m`` (m/s); W20 = 15, 30, 45 kt are the
        standard light, moderate and severe levels.

        Args:
            altitude_m: height above ground [m], 0 <= h <= 304.8 (1000 ft).
            wind_speed_at_6m: mean wind speed at 6 m (20 ft) above ground [m/s], >= 0.

        """
        altitude_m = _finite('altitude_m', altitude_m)
        if altitude_m < 0.0 or altitude_m > _LOW_ALTITUDE_MAX_FT * _FOOT_M:
            raise ValueError('altitude_m must be within [0, 304.8] m (the low-altitude model '
                             f'is for h <= 1000 ft), got {altitude_m}')
        w20 = _finite('wind_speed_at_6m', wind_speed_at_6m)
        if w20 < 0.0:
            raise ValueError(f'wind_speed_at_6m must be >= 0 m/s, got {w20}')
        h_ft = max(altitude_m / _FOOT_M, _LOW_ALTITUDE_MIN_FT)
        base = 0.177 + 0.000823 * h_ft
        l_uv = h_ft / base ** 1.2 * _FOOT_M
        sigma_w = 0.1 * w20
        sigma_uv = sigma_w / base ** 0.4
        return (np.array([sigma_uv, sigma_uv, sigma_w]),
                np.array([l_uv, l_uv, h_ft * _FOOT_M]))

    @classmethod
    def from_low_altitude(cls, altitude_m, wind_speed_at_6m, airspeed_floor=1.0, seed=0,
                          airspeed_rtol=0.01) -> 'DrydenTurbulence':
        """Build a model with :meth:`low_altitude_defaults` (m, m/s); other args as the class."""
        sigma, length_scale = cls.low_altitude_defaults(altitude_m, wind_speed_at_6m)
        return cls(sigma, length_scale, airspeed_floor=airspeed_floor, seed=seed,
                   airspeed_rtol=airspeed_rtol)

    @property
    def sigma(self) -> np.ndarray:
        """Intensities (sigma_u, sigma_v, sigma_w) [m/s], read-only (3,) array."""
        return self._sigma

    @property
    def length_scale(self) -> np.ndarray:
        """Scale lengths (L_u, L_v, L_w) [m], read-only (3,) array."""
        return self._length_scale

    @property
    def airspeed_floor(self) -> float:
        """Lower bound applied to the airspeed [m/s]."""
        return self._airspeed_floor

    @property
    def seed(self) -> int:
        """Seed of the random generator."""
        return self._seed

    def reset(self):
        """Restart the generator from the seed and redraw the state from stationarity.

        After ``reset()`` the same calls give the same outputs as after construction.
        """
        self._rng = np.random.default_rng(self._seed)
        e = self._rng.standard_normal(_NOISE_PER_STEP).tolist()
        self._xu = e[0]
        self._xv1 = P11 * e[1]
        self._xv2 = P21 * e[1] + P22 * e[2]
        self._xw1 = P11 * e[3]
        self._xw2 = P21 * e[3] + P22 * e[4]
        self._noise = []
        self._noise_index = 0

    def _coefficients(self, dt, airspeed):
        """Return the cached discretisation for (dt [s], airspeed [m/s]), refreshing it."""
        cached_v = self._cache_v
        if (dt != self._cache_dt or cached_v is None
                or abs(airspeed - cached_v) > self._airspeed_rtol * cached_v):
            step = dt * airspeed
            inv_lu, inv_lv, inv_lw = self._inv_l
            self._coef = (first_order_coefficients(step * inv_lu)
                          + second_order_coefficients(step * inv_lv)
                          + second_order_coefficients(step * inv_lw))
            self._cache_dt = dt
            self._cache_v = airspeed
        return self._coef

    def _advance(self, dt, airspeed):
        """Advance one step and return ``(u, v, w)`` [m/s] as floats (inputs pre-checked)."""
        if airspeed < self._airspeed_floor:
            airspeed = self._airspeed_floor
        (phu, gu, ev, lev, v11, v21, v22,
         ew, lew, w11, w21, w22) = self._coefficients(dt, airspeed)
        index = self._noise_index
        if index >= len(self._noise):
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, _NOISE_PER_STEP)).tolist()
            index = 0
        n0, n1, n2, n3, n4 = self._noise[index]
        self._noise_index = index + 1
        self._xu = xu = phu * self._xu + gu * n0
        xv1, xw1 = self._xv1, self._xw1
        self._xv1 = ev * xv1 + v11 * n1
        self._xv2 = xv2 = lev * xv1 + ev * self._xv2 + v21 * n1 + v22 * n2
        self._xw1 = ew * xw1 + w11 * n3
        self._xw2 = xw2 = lew * xw1 + ew * self._xw2 + w21 * n3 + w22 * n4
        return (self._su * xu,
                self._sv * (C1 * self._xv1 + C2 * xv2),
                self._sw * (C1 * self._xw1 + C2 * xw2))

    def chunk_args(self, dt):
        """Return the turbulence argument of ``_plant_kernel.chunk`` (None: not cached at dt).

        (the 20 constants, the state, the noise rows, the next row); see
        :meth:`chunk_done`.
        """
        if dt != self._cache_dt or self._cache_v is None:
            return None
        return ((self._su, self._sv, self._sw, self._airspeed_floor, self._airspeed_rtol,
                 self._cache_v) + self._coef + (C1, C2),
                (self._xu, self._xv1, self._xv2, self._xw1, self._xw2),
                self._noise, self._noise_index)

    def chunk_done(self, state, index):
        """Take the state (5 floats) and the next noise row after ``_plant_kernel.chunk``."""
        self._xu, self._xv1, self._xv2, self._xw1, self._xw2 = state
        self._noise_index = index

    def step(self, dt: float, airspeed: float) -> np.ndarray:
        """Advance by ``dt`` [s] at ``airspeed`` [m/s]; return (3,) gust (u, v, w) [m/s].

        The gust is in the mean-wind axes (see the class docstring); ``airspeed``
        must be finite and >= 0 and is floored at ``airspeed_floor``.
        """
        return np.array(self._advance(_checked_dt(dt), _checked_airspeed(airspeed)))


def _checked_dt(dt):
    """Return ``dt`` [s] as a float after checking it is finite and > 0."""
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f'dt must be a finite number > 0 s, got {dt!r}') from None
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f'dt must be a finite number > 0 s, got {dt!r}')
    return dt


def _checked_airspeed(airspeed):
    """Return ``airspeed`` [m/s] as a float after checking it is finite and >= 0."""
    try:
        airspeed = float(airspeed)
    except (TypeError, ValueError):
        raise ValueError(f'airspeed must be a finite number >= 0 m/s, got {airspeed!r}') from None
    if not (airspeed >= 0.0 and math.isfinite(airspeed)):
        raise ValueError(f'airspeed must be a finite number >= 0 m/s, got {airspeed!r}')
    return airspeed


def wind_from_speed_direction(speed_mps, blowing_towards_deg) -> np.ndarray:
    """Return the ENU mean-wind vector (3,) [m/s] for a speed and a direction.

    ``blowing_towards_deg`` is the direction the air moves TO, as an ENU
    azimuth in degrees counter-clockwise from east: 0 = towards east,
    90 = towards north, 225 = towards south-west. (Meteorological reports give
    the direction the wind comes FROM, clockwise from north: convert first.)
    The vertical component is zero. The paper's case is
    ``wind_from_speed_direction(PAPER_WIND_SPEED_MPS, PAPER_WIND_BLOWING_TOWARDS_DEG)``.

    Args:
        speed_mps: horizontal wind speed [m/s], >= 0.
        blowing_towards_deg: ENU azimuth [deg] the wind blows towards.

    """
    speed = _finite('speed_mps', speed_mps)
    if speed < 0.0:
        raise ValueError(f'speed_mps must be >= 0 m/s, got {speed}')
    azimuth = math.radians(_finite('blowing_towards_deg', blowing_towards_deg))
    return np.array([speed * math.cos(azimuth), speed * math.sin(azimuth), 0.0])


class Wind:
    """Total wind velocity in ENU: a constant mean plus optional Dryden turbulence.

    ``v_wind = mean + R(chi) gust``, where ``gust`` is the turbulence output in
    the mean-wind axes and ``R(chi)`` the rotation about up by the mean wind's
    horizontal azimuth ``chi`` (0 = towards east; ``chi = 0`` when the mean
    wind has no horizontal part). The turbulence sees the airspeed
    ``|velocity - mean|`` (floored by the turbulence model).

    Args:
        mean: (3,) mean wind velocity [m/s], ENU (see :func:`wind_from_speed_direction`).
        turbulence: a :class:`DrydenTurbulence`, or None for a steady wind.

    """

    def __init__(self, mean=(0.0, 0.0, 0.0), turbulence=None):
        """Validate and store the parameters (see the class docstring)."""
        self._mean = finite_vector('mean', mean)
        if turbulence is not None and not isinstance(turbulence, DrydenTurbulence):
            raise ValueError('turbulence must be a DrydenTurbulence or None, got '
                             f'{type(turbulence).__name__}')
        self._turbulence = turbulence
        self._mx, self._my, self._mz = (float(v) for v in self._mean)
        horizontal = math.hypot(self._mx, self._my)
        if horizontal > 0.0:
            self._cos, self._sin = self._mx / horizontal, self._my / horizontal
        else:
            self._cos, self._sin = 1.0, 0.0

    @property
    def mean(self) -> np.ndarray:
        """Mean wind velocity [m/s], ENU, read-only (3,) array."""
        return self._mean

    @property
    def turbulence(self) -> 'DrydenTurbulence | None':
        """The turbulence model, or None."""
        return self._turbulence

    def reset(self):
        """Reset the turbulence (if any) to its seeded initial state."""
        if self._turbulence is not None:
            self._turbulence.reset()

    def step(self, dt: float, position, velocity) -> np.ndarray:
        """Advance by ``dt`` [s]; return the (3,) total wind velocity [m/s] in ENU.

        Args:
            dt: time step [s], > 0.
            position: (3,) vehicle position [m], ENU. Checked but not used yet:
                it is part of the interface for spatially varying wind (shear).
            velocity: (3,) vehicle velocity [m/s], ENU, giving the airspeed.

        """
        dt = _checked_dt(dt)
        _floats3('position', position)
        vx, vy, vz = _floats3('velocity', velocity)
        if self._turbulence is None:
            return np.array((self._mx, self._my, self._mz))
        rx, ry, rz = vx - self._mx, vy - self._my, vz - self._mz
        u, v, w = self._turbulence._advance(dt, math.sqrt(rx * rx + ry * ry + rz * rz))
        c, s = self._cos, self._sin
        return np.array((self._mx + c * u - s * v, self._my + s * u + c * v, self._mz + w))

    def chunk_args(self, dt):
        """Return (mean, turbulence) of ``_plant_kernel.chunk``, or None if it cannot run.

        ``mean``: (mx, my, mz [m/s], cos, sin) of the mean wind; ``turbulence``: None or
        :meth:`DrydenTurbulence.chunk_args` (None there: a Python tick first).
        """
        mean = (self._mx, self._my, self._mz, self._cos, self._sin)
        if self._turbulence is None:
            return mean, None
        turbulence = self._turbulence.chunk_args(dt)
        return None if turbulence is None else (mean, turbulence)

    def step_floats(self, dt, x, y, z, vx, vy, vz):
        """:meth:`step` for the hot path: ``dt`` already checked, position and velocity floats.

        The same arithmetic as :meth:`step` (same numbers); returns a tuple (3,) [m/s] ENU.

        Raises:
            ValueError: if the position or the velocity is not finite (as :meth:`step`).
        """
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise ValueError(f'position must be 3 finite numbers, got {[x, y, z]!r}')
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz)):
            raise ValueError(f'velocity must be 3 finite numbers, got {[vx, vy, vz]!r}')
        if self._turbulence is None:
            return (self._mx, self._my, self._mz)
        rx, ry, rz = vx - self._mx, vy - self._my, vz - self._mz
        u, v, w = self._turbulence._advance(dt, math.sqrt(rx * rx + ry * ry + rz * rz))
        c, s = self._cos, self._sin
        return (self._mx + c * u - s * v, self._my + s * u + c * v, self._mz + w)


class GustStep:
    """A step change of wind velocity: ``delta`` from ``start_time`` on (fault injection).

    Args:
        start_time: time [s] from which the gust is present (inclusive).
        delta: (3,) added wind velocity [m/s], ENU.

    """

    def __init__(self, start_time, delta):
        """Validate and store the parameters (see the class docstring)."""
        self._start_time = _finite('start_time', start_time)
        self._delta = finite_vector('delta', delta)

    @property
    def start_time(self) -> float:
        """Onset time [s]."""
        return self._start_time

    @property
    def delta(self) -> np.ndarray:
        """Added wind velocity [m/s], ENU, read-only (3,) array."""
        return self._delta

    def velocity(self, t: float) -> np.ndarray:
        """Return the added wind (3,) [m/s, ENU] at ``t`` [s]: ``delta`` if t >= start, else 0."""
        if _finite('t', t) >= self._start_time:
            return self._delta.copy()
        return np.zeros(3)
