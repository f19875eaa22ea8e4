"""The ``matrix`` section: the robustness matrix summarised, and a heat map per controller."""

import importlib
import json
import os

import numpy as np

from quadrnn_ros.tools.bench.common import fmt_s, PACKAGE_DIR
from quadrnn_ros.tools.bench.figures import compact_png
from quadrnn_ros.tools.cli import json_safe


#: Where the committed robustness matrix lives (relative to the package's repository).
MATRIX_JSON = os.path.join('docs', 'robustness_matrix.json')


def _matrix_is_current(result, robustness, controllers=None):
    """Return True when a matrix result holds today's cells, controllers and their parameters.

    ``controllers``: the entries it must hold (None: every entry of ``robustness.CONTROLLERS``).
    The parameters are the ``design`` record the matrix wrote (every controller-node parameter
    of every entry); a matrix without it, or flown with other gains, is not current.
    """
    names = list(robustness.CONTROLLERS) if controllers is None else list(controllers)
    cells = result.get('cells', [])
    today = robustness.grid_a() + robustness.grid_b()
    return ([c.get('settings') for c in cells] == today
            and all(set(c.get('controllers', {})) == set(names) for c in cells)
            and result.get('design') == json_safe(robustness.designs(names)))


def _matrix_row_label(settings):
    if settings.get('grid') == 'A':
        return (f"wn {fmt_s(settings['natural_frequency'])}, delay {fmt_s(settings['delay'])}, "
                f"motor {fmt_s(settings['motor_time_constant'])}, drag "
                f"{'on' if settings['rotor_drag'] else 'off'}")
    return str(settings.get('trajectory'))


def matrix_summary(result):
    """Return the report's summary of a matrix result: per-controller rows and a grid.

    ``rows``: per controller the cells flown, diverged and limit-cycle cells, median and worst
    of the per-cell max error [cm] (largest axis, after the start) and the median saturated
    share. ``grid``: the row labels (plant or trajectory, wind excluded), the winds [m/s] and
    per controller the max error [cm] per (row, wind) (None where no cell).
    """
    cells = result['cells']
    names = []
    for cell in cells:
        names += [n for n in cell['controllers'] if n not in names]
    rows = []
    for name in names:
        flown = [cell['controllers'][name] for cell in cells if name in cell['controllers']]
        errors = [100.0 * max(r['max_error_m']) for r in flown]
        rows.append({'controller': name, 'cells': len(flown),
                     'diverged_cells': sum(bool(r['diverged']) for r in flown),
                     'limit_cycle_cells': sum(bool(r['limit_cycle']) for r in flown),
                     'median_max_error_cm': float(np.median(errors)),
                     'worst_max_error_cm': float(max(errors)),
                     'median_saturated_share': float(np.median(
                         [r['saturated_fraction'] for r in flown]))})
    labels, winds = [], []
    for cell in cells:
        label = _matrix_row_label(cell['settings'])
        if label not in labels:
            labels.append(label)
        if cell['settings']['wind'] not in winds:
            winds.append(cell['settings']['wind'])
    winds.sort()
    grid = {name: [[None] * len(winds) for _ in labels] for name in names}
    for cell in cells:
        i = labels.index(_matrix_row_label(cell['settings']))
        j = winds.index(cell['settings']['wind'])
        for name, r in cell['controllers'].items():
            grid[name][i][j] = 100.0 * max(r['max_error_m'])
    robustness = importlib.import_module('quadrnn_ros.tools.robustness')
    summary = result.get('summary', {})
    checks = {}
    for key, how in robustness.ACCEPTANCE_READINGS.items():
        check = summary.get(key)
        if check is not None:
            checks[key] = {'reading': how, 'passed': check.get('passed'),
                           'failing_cells': [f['cell'] for f in check.get('failing_cells', [])
                                             if not f.get('excludable')]}
    return {'rows': rows, 'labels': labels, 'winds': winds, 'max_error_cm': grid,
            'acceptance_passed': checks.get('acceptance', {}).get('passed'),
            'acceptance': checks}


