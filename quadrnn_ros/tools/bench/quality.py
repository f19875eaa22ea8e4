"""The ``quality`` section: every controller on the regulation study and the lemniscate."""

from dataclasses import replace

import numpy as np

from quadrnn_ros.tools import report
from quadrnn_ros.tools.bench.common import module_missing, not_measured, ratio


def _quality_values(metrics, wall_s, duration):
    """Turn evaluate-style metrics [m] into the report's values [cm] (kept with the raw ones)."""
    return {**metrics,
            'rms_error_cm': [100.0 * v for v in metrics['rms_error_m']],
            'max_error_cm': [100.0 * v for v in metrics['max_error_m']],
            'steady_rms_norm_cm': 100.0 * float(np.linalg.norm(metrics['steady_rms_error_m'])),
            'wall_s': wall_s, 'real_time_factor': duration / wall_s if wall_s > 0 else None}


def _ratio_values(a, b):
    return {'rms_error_cm': [ratio(x, y) for x, y in zip(a['rms_error_cm'], b['rms_error_cm'])],
            'max_error_cm': [ratio(x, y) for x, y in zip(a['max_error_cm'], b['max_error_cm'])],
            'steady_rms_norm_cm': ratio(a['steady_rms_norm_cm'], b['steady_rms_norm_cm']),
            'u_rms': [ratio(x, y) for x, y in zip(a['u_rms'], b['u_rms'])]}


def _study(scenario, label, title, note, config, progress, keep):
    from quadrnn_ros.tools import scenarios
    controllers, results = {}, {}
    for kind in config.controllers:
        if kind == 'pid' and module_missing('quadrnn_ros.control.pid'):
            controllers[kind] = module_missing('quadrnn_ros.control.pid')
            continue
        progress(f'quality: {label}: {kind}')
        try:
            metrics, result = scenarios.run(scenario, kind, scenario.duration, config.seed)
        except Exception as error:  # noqa: B902 - report it, measure the rest
            controllers[kind] = not_measured(f'{kind} failed: {type(error).__name__}: {error}')
            continue
        controllers[kind] = _quality_values(metrics, result.wall_time_s, scenario.duration)
        if keep:
            results[kind] = result
    ratios = {}
    if 'rnn' in config.controllers:
        for other in config.controllers:
            if other == 'rnn':
                continue
            name = f'rnn/{other}'
            if report.measured(controllers.get('rnn')) and report.measured(
                    controllers.get(other)):
                ratios[name] = _ratio_values(controllers['rnn'], controllers[other])
            else:
                ratios[name] = not_measured(f'{other} or rnn not measured')
    study = {'scenario': scenario.name, 'label': label, 'title': title, 'note': note,
             'duration_s': scenario.duration, 'wind_speed_mps': scenario.wind_speed,
             'turbulence_sigma_mps': scenario.turbulence_intensity,
             'model_error': scenario.model_error, 'controllers': controllers, 'ratios': ratios}
    return study, results


def paper_wind_index(config):
    """Index into ``config.wind_speeds`` of the speed closest to the paper's 2.85 m/s."""
    from quadrnn_ros.plant.disturbance import PAPER_WIND_SPEED_MPS
    return int(np.argmin([abs(w - PAPER_WIND_SPEED_MPS) for w in config.wind_speeds]))


def measure_quality(config, progress):
    """Fly every controller on the regulation study and the lemniscate at each wind speed.

    Returns the section dict and a mapping study name -> {controller: SimResult} for the
    figures (regulation, and the lemniscate at the wind closest to the paper's).
    """
    from quadrnn_ros.tools import scenarios
    reg = replace(scenarios.REGULATION, duration=config.regulation_duration)
    studies, kept = [], {}
    pct = report.fmt(-100.0 * reg.model_error)
    title = (f'Regulation (section V), {report.fmt(reg.duration)} s: {reg.vehicle} plant, '
             f'controller model {pct} % below it, sinusoidal disturbance of the paper')
    study, results = _study(reg, 'regulation', title, None, config, progress, keep=True)
    studies.append(study)
    kept['regulation'] = results
    paper_index = paper_wind_index(config)
    for index, speed in enumerate(config.wind_speeds):
        lem = replace(scenarios.LEMNISCATE, wind_speed=float(speed),
                      duration=config.lemniscate_duration)
        paper = index == paper_index
        title = (f'Lemniscate, mean wind {report.fmt(lem.wind_speed)} m/s, '
                 f'{report.fmt(lem.duration)} s: {lem.vehicle} plant, controller model '
                 f'{report.fmt(-100.0 * lem.model_error)} % below it, Dryden turbulence sigma '
                 f'{report.fmt(lem.turbulence_intensity)} m/s')
        note = None
        if paper:
            note = ('The last row is quoted, not measured: the maximum error of the hardware '
                    f'flight of the paper ({report.PAPER_HARDWARE["source"]}). Our rows are '
                    'simulated (offline simulator, M100 parameter set), not flown, so they are '
                    'not a like-for-like comparison.')
        label = f'lemniscate, wind {report.fmt(lem.wind_speed)} m/s'
        study, results = _study(lem, label, title, note, config, progress, keep=paper)
        study['paper_hardware'] = paper
        studies.append(study)
        if paper:
            kept['lemniscate'] = results
    what = ('Offline simulator (`scenarios.run`), physics and control at 1 kHz, seed '
            f'{config.seed}. Errors are actual minus reference position per ENU axis over the '
            'whole run (RMS and maximum absolute), steady RMS over its second half, effort the '
            'RMS of the applied u1 [N] and u2..u4 [N m]. Ratio rows divide the rnn value by the '
            'value of the other controller, both from this run (n/a where that is ~0). The '
            'lemniscate runs use `dataclasses.replace(scenarios.LEMNISCATE, wind_speed=...)`: '
            'only the mean wind changes; the '
            'turbulence stays on. pid is the cascaded PID baseline (`control/pid.py`, gains in '
            '`docs/baselines.md`).')
    return {'what': what, 'studies': studies}, kept
