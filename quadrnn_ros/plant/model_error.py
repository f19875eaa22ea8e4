"""The controller-side parametric error: a relative error of the nominal m, J and damping.

ROS-free. :class:`ModelError` states how far the controller's nominal parameters are from the
plant's (the paper's -20 % case by default) and applies it to a plant value.
"""

from dataclasses import dataclass

import numpy as np

from quadrnn_ros.common.checks import finite_number as _finite

_MODEL_ERROR_KINDS = ('mass', 'inertia', 'damping')


@dataclass(frozen=True)
class ModelError:
    """Relative error of the controller's nominal parameters against the plant's.

    ``controller value = plant value * (1 + factor)``: the default -0.2 is the
    paper's -20 % case (section V), i.e. the controller believes the mass,
    inertia and damping to be 20 % lower than they are. Each factor must be
    finite and > -1 (so the controller's value keeps the plant's sign).

    Attributes:
        mass: factor on the mass m [dimensionless].
        inertia: factor on the inertias Jx, Jy, Jz [dimensionless].
        damping: factor on the drag coefficients rho [dimensionless].

    """

    mass: float = -0.2
    inertia: float = -0.2
    damping: float = -0.2

    def __post_init__(self):
        """Validate the factors (see the class docstring)."""
        for name in _MODEL_ERROR_KINDS:
            value = _finite(name, getattr(self, name))
            if value <= -1.0:
                raise ValueError(f'{name} factor must be > -1, got {value}')
            object.__setattr__(self, name, value)

    def apply(self, value, kind: str):
        """Return the controller's value of a plant parameter (same units as ``value``).

        Args:
            value: plant value (float or array, e.g. kg, kg m^2, kg/s); finite.
            kind: ``'mass'``, ``'inertia'`` or ``'damping'``.

        Returns:
            ``value * (1 + factor)``: a float for a scalar, a new array for an array.

        """
        if kind not in _MODEL_ERROR_KINDS:
            raise ValueError(f'kind must be one of {list(_MODEL_ERROR_KINDS)}, got {kind!r}')
        scale = 1.0 + getattr(self, kind)
        if np.ndim(value) == 0:
            return _finite('value', value) * scale
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f'value must be finite numbers, got {value!r}') from None
        if not np.isfinite(arr).all():
            raise ValueError(f'value must be finite, got {arr.tolist()}')
        return arr * scale
