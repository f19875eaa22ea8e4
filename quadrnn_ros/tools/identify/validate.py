"""``make validate``: identify the real M100 logs, replay them into the sim, report both.

Usage::

    python -m quadrnn_ros.tools.identify.validate LOGS_DIR [--json docs/results.json]
        [--out docs/results.md] [--figures docs/figures] [--work out/validate]

For each ``*.bag`` (and ROS 2 bag) in ``LOGS_DIR``: ``identify`` (the table, the parameter file
and the plots go to ``--work``), the replay of its commands into each inner-loop model of the
sim and into the identified one (:mod:`.replay`), and the controller's in-flight lag estimate.
The section ``real_m100`` is added to the results JSON (kept there by later ``bench`` runs) and
the report is rewritten; its figures go to ``--figures``. The logs themselves stay where they
are (cited, never copied).
"""

import argparse
import json
import math
import os
import sys

import numpy as np

from quadrnn_ros.tools.identify import output, replay
from quadrnn_ros.tools.identify.log import LogError

SECTION = 'real_m100'
TITLE = 'Real M100 against the simulated M100'
#: The acceptance band we set for the first-order time constant [s] and the least fit.
TIME_CONSTANT_BAND = (0.15, 0.35)
MIN_FIT = 70.0
#: The delay [s] the data's own notes fit with: the acceptance reads the fit held to it as well.
NOTES_DELAY = 0.06
#: The sim's attitude.gain range: a log whose gain is outside it is replayed scaled.
GAIN_RANGE = (0.5, 1.5)
SOURCE = ('four flights of a DJI M100 under DJI Onboard-SDK-ROS 3.8 from the public repository '
          'caomuqing/mav_system_identification-DJI_M100_sysID (commit e79d422, folder bags/), '
          'read from ../shared/data/m100-sysid/ (not copied into the package)')


def _logs(folder):
    paths = []
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name)
        if name.endswith('.bag') or (os.path.isdir(path)
                                     and os.path.isfile(os.path.join(path, 'metadata.yaml'))):
            paths.append(path)
    return paths


def _axis_summary(axis):
    if not axis.get('identified'):
        return {'identified': False, 'reason': axis.get('reason')}
    out = {'identified': True}
    for model in ('first_order', 'second_order'):
        if model in axis:
            out[model] = {'params': axis[model]['params'], 'fit_percent':
                          axis[model]['fit_percent'], 'ci95': axis[model]['ci95'],
                          'mean_lag': axis[model]['mean_lag']}
    if axis.get('saturation'):
        out['saturation'] = axis['saturation']
    return out


def validate_log(path, work, progress):
    """Identify one log, replay it into the sim models; return (summary dict, plot data)."""
    from quadrnn_ros.tools.identify import identify_file
    stem = os.path.splitext(os.path.basename(os.path.normpath(path)))[0]
    progress(f'{stem}: identify')
    result = identify_file(path)
    text, flat, clipped = output.parameter_yaml(result)
    os.makedirs(work, exist_ok=True)
    with open(os.path.join(work, f'{stem}_vehicle.yaml'), 'w', encoding='utf-8') as stream:
        stream.write(text)
    with open(os.path.join(work, f'{stem}_identify.txt'), 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(output.table_lines(result)) + '\n')
    grid = result['_grid']
    axes = result['axes']
    tilt = [axes[n] for n in ('roll', 'pitch') if axes[n].get('identified')]
    saturation = next((a['saturation'] for a in tilt if a.get('saturation')), None)
    limit = saturation['command_limit'] if saturation else None
    gain = float(np.mean([a['second_order']['params']['gain'] for a in tilt]))
    scale = 1.0
    identified = dict(flat)
    if not GAIN_RANGE[0] <= gain <= GAIN_RANGE[1]:
        scale = gain
        identified['attitude.gain'] = [
            min(max(a['second_order']['params']['gain'] / scale, GAIN_RANGE[0]), GAIN_RANGE[1])
            for a in (axes['roll'], axes['pitch'])] + [identified['attitude.gain'][2]]
    models = dict(replay.SIM_MODELS)
    models['identified from this log (through the sim)'] = identified
    rows, series = [], {}
    for name, overrides in models.items():
        progress(f'{stem}: replay into {name}')
        fitted = replay.replay(result['_log'], grid, overrides, command_limit=limit,
                               command_scale=scale)
        row = {'model': name, 'roll': fitted['roll'], 'pitch': fitted['pitch'],
               'segments': fitted['segments']}
        if limit is not None or scale != 1.0:
            if name.startswith(('realistic', 'identified')):
                raw = replay.replay(result['_log'], grid, overrides)
                row.update(roll_raw=raw['roll'], pitch_raw=raw['pitch'])
        rows.append(row)
        series[name] = fitted['series']
    lag = replay.lag_estimate(result['_log'], grid)
    short = _short_delay_fits(result['_log'])
    summary = {
        'log': stem, 'duration_s': result['duration_s'], 'airborne_s': result['airborne_s'],
        'command_limit_deg': math.degrees(limit) if limit is not None else None,
        'command_scale': scale, 'axes': {n: _axis_summary(axes[n]) for n in
                                         ('roll', 'pitch', 'yaw')},
        'thrust': output.json_result(result['thrust']), 'notes': result['notes'],
        'sensors': result['sensors'], 'sim': rows, 'lag_estimator': lag,
        'vehicle_file': flat, 'clipped': clipped, 'short_delay': short,
    }
    return summary, (result, series)


