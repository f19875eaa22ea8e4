"""The exact discretisation of the unit Dryden filters (the coefficients of a turbulence step).

Pure functions of the dimensionless step ``lam = V dt / L`` (distance flown over the scale
length), used by :class:`~quadrnn_ros.plant.disturbance.DrydenTurbulence`: the first-order
filter (u) as an AR(1), the second-order filters (v, w) as a 2-state recursion whose noise has
the exact covariance of the integrated continuous noise; and the constants of the unit filters
(output row, Cholesky factor of the stationary state covariance).
"""

import math

_SQRT3 = math.sqrt(3.0)
#: Output row (C1, C2) of the unit-variance second-order Dryden filter.
C1 = _SQRT3
C2 = 1.0 - _SQRT3
#: Cholesky factor [[P11, 0], [P21, P22]] of the stationary state covariance
#: [[1/2, 1/4], [1/4, 1/4]] of the unit second-order filter.
P11 = math.sqrt(0.5)
P21 = 0.25 / P11
P22 = math.sqrt(0.25 - P21 * P21)
# Below this the incomplete-gamma tails are summed as series (avoids cancellation).
_SERIES_LIMIT = 0.5


def _gamma_p123(x):
    """Return the regularised lower incomplete gamma ``P(k, x)`` for k = 1, 2, 3, x >= 0.

    ``P(k, x) = 1 - exp(-x) sum_{j<k} x^j / j!``; for small x the tails
    ``exp(-x) sum_{j>=k} x^j / j!`` are summed directly so there is no cancellation.
    """
    e = math.exp(-x)
    if x >= _SERIES_LIMIT:
        p1 = -math.expm1(-x)
        p2 = p1 - x * e
        return p1, p2, p2 - 0.5 * x * x * e
    term = x * x * x / 6.0
    tail = 0.0
    j = 3
    while term > 1e-17 * (tail + term):
        tail += term
        j += 1
        term *= x / j
    tail3 = tail + term
    tail2 = tail3 + 0.5 * x * x
    return -math.expm1(-x), e * tail2, e * tail3


def first_order_coefficients(lam):
    """Return ``(phi, gain)`` of the unit-variance AR(1) exact discretisation at step ``lam``.

    ``lam = V dt / L`` is the dimensionless step (distance flown over the scale length).
    """
    return math.exp(-lam), math.sqrt(-math.expm1(-2.0 * lam))


def second_order_coefficients(lam):
    """Return ``(e, lam e, l11, l21, l22)`` for the unit second-order Dryden filter.

    The filter in dimensionless time (see :class:`~quadrnn_ros.plant.disturbance.
    DrydenTurbulence`) is
    ``z1' = -z1 + n``, ``z2' = -z2 + z1`` with unit white noise ``n``; its exact
    discretisation over ``lam`` is ``z(k+1) = Phi z(k) + Lq eps`` with
    ``Phi = exp(-lam) [[1, 0], [lam, 1]]`` and ``Lq = [[l11, 0], [l21, l22]]`` the
    Cholesky factor of ``Qd = [[P(1,2lam)/2, P(2,2lam)/4], [P(2,2lam)/4, P(3,2lam)/4]]``.
    """
    e = math.exp(-lam)
    p1, p2, p3 = _gamma_p123(2.0 * lam)
    l11 = math.sqrt(0.5 * p1)
    l21 = 0.25 * p2 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(0.25 * p3 - l21 * l21, 0.0))
    return e, lam * e, l11, l21, l22
