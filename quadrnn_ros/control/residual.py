"""The measured residual acceleration the residual-trained observer learns from.

ROS-free. The IMU's specific force ``f`` (body FLU), rotated into ENU, is the thrust per unit
mass along the body z axis ``b3`` plus the external force per unit mass ``D``. Taking ``D``
horizontal (the wind's and the drag's force on a near-level vehicle), the vertical part gives
the thrust and the horizontal part then gives ``D_xy = (R f)_xy - (R f)_z b3_xy / b3_z``: in a
still hover, the wind the tilt leans into. Adding the nominal linear damping the law models
gives the law's uncertainty on x and y, with no attitude-loop lag in it (the measured attitude,
not the commanded one, rotates it). docs/method.md, 'The residual-trained observer'.
"""

import math

import numpy as np

from quadrnn_ros.common.rotations import euler_to_matrix


#: Smallest body-z component along world z (cos of the tilt) the residual is computed at.
MIN_B3_Z = 0.5


class ResidualAcceleration:
    """Residual acceleration [m/s^2] ENU from fresh IMU samples, once per sample.

    Args:
        mass: nominal mass [kg] (> 0); damping: nominal linear damping (3,) [N s/m].
    """

    def __init__(self, mass, damping):
        """Keep the nominal damping per unit mass [1/s]."""
        self._rho_over_m = np.asarray(damping, dtype=float) / float(mass)
        self._stamp = None
        self.samples_used = 0

    def measure(self, t, sample, euler, velocity, timeout):
        """Return the residual (3,) [m/s^2] ENU with z NaN (not learnt), or None.

        Args:
            t: tick time [s]; timeout: largest age [s] of a usable sample.
            sample: :class:`~quadrnn_ros.control.supervisor_io.Sample` of the specific force
                (3,) [m/s^2] body FLU, or None.
            euler: measured (roll, pitch, yaw) [rad]; velocity: measured (3,) [m/s] ENU.

        None when there is no sample, it was used already, it is stale or not finite.
        """
        if sample is None or sample.stamp == self._stamp:
            return None
        self._stamp = sample.stamp
        try:
            force = np.asarray(sample.value, dtype=float).reshape(3)
            age = abs(t - float(sample.stamp))
        except (TypeError, ValueError):
            return None
        if not (age <= timeout and np.isfinite(force).all()):
            return None
        rotation = euler_to_matrix(float(euler[0]), float(euler[1]), float(euler[2]))
        world = rotation @ force
        b3 = rotation[:, 2]
        if not b3[2] > MIN_B3_Z:
            return None
        residual = self._rho_over_m * np.asarray(velocity, dtype=float)
        residual[:2] += world[:2] - world[2] * b3[:2] / b3[2]
        residual[2] = math.nan
        if not np.isfinite(residual[:2]).all():
            return None
        self.samples_used += 1
        return residual
