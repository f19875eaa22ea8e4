"""The ``profile`` section: where the SIL's time goes, today and before its speed-up.

``after`` is measured here: :func:`quadrnn_ros.tools.sil_profile.profile_flight` of
``make demo``'s flight (bring-up, the 40 s lemniscate, seed 0) under cProfile, its top 20
functions by own time. ``before`` is the same table of the code before the SIL was made
faster: it cannot be measured again on a later commit, so the runner carries it over
from the results JSON it rewrites (:func:`quadrnn_ros.tools.bench.runner.run_bench`); it says
which commit it profiled.
"""

from quadrnn_ros.tools import report
from quadrnn_ros.tools.bench.common import guarded, import_measured, not_measured


def measure_profile(config, progress):
    """Profile the SIL flight of ``config``; return the section (``before`` not yet set).

    A failed flight is reported in ``after``; the section stays, so that ``before`` is kept.
    """
    profiling, missing = import_measured('quadrnn_ros.tools.sil_profile', 'profile_flight')
    if missing:
        return missing
    flight = ('bring-up, ' if config.profile_bring_up else 'in the air, ') + \
        f'{report.fmt(config.profile_duration)} s lemniscate'
    progress(f'profile: sim in the loop under cProfile ({flight})')

    def profiled(config, progress):
        return profiling.profile_flight(duration=config.profile_duration,
                                        bring_up=config.profile_bring_up, seed=config.seed)

    return {'what': ('`python -m quadrnn_ros sil --profile 20` of the flight below '
                     '(`quadrnn_ros.tools.sil_profile`): the functions with the most time of '
                     'their own under cProfile, which slows pure Python several times more than '
                     'the C it calls: the shares show where the time goes, the wall time and '
                     'real-time factor are those under the profiler. Before: the code before '
                     'the speed-up (kept from the run that profiled it); after: this commit.'),
            'flight': flight, 'after': guarded(profiled, config, progress),
            'before': not_measured('no earlier profile in the results JSON')}


def carry_before(section, previous):
    """Give ``section`` the ``before`` table of ``previous`` (the results JSON being rewritten).

    A section that was not measured (not selected) is returned unchanged.
    """
    if not report.measured(section) or not isinstance(previous, dict):
        return section
    before = (previous.get('profile') or {}).get('before') \
        if report.measured(previous.get('profile')) else None
    if report.measured(before):
        section = dict(section, before=before)
    return section
