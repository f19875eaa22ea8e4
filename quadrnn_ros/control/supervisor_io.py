"""What the offboard supervisor takes and returns on each tick, ROS-free.

:class:`~quadrnn_ros.control.supervisor.OffboardSupervisor` reads the latest
:class:`Measurements` (each a :class:`Sample`: a value with the stamp [s] of its message) and a
reference :class:`Sample`; it returns a :class:`StepResult`: the setpoint to publish and the
tick's :class:`Diagnostics`. Frames: ENU world, FLU body, ZYX Euler angles. The supervisor's
module re-exports them.
"""

from dataclasses import dataclass, field
import math
from typing import NamedTuple, Optional

import numpy as np

from quadrnn_ros.common import dji

# Shared read-only defaults (never written to).

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_NAN3 = np.full(3, math.nan)
_NAN3.flags.writeable = False


class Sample(NamedTuple):
    """A measurement or reference with the stamp [s] of the message that carried it."""

    value: object
    stamp: float


@dataclass
class Measurements:
    """Latest measurements, each a :class:`Sample` or None until the first message.

    Attributes:
        position: (3,) [m] ENU.
        velocity: (3,) [m/s] ENU.
        euler: (3,) ZYX (roll, pitch, yaw) [rad], body FLU -> world ENU.
        euler_rate: (3,) Euler-angle rates [rad/s] (not needed by the position law).
        flight_status: int, dji_sdk flight status (3 = in air on the M100).
        specific_force: (3,) IMU specific force [m/s^2], body FLU (``/dji_sdk/imu``
            ``linear_acceleration``: +g on z at hover), for the thrust-effectiveness estimate.
        gps_health: int 0..5, ``/dji_sdk/gps_health``; below 3 the M100 cannot fly DJI's
            horizontal-velocity brake, so the failsafe holds a level attitude instead.

    """

    position: Optional[Sample] = None
    velocity: Optional[Sample] = None
    euler: Optional[Sample] = None
    euler_rate: Optional[Sample] = None
    flight_status: Optional[Sample] = None
    gps_health: Optional[Sample] = None
    specific_force: Optional[Sample] = None


@dataclass
class Diagnostics:
    """What one tick decided, for the tuning topics and /diagnostics.

    Attributes:
        t: tick time [s].
        mode: 'disabled', 'waiting', 'active' or 'failsafe'.
        reason: why the mode is what it is (human-readable).
        reference_source: 'live', 'held', 'hover' or '' (not active).
        ramping: True while the reference ramp offset is not yet zero.
        saturated: thrust or tilt limit active on this tick (adaptation frozen).
        thrust_newtons: the law's collective thrust [N] (nan when not active).
        thrust_effectiveness: the estimate k of produced over nominal thrust the law's thrust
            was divided by before the thrust map (1 = nominal, or the estimate is off).
        position_error: e1 = x - x_ref [m] ENU (nan when not active).
        velocity_error: e2 [m/s] ENU (nan when not active).
        uncertainty_estimate: observer's D_hat [m/s^2] ENU (zeros for classical).
        robust_term: Delta_hat [m/s^2] ENU (zeros for classical).
        thrust_vector: u_p [N] ENU after the limits.
        reference_position: the commanded reference position [m] ENU.
        weight_norms: observer norms, keys of dji.WEIGHT_NORMS_LAYOUT (empty for classical).
        state_ages: age [s] of each measurement at t (nan when missing).
        reference_age: age [s] of the reference at t (nan when missing).
        failsafe_activations: number of entries into failsafe since construction.
        nonfinite_rejected: number of ticks whose setpoint was non-finite and braked instead.
        observer_resets: number of times non-finite observer weights forced a reset.
        reference_rejected: why the latest reference was not used ('' when it was, or none).
        geofence: '' or why the commanded reference was clamped to the geofence.
        guard: '' or what a guard decided (hold outside the fence, frame jump, runaway).

    """

    t: float
    mode: str
    reason: str
    reference_source: str = ''
    ramping: bool = False
    saturated: bool = False
    thrust_newtons: float = math.nan
    thrust_effectiveness: float = 1.0
    position_error: np.ndarray = field(default_factory=lambda: _NAN3)
    velocity_error: np.ndarray = field(default_factory=lambda: _NAN3)
    uncertainty_estimate: np.ndarray = field(default_factory=lambda: _ZERO3)
    robust_term: np.ndarray = field(default_factory=lambda: _ZERO3)
    thrust_vector: np.ndarray = field(default_factory=lambda: _ZERO3)
    reference_position: np.ndarray = field(default_factory=lambda: _NAN3)
    weight_norms: dict = field(default_factory=dict)
    state_ages: dict = field(default_factory=dict)
    reference_age: float = math.nan
    failsafe_activations: int = 0
    nonfinite_rejected: int = 0
    observer_resets: int = 0
    reference_rejected: str = ''
    geofence: str = ''
    guard: str = ''


class StepResult(NamedTuple):
    """Output of one tick: the setpoint to publish (None: publish nothing) and diagnostics."""

    setpoint: Optional[dji.Setpoint]
    diagnostics: Diagnostics