def _short_delay_fits(log):
    """Return {axis: first-order fit} of ``log`` with the delay searched up to NOTES_DELAY."""
    from quadrnn_ros.tools.identify.analysis import identify, Options
    axes = identify(log, Options(max_delay=NOTES_DELAY))['axes']
    return {name: {'time_constant': axes[name]['first_order']['params']['time_constant'],
                   'fit_percent': axes[name]['first_order']['fit_percent']}
            for name in ('roll', 'pitch') if axes[name].get('identified')}


def _in_band(seconds):
    """Return whether a time constant [s] is in :data:`TIME_CONSTANT_BAND`."""
    return TIME_CONSTANT_BAND[0] <= seconds <= TIME_CONSTANT_BAND[1]


def _consistent(summary):
    return summary['command_scale'] == 1.0


def acceptance(logs):
    """Return the acceptance readings of the identification on the logs replayed unscaled."""
    checks = []
    for item in logs:
        if not _consistent(item):
            continue
        for name in ('roll', 'pitch'):
            axis = item['axes'][name]
            if not axis.get('identified'):
                continue
            first = axis['first_order']
            t = first['params']['time_constant']
            lag = first['mean_lag']
            short = item.get('short_delay', {}).get(name)
            checks.append({
                'log': item['log'], 'axis': name, 'time_constant': t, 'mean_lag': lag,
                'fit_percent': first['fit_percent'], 'short_delay': short,
                'time_constant_in_band': _in_band(t), 'mean_lag_in_band': _in_band(lag),
                'fit_ok': first['fit_percent'] > MIN_FIT})
    return checks


