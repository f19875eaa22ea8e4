"""The ``robustness`` section: the Monte Carlo fault campaign's summary, in centimetres."""

import math

from quadrnn_ros.tools import report
from quadrnn_ros.tools.bench.common import import_measured


def _cm(values):
    return [None if v is None or not math.isfinite(v) else 100.0 * v for v in values]


def measure_robustness(config, progress):
    """Summary of the Monte Carlo fault campaign (``quadrnn_ros.tools.campaign.run_campaign``).

    The campaign's own summary is kept as it is under ``summary``; the errors in it [m] are
    also given in centimetres for the report.
    """
    campaign, missing = import_measured('quadrnn_ros.tools.campaign', 'run_campaign')
    if missing:
        return missing
    kwargs = {'seed': config.seed, 'progress': False}
    if config.campaign_runs is not None:
        kwargs['runs'] = config.campaign_runs
    if config.campaign_duration is not None:
        kwargs['duration'] = config.campaign_duration
    progress('robustness: campaign ({} runs of {} s, one per CPU in parallel)'.format(
        kwargs.get('runs', 'default'), kwargs.get('duration', 'default')))
    summary = campaign.run_campaign(**kwargs)
    derived = {
        'worst_max_error_cm': _cm(summary['worst_max_error_m']),
        'worst_max_error_from_start_cm': _cm(summary['worst_max_error_from_start_m']),
        'bounds_cm': {key: 100.0 * value for key, value in summary['bounds'].items()},
        'per_fault': {kind: {'runs': item['runs'],
                             'worst_max_error_cm': _cm(item['worst_max_error_m']),
                             'failsafe_activations': item['failsafe_activations'],
                             'out_of_bounds': item['out_of_bounds']}
                      for kind, item in summary['per_fault'].items()},
    }
    what = ('`quadrnn_ros.tools.campaign.run_campaign(runs, seed, duration)`: lockstep '
            'sim-in-the-loop flights of the lemniscate, in parallel worker processes, with '
            'random mean wind (with turbulence), model error and one injected fault per run in '
            'turn (see `quadrnn_ros/tools/campaign_cases.py`). Errors are measured on the '
            'ground truth '
            f'after the first {report.fmt(summary["transient_s"])} s (engagement transient); '
            '"from the start" includes it.')
    return {'what': what, 'summary': summary, 'derived': derived}
