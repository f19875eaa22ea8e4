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


#: Limit-cycle detector (:func:`limit_cycle`): the band it looks in [Hz] (above the references'
#: own tilt content, below the 25 Hz Nyquist frequency of a 50 Hz setpoint stream), the smallest
#: oscillation amplitude [rad] that counts, and the share of the band's power that one spectral
#: peak must hold (a limit cycle is narrow-band; sensor noise through the gains is broad-band).
LIMIT_CYCLE_BAND_HZ = (0.5, 20.0)
LIMIT_CYCLE_AMPLITUDE_RAD = math.radians(1.0)
LIMIT_CYCLE_PEAK_SHARE = 0.5


def _spectral_peak(signal, rate, band):
    """Return (amplitude [signal units], frequency [Hz], peak share) of the band's largest peak.

    Hann window; the amplitude is that of the sinusoid whose main lobe (the peak bin and two
    bins either side) carries the same power (for a Hann window a sinusoid of amplitude A puts
    3 A^2 N^2 / 32 in its one-sided main lobe, wherever it falls between bins).
    """
    n = len(signal)
    x = np.asarray(signal, dtype=float)
    x = x - x.mean()
    spectrum = np.fft.rfft(x * np.hanning(n))
    power = np.abs(spectrum) ** 2
    freqs = np.fft.rfftfreq(n, 1.0 / rate)
    inside = (freqs >= band[0]) & (freqs <= band[1])
    if not inside.any():
        return 0.0, math.nan, 0.0
    band_power = float(power[inside].sum())
    if band_power <= 0.0:
        return 0.0, math.nan, 0.0
    masked = np.where(inside, power, 0.0)
    peak = int(np.argmax(masked))
    lobe = float(masked[max(peak - 2, 0):peak + 3].sum())
    amplitude = math.sqrt(32.0 * lobe / 3.0) / n
    return amplitude, float(freqs[peak]), lobe / band_power


def limit_cycle(time, tilt, start=0.0, band=LIMIT_CYCLE_BAND_HZ,
                amplitude=LIMIT_CYCLE_AMPLITUDE_RAD, share=LIMIT_CYCLE_PEAK_SHARE):
    """Detect a sustained oscillation of the commanded tilt.

    Definition: for the commanded roll and for the pitch (each alone), after ``start`` [s], in
    each half of that window separately, the largest peak of the spectrum inside ``band`` [Hz]
    has an amplitude of at least ``amplitude`` [rad] and holds at least ``share`` of the band's
    power. Both halves must show it (sustained: a decaying transient fails the second half),
    at frequencies within 20 % of each other. The references' own tilt (a 10-25 s lemniscate
    or an 8 s circle: below 0.3 Hz) lies below the band; white sensor noise through the gains
    spreads over the band and holds no single peak.

    Args:
        time: (N,) tick times [s], uniformly spaced.
        tilt: (N, 2) commanded roll and pitch [rad].
        start: ignore the samples before this time [s].

    Returns:
        dict: ``detected`` (bool), ``amplitude_deg`` and ``frequency_hz`` of the strongest
        oscillation found (second half, the axis with the larger amplitude), ``peak_share``.
    """
    time = np.asarray(time, dtype=float)
    tilt = np.asarray(tilt, dtype=float).reshape(len(time), -1)
    keep = time >= start
    time, tilt = time[keep], tilt[keep]
    result = {'detected': False, 'amplitude_deg': 0.0, 'frequency_hz': math.nan,
              'peak_share': 0.0}
    if len(time) < 32 or not np.all(np.isfinite(tilt)):
        return result
    rate = (len(time) - 1) / (time[-1] - time[0])
    half = len(time) // 2
    best = (-1.0, math.nan, 0.0)
    for axis in range(tilt.shape[1]):
        first = _spectral_peak(tilt[:half, axis], rate, band)
        second = _spectral_peak(tilt[half:, axis], rate, band)
        if second[0] > best[0]:
            best = second
        found = all(a >= amplitude and s >= share for a, _, s in (first, second)) \
            and abs(first[1] - second[1]) <= 0.2 * max(first[1], second[1])
        if found:
            result['detected'] = True
    result['amplitude_deg'] = math.degrees(max(best[0], 0.0))
    result['frequency_hz'] = best[1]
    result['peak_share'] = best[2]
    return result