def draw(summary, data, figures_dir, report_dir):
    """Write the log's figures (identification, replay); return [{'title', 'link'}]."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    result, series = data
    stem = summary['log']
    files = []
    for path in output.plot(result, figures_dir, stem=f'real_m100_{stem}'):
        files.append({'title': f'{stem}: measured against the identified models',
                      'link': os.path.relpath(path, report_dir)})
    grid = result['_grid']
    fig, axes = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    chosen = [name for name in series if name.startswith(('realistic', 'identified'))]
    for ax, axis in zip(axes, ('roll', 'pitch')):
        parts = series[chosen[0]] if chosen else []
        for part in parts:
            t = grid.t[part['start']:part['stop']]
            ax.plot(t, np.degrees(getattr(grid, axis)[part['start']:part['stop']]), color='k',
                    lw=1.2, label='measured (real)' if part is parts[0] else None)
        for name, color in zip(chosen, ('tab:red', 'tab:blue')):
            for part in series[name]:
                t = grid.t[part['start']:part['stop']]
                row = next(r for r in summary['sim'] if r['model'] == name)
                ax.plot(t, np.degrees(part[axis]), color=color, lw=0.9,
                        label=f'sim: {name} ({row[axis]:.0f} %)'
                        if part is series[name][0] else None)
        ax.set_ylabel(f'{axis} [deg]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=7)
    axes[-1].set_xlabel('time in the log [s]')
    fig.suptitle(f'{stem}: the real response against the sim replaying the same commands',
                 fontsize=10)
    fig.tight_layout()
    path = os.path.join(figures_dir, f'real_m100_{stem}_sim.png')
    fig.savefig(path, dpi=90)
    plt.close(fig)
    files.append({'title': f'{stem}: the sim replaying the real commands',
                  'link': os.path.relpath(path, report_dir)})
    return files


def measure(folder, work, figures_dir, report_dir, progress):
    """Run every log of ``folder``; return the section dict."""
    logs, failures, figures = [], [], []
    for path in _logs(folder):
        try:
            summary, data = validate_log(path, work, progress)
        except LogError as error:
            failures.append({'log': os.path.basename(path), 'reason': str(error)})
            continue
        logs.append(summary)
        figures += draw(summary, data, figures_dir, report_dir)
    return {
        'what': (f'The four real flights ({SOURCE}) identified by `python -m quadrnn_ros '
                 'identify`, and their commands replayed into the simulated M100 '
                 '(`quadrnn_ros.plant.autopilot.Autopilot`, realistic preset, each inner-loop '
                 'model): the fit in percent, 100 (1 - |y - y_sim| / |y - mean y|), of the real '
                 'measured roll and pitch. Generated by `make validate`.'),
        'logs': logs, 'failures': failures, 'acceptance': acceptance(logs), 'figures': figures,
        'command': 'make validate M100_LOGS=' + os.path.relpath(folder),
        'tables': tables({'logs': logs}),
    }


def _ms(value):
    return None if value is None else 1000.0 * value


def tables(section):
    """Return the report's table rows of ``section`` (every number in its display unit).

    Stored in the section (``tables``) so that every number the report prints is a value of
    the results JSON.
    """
    identified, sim, lags, thrust = [], [], [], []
    for item in section['logs']:
        log = item['log']
        for name in ('roll', 'pitch'):
            axis = item['axes'][name]
            if not axis.get('identified'):
                identified.append({'log': log, 'axis': name, 'reason': axis.get('reason')})
                continue
            a, b = axis['first_order'], axis['second_order']
            pa, pb, ca, cb = a['params'], b['params'], a['ci95'] or {}, b['ci95'] or {}
            identified.append({
                'log': log, 'axis': name,
                'time_constant_s': pa['time_constant'], 'time_constant_ci': ca.get(
                    'time_constant'),
                'first_delay_ms': _ms(pa['delay']), 'first_delay_ci_ms': _ms(ca.get('delay')),
                'first_gain': pa['gain'], 'first_gain_ci': ca.get('gain'),
                'first_fit': a['fit_percent'],
                'natural_frequency': pb['natural_frequency'],
                'natural_frequency_ci': cb.get('natural_frequency'),
                'damping': pb['damping'], 'damping_ci': cb.get('damping'),
                'second_delay_ms': _ms(pb['delay']), 'second_delay_ci_ms': _ms(cb.get('delay')),
                'second_gain': pb['gain'], 'second_gain_ci': cb.get('gain'),
                'second_fit': b['fit_percent']})
        how = {'command_limit_deg': item['command_limit_deg'],
               'command_scale': item['command_scale'] if item['command_scale'] != 1.0 else None}
        for row in item['sim']:
            sim.append(dict(how, log=log, model=row['model'], roll=row['roll'],
                            pitch=row['pitch'], roll_raw=row.get('roll_raw'),
                            pitch_raw=row.get('pitch_raw')))
        lag = item['lag_estimator']
        tilt = [item['axes'][n] for n in ('roll', 'pitch') if item['axes'][n].get('identified')]
        lags.append({
            'log': log, 'used': lag['used'],
            'lag': lag['lag_mean'] if lag['used'] else lag['lag'],
            'gain': lag.get('gain_mean', lag['gain']), 'gain_bounds': lag.get('gain_bounds'),
            'time_constant': float(np.mean([a['first_order']['params']['time_constant']
                                            for a in tilt])),
            'first_order_lag': float(np.mean([a['first_order']['mean_lag'] for a in tilt])),
            'second_order_lag': float(np.mean([a['second_order']['mean_lag'] for a in tilt]))})
        th = item['thrust']
        if th.get('identified'):
            thrust.append({'log': log, 'source': th['source'], 'k': th['k_per_percent'],
                           'offset': th['offset_percent'], 'hover': th['hover_percent'],
                           'slope': th['slope'], 'mass': th['mass'],
                           'lag': th['time_constant'], 'delay_ms': _ms(th['delay']),
                           'fit': th['fit_percent']})
        else:
            thrust.append({'log': log, 'reason': th.get('reason')})
    return {'identified': identified, 'sim': sim, 'lag': lags, 'thrust': thrust}


def section_lines(section):
    """Return the report's lines of the section (``docs/results.md``)."""
    lines = [f'## {TITLE}', '']
    if not isinstance(section, dict) or section.get('status') == 'not measured':
        reason = (section or {}).get('reason', 'run `make validate M100_LOGS=DIR`')
        return lines + [f'not measured: {reason}', '']
    table = section.get('tables') or tables(section)
    lines += [section['what'], '']
    lines += _identified_lines(table['identified'])
    lines += _replay_lines(table['sim'])
    lines += _lag_lines(table['lag'])
    lines += _thrust_lines(table['thrust'])
    lines += _acceptance_lines(section.get('acceptance') or [])
    lines += _notes_lines(section)
    for item in section.get('figures', []):
        lines += [f'**{item["title"]}**', '', f'![{item["title"]}]({item["link"]})', '']
    return lines


