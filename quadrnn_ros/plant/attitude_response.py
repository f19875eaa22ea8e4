"""The emulated attitude loops' rotational response, and the delay of the attitude command.

ROS-free. With ``attitude_emulation`` ``'first_order'`` or ``'second_order'`` the rotational
dynamics of the rigid body are replaced, after each physics step, by a response of each Euler
angle to its command (:class:`AttitudeResponse`): first order with time constants
``attitude_time_constant``, or ``ddot = wn^2 (gain cmd - angle) - 2 zeta wn dot``
(``attitude.natural_frequency``, ``attitude.damping``, ``attitude.gain``), yaw on the wrapped
error. Both are exact per tick (the command held over the tick). :class:`CommandDelay` delays
the attitude command by whole ticks before any of the three loops (``attitude.delay``).
"""

from collections import deque
import itertools
import math

import numpy as np

from quadrnn_ros.common.rotations import wrap_angle
from quadrnn_ros.common.state import ATT, RATE


def second_order_transition(natural_frequency, damping, dt):
    """Return the exact one-tick transition (2, 2) of ``e'' = -wn^2 e - 2 zeta wn e'``.

    ``expm(A dt)`` with ``A = [[0, 1], [-wn^2, -2 zeta wn]]``, acting on (error [rad], rate
    [rad/s]); exact for every damping (under-, critically and over-damped).

    Args:
        natural_frequency: wn [rad/s] > 0.
        damping: zeta [-] >= 0.
        dt: tick [s] > 0.
    """
    wn, zeta, dt = float(natural_frequency), float(damping), float(dt)
    if not (math.isfinite(wn) and wn > 0.0 and math.isfinite(zeta) and zeta >= 0.0
            and math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'need wn > 0, zeta >= 0, dt > 0; got {wn}, {zeta}, {dt}')
    sigma = zeta * wn
    q2 = wn * wn * (zeta * zeta - 1.0)
    x2 = q2 * dt * dt
    if abs(x2) < 1e-8:
        cosh_q = 1.0 + 0.5 * x2
        sinh_q = dt * (1.0 + x2 / 6.0)
    elif q2 > 0.0:
        q = math.sqrt(q2)
        cosh_q, sinh_q = math.cosh(q * dt), math.sinh(q * dt) / q
    else:
        q = math.sqrt(-q2)
        cosh_q, sinh_q = math.cos(q * dt), math.sin(q * dt) / q
    # expm(A dt) = exp(-sigma dt) (cosh(q dt) I + sinh(q dt)/q (A + sigma I)), (A + sigma I)^2
    # = q^2 I.
    decay = math.exp(-sigma * dt)
    return decay * np.array([[cosh_q + sinh_q * sigma, sinh_q],
                             [-sinh_q * wn * wn, cosh_q - sinh_q * sigma]])


class AttitudeResponse:
    """The first- or second-order attitude response of an emulated attitude loop.

    Args:
        config: the :class:`~quadrnn_ros.plant.autopilot_config.AutopilotConfig`
            (``attitude_emulation`` 'first_order' or 'second_order' and its settings).
        dt: physics tick [s].

    Attributes:
        first_order: True for the first-order response, else the second-order one.
        gain: (3,) steady-state gains of the second-order response (commanded to reached).
    """

    def __init__(self, config, dt):
        """Precompute the exact per-tick decay or transition of each Euler angle."""
        self.dt = dt
        self.first_order = config.attitude_emulation == 'first_order'
        self._first_order_decay = np.exp(-dt / np.asarray(config.attitude_time_constant,
                                                          dtype=float))
        self.gain = np.asarray(config.attitude_gain, dtype=float)
        self._second_order_transition = np.array([
            second_order_transition(wn, zeta, dt)
            for wn, zeta in zip(config.attitude_natural_frequency, config.attitude_damping)])

    def apply(self, x, x_new, command):
        """Overwrite the attitude and its rates in ``x_new`` with the response over one tick.

        ``x``: the state vector at the start of the tick; ``command``: the (delayed) desired
        (roll, pitch, yaw) [rad] held over the tick.
        """
        if self.first_order:
            error = wrap_angle(x[ATT] - command)
            decay = self._first_order_decay
            x_new[ATT] = wrap_angle(command + error * decay)
            x_new[RATE] = -error * (1.0 - decay) / self.dt
        else:
            target = self.gain * command
            error = wrap_angle(x[ATT] - target)
            rate = x[RATE]
            phi = self._second_order_transition
            x_new[ATT] = wrap_angle(target + phi[:, 0, 0] * error + phi[:, 0, 1] * rate)
            x_new[RATE] = phi[:, 1, 0] * error + phi[:, 1, 1] * rate


class CommandDelay:
    """A transport delay of whole ticks on the desired attitude (first in, first out).

    Args:
        ticks: delay in physics ticks, >= 1.
        initial: the desired (roll, pitch, yaw) [rad] the delay line starts filled with.
    """

    def __init__(self, ticks, initial):
        """Fill the line with ``ticks`` copies of ``initial``."""
        self._fifo = deque(np.array(initial) for _ in range(ticks))

    def fill(self, desired):
        """Refill the whole line with copies of ``desired`` (a settled command)."""
        for i in range(len(self._fifo)):
            self._fifo[i] = desired.copy()

    def push(self, desired):
        """Enter this tick's command and return the one entered ``ticks`` ticks ago."""
        self._fifo.append(desired)
        return self._fifo.popleft()

    def peek(self, n, desired):
        """Return the ``n`` commands :meth:`push` would return for ``n`` pushes of ``desired``."""
        fifo = self._fifo
        out = list(itertools.islice(fifo, n))
        return out + [desired] * (n - len(out))
