"""Tracking and effort metrics of a closed-loop run (the keys of ``evaluate --json``)."""

import math

import numpy as np

from quadrnn_ros.common.rotations import wrap_angle

#: A run whose position error ever exceeds this [m] (or goes non-finite) has diverged.
DIVERGENCE_ERROR_M = 5.0


def tracking_metrics(time, position, ref_position, yaw, ref_yaw, inputs, weights_max_abs,
                     divergence_error=DIVERGENCE_ERROR_M):
    """Summarise a run.

    Args:
        time: (N,) sample times [s].
        position, ref_position: (N, 3) actual and reference position [m], ENU.
        yaw, ref_yaw: (N,) actual and reference yaw [rad].
        inputs: (N, 4) applied u1 [N], u2..u4 [N m].
        weights_max_abs: largest |adaptive weight| seen over the run.
        divergence_error: error norm [m] above which the run counts as diverged.

    Returns:
        dict with ``rms_error_m``, ``max_error_m``, ``steady_rms_error_m`` (second half of
        the run) as [x, y, z] lists in m, ``yaw_rms_error_rad``, ``u_rms`` [u1..u4],
        ``weights_max_abs`` and ``diverged``.
    """
    time = np.asarray(time, dtype=float)
    err = np.asarray(position, dtype=float) - np.asarray(ref_position, dtype=float)
    finite = bool(np.all(np.isfinite(err))) and bool(np.all(np.isfinite(inputs)))
    if not finite:
        err = np.nan_to_num(err, nan=math.inf)
    half = time >= time[0] + 0.5 * (time[-1] - time[0])
    yaw_err = wrap_angle(np.asarray(yaw) - np.asarray(ref_yaw))
    norms = np.linalg.norm(err, axis=1)
    diverged = (not finite) or bool(norms.max() > divergence_error) \
        or not math.isfinite(weights_max_abs)

    def rms(a, axis=0):
        return np.sqrt(np.mean(np.square(a), axis=axis))

    return {
        'rms_error_m': rms(err).tolist(),
        'max_error_m': np.abs(err).max(axis=0).tolist(),
        'steady_rms_error_m': rms(err[half]).tolist(),
        'yaw_rms_error_rad': float(rms(yaw_err)),
        'u_rms': rms(np.nan_to_num(np.asarray(inputs, dtype=float))).tolist(),
        'weights_max_abs': float(weights_max_abs),
        'diverged': diverged,
    }