def _rows(records, keys, row):
    """Return a table's rows: ``row(r)`` of each record, or its ``keys`` and why not identified.

    A record with a ``'reason'`` was not identified.
    """
    return [[*(r[key] for key in keys), 'not identified: ' + str(r['reason'])]
            if 'reason' in r else row(r) for r in records]


def _with_interval(value, interval):
    """Return ``value`` formatted, with its ``± interval`` when there is one."""
    from quadrnn_ros.tools.report import fmt
    return fmt(value) + (f' ± {fmt(interval)}' if interval is not None else '')


def _identified_lines(records):
    """Return the table of the identified loops (first and second order, with delay)."""
    from quadrnn_ros.tools.report import _table, fmt
    pm = _with_interval

    def row(r):
        return [r['log'], r['axis'], pm(r['time_constant_s'], r['time_constant_ci']),
                pm(r['first_delay_ms'], r['first_delay_ci_ms']),
                pm(r['first_gain'], r['first_gain_ci']), fmt(r['first_fit']),
                pm(r['natural_frequency'], r['natural_frequency_ci']),
                pm(r['damping'], r['damping_ci']),
                pm(r['second_delay_ms'], r['second_delay_ci_ms']),
                pm(r['second_gain'], r['second_gain_ci']), fmt(r['second_fit'])]
    lines = ['### Identified (first order + delay, second order + delay)', '']
    lines += _table(['log', 'axis', 'T [s]', 'delay [ms]', 'gain', 'fit [%]', 'wn [rad/s]',
                     'zeta', 'delay [ms]', 'gain', 'fit [%]'],
                    _rows(records, ('log', 'axis'), row))
    return lines + ['', '± : 95 % delete-one-window jackknife intervals. Where the vehicle '
                    'never exceeds a tilt that its commands go beyond, the commands are clipped '
                    'there first (the next table gives the limit).', '']


def _replay_lines(records):
    """Return the table of the sim replaying the logged commands."""
    from quadrnn_ros.tools.report import _table, fmt
    rows = []
    for r in records:
        how = []
        if r['command_limit_deg'] is not None:
            how.append(f'clipped at ±{fmt(r["command_limit_deg"])} deg')
        if r['command_scale'] is not None:
            how.append(f'scaled by {fmt(r["command_scale"])}')
        raw = f'{fmt(r["roll_raw"])}, {fmt(r["pitch_raw"])}' if r['roll_raw'] is not None \
            else ''
        rows.append([r['log'], ', '.join(how) or 'as logged', r['model'], fmt(r['roll']),
                     fmt(r['pitch']), raw])
    lines = ['### The sim replaying the real commands', '']
    lines += _table(['log', 'commands', 'sim model', 'roll fit [%]', 'pitch fit [%]',
                     'commands as logged: roll, pitch [%]'], rows)
    return lines + ['', 'Each sim model is the realistic preset (plant: realistic) with '
                    'that inner loop; "identified" is the parameter file `identify` wrote for the '
                    'log. The sim rejects a tilt beyond its max_tilt where the real autopilot '
                    'clips it, so the replay clips the commands at the tilt the vehicle reached '
                    '(and scales them where the vehicle took them scaled); the last column '
                    'replays them as logged.', '']


def _lag_lines(records):
    """Return the table of the controller's in-flight lag estimate on the logs."""
    from quadrnn_ros.tools.report import _table, fmt
    rows = []
    for r in records:
        reading = fmt(r['lag'])
        if not r['used']:
            bounds = r['gain_bounds'] or []
            reading += ' (its prior: the gain stays outside {})'.format(
                ' - '.join(fmt(b) for b in bounds))
        rows.append([r['log'], reading, fmt(r['gain']), fmt(r['time_constant']),
                     fmt(r['first_order_lag']), fmt(r['second_order_lag'])])
    lines = ["### The controller's in-flight lag estimate on the same logs", '']
    lines += _table(['log', 'AttitudeLag [s]', 'its gain', 'identified T [s]',
                     'identified T + delay [s]', 'second order 2 zeta / wn + delay [s]'], rows)
    return lines + ['', 'AttitudeLag (quadrnn_ros/control/attitude_lag.py) folded at the command '
                    'rate with the sent and the measured roll and pitch, as the controller does; '
                    'the mean of its reading over the second half of the airborne samples.', '']


