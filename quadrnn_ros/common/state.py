"""The rigid-body state shared by the plant, the control laws and the tools.

State vector layout (ENU world, ZYX Euler angles; see :mod:`quadrnn_ros.common.rotations`):

========  =========  ===========================================
slice     symbol     meaning
========  =========  ===========================================
``POS``   x1         position [m], ENU
``VEL``   x2         velocity [m/s], ENU
``ATT``   zeta1      Euler angles (roll, pitch, yaw) [rad]
``RATE``  zeta2      Euler-angle rates [rad/s] (the paper uses them as body rates)
========  =========  ===========================================
"""

from dataclasses import dataclass

import numpy as np

#: Slices of the 12-vector: position [m], velocity [m/s] (ENU), ZYX Euler angles [rad],
#: Euler-angle rates [rad/s].
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATE = slice(9, 12)
STATE_SIZE = 12
#: Indices of single entries: x, y, z [m]; vx, vy, vz [m/s]; roll, pitch, yaw [rad].
X, Y, Z = 0, 1, 2
VX, VY, VZ = 3, 4, 5
ROLL, PITCH, YAW = 6, 7, 8


@dataclass
class State:
    """Rigid-body state of the quadrotor.

    Attributes:
        position: (3,) m, ENU world.
        velocity: (3,) m/s, ENU world.
        euler: (3,) rad, ZYX Euler angles (roll, pitch, yaw).
        euler_rate: (3,) rad/s, Euler-angle rates.
    """

    position: np.ndarray
    velocity: np.ndarray
    euler: np.ndarray
    euler_rate: np.ndarray

    @classmethod
    def from_vector(cls, x):
        """Build from a 12-vector laid out as POS, VEL, ATT, RATE (copies)."""
        x = np.asarray(x, dtype=float)
        return cls(x[POS].copy(), x[VEL].copy(), x[ATT].copy(), x[RATE].copy())

    @classmethod
    def hover(cls, position=(0.0, 0.0, 0.0), yaw=0.0):
        """Return a state at rest at ``position`` [m] with heading ``yaw`` [rad]."""
        return cls(np.array(position, dtype=float), np.zeros(3),
                   np.array([0.0, 0.0, float(yaw)]), np.zeros(3))

    def to_vector(self):
        """Return the 12-vector POS, VEL, ATT, RATE."""
        return np.concatenate([self.position, self.velocity, self.euler, self.euler_rate])

    def validate(self):
        """Raise ValueError naming the first field that is not a finite 3-vector."""
        for name in ('position', 'velocity', 'euler', 'euler_rate'):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,):
                raise ValueError(f'state.{name} must have shape (3,), got {value.shape}')
            if not np.all(np.isfinite(value)):
                raise ValueError(f'state.{name} must be finite, got {value.tolist()}')