def measure_matrix(config, progress):
    """Summarise the robustness matrix: reuse the committed JSON if current, else fly it."""
    robustness = importlib.import_module('quadrnn_ros.tools.robustness')
    path = os.path.join(os.path.dirname(PACKAGE_DIR), MATRIX_JSON)
    result, source = None, None
    if config.matrix_quick:
        progress('matrix: two quick cells, rnn and classical')
        kwargs = {} if config.matrix_duration is None else {'duration': config.matrix_duration}
        result = robustness.execute(robustness.quick_cells()[:2], ['rnn', 'classical'], jobs=1,
                                    seed=config.seed, **kwargs)
        source = ('flown here: the first two cells of `robustness.quick_cells()`, rnn and '
                  f'classical, {fmt_s(config.matrix_duration)} s each (quick configuration)')
    if result is None and config.matrix_reuse and os.path.isfile(path):
        with open(path, encoding='utf-8') as stream:
            stored = json.load(stream)
        if _matrix_is_current(stored, robustness):
            result = stored
            source = (f"reused: `{MATRIX_JSON}` (its {len(stored['cells'])} cells, "
                      f'{len(robustness.CONTROLLERS)} controllers and their parameters are '
                      "today's; `python -m quadrnn_ros robustness --jobs 2 --json "
                      f'{MATRIX_JSON}` regenerates it, or bench with matrix_reuse off)')
    if result is None:
        cells = robustness.grid_a() + robustness.grid_b()
        progress(f'matrix: flying the full matrix ({len(cells)} cells x every controller)')
        result = robustness.execute(cells, jobs=os.cpu_count() or 1, seed=config.seed)
        source = 'flown here: the full matrix (`robustness.execute`, grid A and grid B)'
        _keep(result, path, robustness)
    summary = matrix_summary(result)
    what = ('The robustness matrix (`quadrnn_ros.tools.robustness`, docs/robustness.md): each '
            'controller of `robustness.CONTROLLERS` over a family of realistic plants '
            '(attitude-loop bandwidth, command delay, motor lag, rotor drag; grid A) and '
            'trajectories (grid B), each in 0, 2.85 and 5 m/s of wind; max error per cell = '
            'the largest axis of the max error after the 5 s start. Source: ' + source + '.')
    return {'what': what, 'source': source, 'matrix_wall_s': result.get('wall_s'), **summary}


def _keep(result, path, robustness):
    """Write a flown full matrix to ``path`` and its table beside it (``.txt``), as the CLI."""
    robustness.write_json(result, path)
    with open(os.path.splitext(path)[0] + '.txt', 'w', encoding='utf-8') as stream:
        stream.write(robustness.table(result) + '\n')


def draw_matrix_figures(matrix, figures_dir, report_dir, progress):
    """Draw one heat map per controller (max error per cell [cm]); return the file list."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.figure import Figure
    os.makedirs(figures_dir, exist_ok=True)
    files = []
    grids = matrix['max_error_cm']
    values = [v for grid in grids.values() for row in grid for v in row if v is not None]
    top = max(values) if values else 1.0
    for name, grid in grids.items():
        progress(f'figures: matrix heat map {name}')
        data = np.array([[np.nan if v is None else v for v in row] for row in grid])
        fig = Figure(figsize=(6.5, 1.2 + 0.28 * len(matrix['labels'])), layout='constrained')
        ax = fig.subplots()
        image = ax.imshow(data, aspect='auto', cmap='viridis', vmin=0.0, vmax=top)
        ax.set_xticks(range(len(matrix['winds'])),
                      [f'{fmt_s(w)} m/s' for w in matrix['winds']])
        ax.set_yticks(range(len(matrix['labels'])), matrix['labels'], fontsize='small')
        for i in range(data.shape[0]):
            for j in range(data.shape[1]):
                if np.isfinite(data[i, j]):
                    ax.text(j, i, f'{data[i, j]:.0f}', ha='center', va='center',
                            fontsize='x-small',
                            color='white' if data[i, j] < 0.6 * top else 'black')
        ax.set_xlabel('mean wind')
        ax.set_title(f'{name}: max error per cell [cm]', fontsize='medium')
        fig.colorbar(image, ax=ax, label='cm')
        path = os.path.join(figures_dir, f'matrix_{name}.png')
        fig.savefig(path, dpi=100)
        compact_png(path)
        files.append({'path': path, 'link': os.path.relpath(path, report_dir),
                      'title': f'robustness matrix, {name}'})
    return files