def _thrust_lines(records):
    """Return the table of the identified thrust maps."""
    from quadrnn_ros.tools.report import _table, fmt

    def row(r):
        return [r['log'], r['source'], fmt(r['k']), fmt(r['offset']), fmt(r['hover']),
                fmt(r['slope']), fmt(r['mass']), fmt(r['lag']), fmt(r['delay_ms']),
                fmt(r['fit'])]
    return ['### Thrust map', ''] + _table(
        ['log', 'from', 'k [m/s² per %]', 'offset [%]', 'hover [%]', 'slope [%/N]',
         'for mass [kg]', 'lag [s]', 'delay [ms]', 'fit [%]'], _rows(records, ('log',), row))


def _acceptance_lines(checks):
    """Return the acceptance list of the identification (nothing without checks)."""
    from quadrnn_ros.tools.report import fmt
    if not checks:
        return []
    lines = ['', '### Acceptance of the identification on the logs taken unscaled', '',
             'Wanted: the first-order time constant in 0.15-0.35 s with a fit above 70 %.', '']
    for c in checks:
        lines.append(f'- {c["log"]} {c["axis"]}: T {fmt(c["time_constant"])} s '
                     f'({"in" if c["time_constant_in_band"] else "NOT in"} the band), '
                     f'T + delay {fmt(c["mean_lag"])} s '
                     f'({"in" if c["mean_lag_in_band"] else "not in"} the band), fit '
                     f'{fmt(c["fit_percent"])} % ({"above" if c["fit_ok"] else "BELOW"} 70).')
        short = c.get('short_delay')
        if short:
            t, fit = short['time_constant'], short['fit_percent']
            band = _in_band(t)
            lines[-1] += (f' With the delay searched only up to {fmt(_ms(NOTES_DELAY))} ms '
                          f"(the data's own notes): T {fmt(t)} s "
                          f'({"in" if band else "NOT in"} the band), fit {fmt(fit)} % '
                          f'({"above" if fit > MIN_FIT else "BELOW"} 70).')
    if any(c.get('short_delay') for c in checks):
        lines += ['', 'Where the free fit finds a longer delay it puts part of the lag there '
                  '(T + delay changes little); the fit held to the short delay is the reading '
                  'the band was set from.']
    return lines


def _notes_lines(section):
    """Return identify's notes and the logs that were not identified, then a blank line."""
    lines = []
    notes = sorted({note for item in section['logs'] for note in item['notes']})
    if notes:
        lines += ['', 'Notes from `identify`:', ''] + [f'- {note}.' for note in notes]
    for failure in section.get('failures', []):
        lines.append(f'- {failure["log"]}: not identified: {failure["reason"]}')
    return lines + ['']


def merge(section, json_path, out):
    """Add ``section`` to the results JSON at ``json_path``; rewrite the report ``out``."""
    from quadrnn_ros.tools.report import merge_section
    return merge_section(SECTION, section, json_path, out)


def main(argv=None):
    """Run the real-data validation; return the exit status."""
    parser = argparse.ArgumentParser(prog='quadrnn_ros.tools.identify.validate',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('logs', nargs='?', default=os.path.join('..', 'shared', 'data',
                                                                'm100-sysid'),
                        help='folder of the real logs (default ../shared/data/m100-sysid)')
    parser.add_argument('--json', default=os.path.join('docs', 'results.json'))
    parser.add_argument('--out', default=os.path.join('docs', 'results.md'))
    parser.add_argument('--figures', default=os.path.join('docs', 'figures'))
    parser.add_argument('--work', default=os.path.join('out', 'validate'),
                        help='folder for the per-log tables and parameter files')
    parser.add_argument('--rerender', action='store_true',
                        help='only rewrite the tables and the report from the section already '
                             'in --json (no measurement)')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.rerender:
        with open(args.json, encoding='utf-8') as stream:
            section = json.load(stream)[SECTION]
        section['tables'] = tables(section)
        section['acceptance'] = acceptance(section['logs'])
        merge(section, args.json, args.out)
        print(f'rewrote the {SECTION} section of {args.json} and {args.out}')
        return 0
    if not os.path.isdir(args.logs):
        print(f'validate: no folder {args.logs} (give M100_LOGS=DIR)', file=sys.stderr)
        return 2
    report_dir = os.path.dirname(os.path.abspath(args.out))
    section = measure(args.logs, args.work, args.figures, report_dir,
                      lambda message: print(message, flush=True))
    if not section['logs']:
        print(f'validate: no log of {args.logs} could be identified', file=sys.stderr)
        return 2
    for line in section_lines(section):
        print(line)
    merge(section, args.json, args.out)
    print(f'added the {SECTION} section to {args.json} and rewrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
