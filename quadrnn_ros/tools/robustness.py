"""Robustness matrix: the deployed controller flown across a family of realistic plants.

``python -m quadrnn_ros robustness [--jobs N] [--json FILE] [--quick] [--grid A|B|all]
[--controllers a,b,...] [--seed S] [--exact-position] [--sim NAME=VALUE ...]``

Every cell is one plant (and trajectory) derived from the realistic M100 preset; every
controller of :data:`CONTROLLERS` flies it with the same seed in the ROS-free loop of
:func:`quadrnn_ros.tools.flight.fly`. Grid A crosses :data:`NATURAL_FREQUENCIES`,
:data:`DELAYS`, :data:`MOTOR_TIME_CONSTANTS`, drag and :data:`WINDS` (plus :data:`ETH_M100`);
grid B the preset with :data:`TRAJECTORIES`. The summary checks :data:`DEFAULT` against the
baselines (:func:`acceptance`). Output: a table (max error norm per controller [cm]; D =
diverged, L = limit cycle) and ``--json FILE``. Cells, metrics and the acceptance check:
docs/robustness.md.
"""

import argparse
import itertools
import json
import math
import multiprocessing
import os
import sys
import time

import numpy as np

from quadrnn_ros.plant import presets
from quadrnn_ros.tools.cli import int_at_least, json_safe

#: The controller users deploy (the shipped real-drone parameter file).
DEFAULT = 'rnn'
#: The controller parameter file every entry starts from: the real drone's.
BASE_FILE = 'controller_m100.yaml'
#: Controller model error of every flight (the nominal model 20 % below the vehicle).
MODEL_ERROR = -0.2
#: Integral gain [1/s^2] of ``classical_integral``.
CLASSICAL_KI = 1.0
#: The default without the phase lead on the feedback (lead_time 0 on every axis).
_NO_LEAD = {'expert.lead_time': [0.0] * 3}
#: The paper's law has neither lead: not the phase lead, not the one on the reference jerk.
_NO_LEADS = {**_NO_LEAD, 'expert.reference_lead_rate': 0.0}

#: The paper's observer structure: input and training signal e2, no integrator, no schedule.
_ERROR_TRAINED = {'expert.observer_training': 'error', 'ki': [0.0] * 3,
                  'expert.gain_schedule_max': 1.0}
#: The network's update laws off (it never learns; v starts at zero).
_NETWORK_OFF = {'expert.rnn.zero_output_init': True, 'expert.rnn.eta_v': 0.0,
                'expert.rnn.eta_b': 0.0, 'expert.rnn.eta_c': 0.0, 'expert.rnn.eta_w': 0.0}

#: name -> controller-node parameter overrides over :data:`BASE_FILE` (add a variant here).
CONTROLLERS = {
    'rnn': {},
    # The paper's classical law: no observer, no robust term, no thrust estimate, no lead.
    'classical': {'controller': 'classical', 'expert.thrust_estimate_time_constant': 0.0,
                  'ki': [0.0] * 3, **_NO_LEADS},
    'pid': {'controller': 'pid'},
    # Plain integral action with everything else the shipped file flies (thrust estimate,
    # phase lead): the strongest simple baseline.
    'classical_integral': {'controller': 'classical', 'ki': [CLASSICAL_KI] * 3},
    # The default with its network off: the same structure (integrator, Delta_hat, lead on
    # the measured lag, gain schedule) without the learnt residual.
    'delta_only': {'controller': 'rnn', **_NETWORK_OFF},
    # The network learning, the robust bound Delta_hat held at zero (chi e2 stays).
    'rnn_only': {'controller': 'rnn', 'expert.rnn.eta_delta': 0.0},
    # The previous default: the paper's error-driven observer at slow rates (eta 0.3), the warm
    # start, and the lead on the reference jerk learnt from e2.
    'rnn_error': {'controller': 'rnn', **_ERROR_TRAINED, 'expert.rnn.eta_v': 0.3},
    # The default without the thrust-effectiveness estimate (the law trusts its nominal mass),
    # and the classical law with it (the shipped file's supervisor, no integrator).
    'no_thrust_estimate': {'controller': 'rnn', 'expert.thrust_estimate_time_constant': 0.0},
    'classical_thrust_estimate': {'controller': 'classical', 'ki': [0.0] * 3},
    # The default without the phase lead on the feedback (the paper's law there).
    'no_lead': {'controller': 'rnn', **_NO_LEAD},
    # The default without the lead on the reference jerk (the paper's feed-forward).
    'no_reference_lead': {'controller': 'rnn', 'expert.reference_lead_rate': 0.0},
    # The paper's structure with the gains and rates we first shipped: K1 = 2, K2 = 3, chi = 1
    # on every axis, eta_v = 5, eta_delta = 10, no per-axis scaling, no physical bound on
    # Delta_hat, no schedule of the rate, neither lead.
    'rnn_delta': {'controller': 'rnn', **_ERROR_TRAINED, 'k1': [2.0] * 3, 'k2': [3.0] * 3,
                  'chi': [1.0] * 3, 'expert.gamma': [1.0] * 3, 'expert.rnn.eta_v': 5.0,
                  'expert.rnn.eta_delta': 10.0, 'expert.rnn.delta_bound': 1.0e6,
                  'expert.adaptation_lag_reference': 0.0, **_NO_LEADS},
}

#: Probes: name -> the entry of :data:`CONTROLLERS` flown with what only a simulation knows.
#: ``true_force``: the plant's true horizontal force beyond the law's model fed forward every
#: tick (:func:`quadrnn_ros.tools.flight.true_force_reference`): a perfect, instantaneous
#: disturbance estimate on top of integral action. Never in the default run; name it.
PROBES = {'true_force': 'classical_integral'}

#: Simulated seconds of a flight; errors count from START_S on.
DURATION_S = 30.0
START_S = 5.0
#: A flight whose error norm ever exceeds this [m] (or turns non-finite) has diverged.
DIVERGED_ERROR_M = 2.0
#: Physics rate [Hz] of the flights (the sim's default is 1000; see docs/robustness.md).
PHYSICS_RATE_HZ = 500.0

NATURAL_FREQUENCIES = (5.0, 10.0, 20.0)
DELAYS = (0.0, 0.04)
MOTOR_TIME_CONSTANTS = (0.0, 0.05)
ROTOR_DRAG = (False, True)
WINDS = (0.0, 2.85, 5.0)
#: Grid A's loop shape in every cell (roll/pitch damping, gain): ETH's
#: (:data:`quadrnn_ros.plant.presets.ETH_ATTITUDE_LOOP`), so the family does not move with the
#: preset (grid B flies the preset's identified loop).
GRID_A_SHAPE = (presets.ETH_ATTITUDE_LOOP['attitude.damping'][0],
                presets.ETH_ATTITUDE_LOOP['attitude.gain'][0])
#: ETH's identified M100 loop (natural frequency 7.07 rad/s) with 40 ms of delay and the
#: preset's 30 ms motor lag: grid A's last cells, in every wind. (natural frequency, delay,
#: motor time constant)
ETH_M100 = (presets.ETH_ATTITUDE_LOOP['attitude.natural_frequency'][0], 0.04, 0.03)
#: name -> trajectory-node parameters over config/trajectory.yaml (the 20 s lemniscate).
TRAJECTORIES = {
    'lemniscate_20s': {},
    'lemniscate_10s': {'period': 10.0},
    'circle_8s': {'shape': 'circle', 'radius': 1.5, 'period': 8.0},
    # Nose along the path: yaw rate up to 3.17 * 2 pi / 25 = 0.8 rad/s in the lobes.
    'heading_lemniscate_25s': {'heading': 'path', 'period': 25.0},
}

#: Acceptance (:func:`acceptance`): the default controller's max error per axis at most this
#: share of classical's (where classical does not saturate) and at most pid's plus the margin.
CLASSICAL_RATIO = 0.5
PID_MARGIN_M = 0.01
#: The summary's readings of the acceptance check: key -> what the report calls it.
ACCEPTANCE_READINGS = {'acceptance': 'as the bars read',
                       'acceptance_noise_floor': "with the position sensor's own error as a floor"}


# -- cells -----------------------------------------------------------------------------------
def grid_a():
    """Return the settings of grid A's cells (see the module docstring)."""
    product = itertools.product(NATURAL_FREQUENCIES, DELAYS, MOTOR_TIME_CONSTANTS, ROTOR_DRAG,
                                WINDS)
    eth = [(*ETH_M100, True, wind) for wind in WINDS]
    damping, gain = GRID_A_SHAPE
    return [{'grid': 'A', 'trajectory': 'lemniscate_20s', 'natural_frequency': wn,
             'delay': delay, 'motor_time_constant': motor, 'rotor_drag': drag, 'wind': wind,
             'damping': damping, 'gain': gain}
            for wn, delay, motor, drag, wind in [*product, *eth]]


def grid_b():
    """Return the settings of grid B's cells: the preset plant x wind x trajectory."""
    return [{'grid': 'B', 'trajectory': name, 'wind': wind}
            for name in TRAJECTORIES for wind in WINDS]


def quick_cells():
    """Return a representative subset: grid A's corners and grid B's hardest paths.

    Grid A: the worst corner (delay, motor lag, rotor drag, 5 m/s) at every natural frequency,
    the mildest plant at the lowest frequency, delay alone and delay with drag in moderate
    wind; grid B: the 10 s lemniscate in 5 m/s, the circle and the heading path in 2.85 m/s.
    """
    # (natural frequency, delay, motor time constant, rotor drag, wind)
    picks = [(5.0, 0.04, 0.05, True, 5.0), (10.0, 0.04, 0.05, True, 5.0),
             (20.0, 0.04, 0.05, True, 5.0), (5.0, 0.0, 0.0, False, 0.0),
             (5.0, 0.04, 0.0, False, 2.85), (10.0, 0.04, 0.0, True, 2.85),
             (20.0, 0.0, 0.0, False, 5.0)]
    keys = ('natural_frequency', 'delay', 'motor_time_constant', 'rotor_drag', 'wind')
    cells = [cell for cell in grid_a() if tuple(cell[k] for k in keys) in picks]
    cells += [cell for cell in grid_b() if (cell['trajectory'], cell['wind']) in (
        ('lemniscate_10s', 5.0), ('circle_8s', 2.85), ('heading_lemniscate_25s', 2.85))]
    return cells


def plant_parameters(settings, exact_position=False, sim_set=None):
    """Return the flat sim parameters of a cell: the realistic preset with the cell's changes.

    ``exact_position`` turns the wandering GNSS error of ``/dji_sdk/local_position`` off (its
    noise 0); everything else (velocity and attitude noise, latency, the plant) stays.
    ``sim_set``: flat sim parameters set last, in every cell (e.g. ``{'imu.accel_noise': 0.0}``).
    Raises ValueError for an unknown name or an invalid value.
    """
    base = presets.REALISTIC_M100
    changes = {'wind.speed': float(settings['wind']), 'physics_rate_hz': PHYSICS_RATE_HZ}
    if exact_position:
        changes['local_position.noise'] = 0.0
    if 'natural_frequency' in settings:
        wn = float(settings['natural_frequency'])
        yaw = list(base.get('attitude.natural_frequency', [wn, wn, wn]))[2]
        changes.update({
            'attitude.natural_frequency': [wn, wn, float(yaw)],
            'attitude.delay': float(settings['delay']),
            'motor.time_constant': float(settings['motor_time_constant']),
            'drag.rotor_coefficient': (float(base.get('drag.rotor_coefficient', 0.0))
                                       if settings['rotor_drag'] else 0.0)})
        for key in ('damping', 'gain'):
            if key in settings:
                value = float(settings[key])
                changes[f'attitude.{key}'] = [value, value, list(base[f'attitude.{key}'])[2]]
    changes.update(sim_set or {})
    return presets.realistic_params(changes)


def designs(controllers=None):
    """Return {name: the controller-node parameters that entry flies} (model error included).

    A probe (:data:`PROBES`) has its controller's parameters and ``'probe'``: what it is given.
    """
    from quadrnn_ros.tools.flight import controller_values
    names = list(CONTROLLERS) if controllers is None else list(controllers)
    out = {}
    for name in names:
        base = PROBES.get(name, name)
        out[name] = controller_values({'model_error': MODEL_ERROR, **CONTROLLERS[base]},
                                      BASE_FILE)
        if name in PROBES:
            out[name]['probe'] = name
    return out


def _check_names(controllers):
    """Raise ValueError naming the entries that are neither controllers nor probes."""
    unknown = [name for name in controllers if name not in CONTROLLERS and name not in PROBES]
    if unknown:
        raise ValueError(f'unknown controller(s) {unknown}; known: '
                         f'{list(CONTROLLERS) + list(PROBES)}')


def flight_tasks(cells, controllers, duration=DURATION_S, seed=0, sim_overrides=None,
                 exact_position=False, sim_set=None):
    """Return (tasks, index): the distinct flights of the cells x controllers.

    The plant of a cell is :func:`plant_parameters` (with ``exact_position`` and ``sim_set``),
    or ``sim_overrides(settings)`` when given.

    Controllers whose parameters coincide (e.g. ``rnn`` and ``rnn_delta`` while the shipped
    file is the paper's structure) fly once per cell; ``index[(cell, name)]`` is the task.
    """
    merged = {}
    for name, values in designs(controllers).items():
        overrides = {'model_error': MODEL_ERROR, **CONTROLLERS[PROBES.get(name, name)]}
        merged[name] = (overrides, json.dumps(values, sort_keys=True))
    tasks, index, seen = [], {}, {}
    for c, settings in enumerate(cells):
        sim = (plant_parameters(settings, exact_position, sim_set) if sim_overrides is None
               else dict(sim_overrides(settings)))
        trajectory = dict(TRAJECTORIES[settings['trajectory']])
        for name in controllers:
            overrides, values = merged[name]
            key = (c, values)
            if key not in seen:
                seen[key] = len(tasks)
                tasks.append({'cell': c, 'sim': sim, 'controller': overrides,
                              'trajectory': trajectory, 'duration': float(duration),
                              'seed': int(seed), 'true_force': name in PROBES})
            index[(c, name)] = seen[key]
    return tasks, index


# -- one flight --------------------------------------------------------------------------------
def flight_metrics(record, start=START_S):
    """Return the per-controller metrics of a :class:`~quadrnn_ros.tools.flight.FlightRecord`."""
    from quadrnn_ros.tools.metrics import limit_cycle
    error = record.position - record.ref_position
    norms = np.linalg.norm(error, axis=1)
    finite = bool(np.all(np.isfinite(error)))
    diverged = (not finite) or record.stopped_early or bool(np.nanmax(norms) > DIVERGED_ERROR_M) \
        or not math.isfinite(record.weights_max_abs)
    after = record.time >= start
    if not after.any():
        after = np.ones(len(record.time), dtype=bool)
    err = np.nan_to_num(error[after], nan=math.inf)
    cycle = limit_cycle(record.time, record.tilt_command, start)
    noise = np.abs(record.position_noise[after])
    noted = np.isfinite(noise).all(axis=1)
    noise_max = noise[noted].max(axis=0).tolist() if noted.any() else None
    return {
        'max_error_m': np.abs(err).max(axis=0).tolist(),
        'rms_error_m': np.sqrt(np.mean(np.square(err), axis=0)).tolist(),
        'diverged': bool(diverged),
        'limit_cycle': bool(cycle['detected']),
        'limit_cycle_amplitude_deg': cycle['amplitude_deg'],
        'limit_cycle_frequency_hz': cycle['frequency_hz'],
        'saturated_fraction': float(np.mean(record.saturated[after])),
        'weights_max_abs': float(record.weights_max_abs),
        'position_noise_max_m': noise_max,
        'failsafe_activations': int(record.failsafe_activations),
        'flown_s': float(record.time[-1]) if len(record.time) else 0.0,
        'wall_s': float(record.wall_s),
    }


def run_task(task):
    """Fly one task of :func:`flight_tasks` and return its metrics (a worker's job)."""
    from quadrnn_ros.tools import flight
    started = time.process_time()
    record = flight.fly(sim=task['sim'], controller=task['controller'],
                        trajectory=task['trajectory'], duration=task['duration'],
                        seed=task['seed'], controller_file=BASE_FILE,
                        true_force=task.get('true_force', False))
    metrics = flight_metrics(record)
    metrics['cpu_s'] = time.process_time() - started
    return metrics


def _work(item):
    number, task = item
    return number, run_task(task)


# -- summary -----------------------------------------------------------------------------------
def acceptance(cells, default=DEFAULT, noise_floor=False):
    """Return the acceptance check of the default controller as data.

    A cell fails when the default controller diverged or limit-cycled, or its max error on
    some axis exceeds :data:`CLASSICAL_RATIO` x classical's (only where classical did not
    saturate on any tick after the start), or exceeds pid's by more than :data:`PID_MARGIN_M`.
    A cell where classical and pid both diverged is excludable (no baseline to compare with).
    Comparisons with a controller that was not flown are skipped.

    With ``noise_floor`` the two error bars are read against the sensor: an axis whose max
    error is within the largest error of the position samples themselves
    (``position_noise_max_m`` of the default's flight) is not counted against the controller,
    as no law that flies on that sensor can be asked to be more exact than it. Divergence and
    limit cycles count as before.
    """
    failing, excludable = [], []
    for c, cell in enumerate(cells):
        results = cell['controllers']
        if default not in results:
            continue
        mine = results[default]
        errors = list(mine['max_error_m'])
        floor = mine.get('position_noise_max_m') if noise_floor else None
        if floor is not None:
            errors = [0.0 if a <= f else a for a, f in zip(errors, floor)]
        classical, pid = results.get('classical'), results.get('pid')
        if classical is not None and pid is not None and classical['diverged'] \
                and pid['diverged']:
            excludable.append(c)
        reasons = []
        if mine['diverged']:
            reasons.append('diverged')
        if mine['limit_cycle']:
            reasons.append('limit_cycle')
        if classical is not None and classical['saturated_fraction'] == 0.0 and any(
                a > CLASSICAL_RATIO * b for a, b in zip(errors, classical['max_error_m'])):
            reasons.append(f'max error above {CLASSICAL_RATIO:g} x classical')
        if pid is not None and any(a > b + PID_MARGIN_M
                                   for a, b in zip(errors, pid['max_error_m'])):
            reasons.append(f'max error above pid + {PID_MARGIN_M * 100:g} cm')
        if reasons:
            failing.append({'cell': c, 'reasons': reasons, 'excludable': c in excludable})
    counted = [f for f in failing if not f['excludable']]
    return {'controller': default, 'noise_floor': bool(noise_floor), 'failing_cells': failing,
            'excludable_cells': excludable, 'passed': not counted}


def summarise(cells, default=DEFAULT):
    """Return the summary: per controller counts and worst error, and :func:`acceptance`."""
    names = []
    for cell in cells:
        names += [name for name in cell['controllers'] if name not in names]
    per = {}
    for name in names:
        results_by_cell = [(c, cell['controllers'][name]) for c, cell in enumerate(cells)
                           if name in cell['controllers']]
        worst = max(results_by_cell, key=lambda item: max(item[1]['max_error_m']))
        per[name] = {
            'cells': len(results_by_cell),
            'diverged_cells': [c for c, r in results_by_cell if r['diverged']],
            'limit_cycle_cells': [c for c, r in results_by_cell if r['limit_cycle']],
            'diverged': sum(r['diverged'] for _, r in results_by_cell),
            'limit_cycle': sum(r['limit_cycle'] for _, r in results_by_cell),
            'worst_max_error_m': max(worst[1]['max_error_m']),
            'worst_cell': worst[0],
        }
    return {'controllers': per, 'acceptance': acceptance(cells, default),
            'acceptance_noise_floor': acceptance(cells, default, noise_floor=True)}


# -- running ---------------------------------------------------------------------------------
class ProgressBar:
    """A one-line progress bar on stderr, rewritten in place."""

    def __init__(self, total, stream=None, width=30):
        """Start a bar for ``total`` flights."""
        self.total, self.done, self.width = total, 0, width
        self.stream = stream if stream is not None else sys.stderr
        self.started = time.monotonic()

    def update(self):
        """Count one finished flight and redraw."""
        self.done += 1
        elapsed = time.monotonic() - self.started
        left = elapsed / self.done * (self.total - self.done)
        filled = int(round(self.width * self.done / self.total))
        end = '\n' if self.done == self.total else ''
        print(f"\rrobustness [{'#' * filled}{'.' * (self.width - filled)}] {self.done}/"
              f'{self.total} flights, {elapsed:.0f} s elapsed, ~{left:.0f} s left ', end=end,
              file=self.stream, flush=True)


def execute(cells, controllers=None, jobs=1, duration=DURATION_S, seed=0, progress=False,
            sim_overrides=None, exact_position=False, sim_set=None):
    """Fly every cell with every controller; return ``{'cells', 'wall_s', 'summary', 'design'}``.

    ``design`` holds, per controller, every controller-node parameter it flew.

    Args:
        cells: list of cell settings (:func:`grid_a`, :func:`grid_b`, :func:`quick_cells`).
        controllers: names of :data:`CONTROLLERS` (None: all).
        jobs: worker processes (multiprocessing, 'spawn'); 1 flies in this process.
        duration: simulated seconds per flight; seed: the seed of every flight.
        progress: draw a progress bar on stderr.
        sim_overrides: optional callable(settings) -> flat sim parameters replacing
            :func:`plant_parameters` (tests, other plant families).
        exact_position: fly without the GNSS position error (:func:`plant_parameters`), to
            tell what the sensor costs from what the controllers do; the summary records it.
        sim_set: flat sim parameters set in every cell (:func:`plant_parameters`), recorded in
            the summary.
    """
    controllers = list(CONTROLLERS) if controllers is None else list(controllers)
    _check_names(controllers)
    tasks, index = flight_tasks(cells, controllers, duration, seed, sim_overrides,
                                exact_position, sim_set)
    bar = ProgressBar(len(tasks)) if progress and tasks else None
    started = time.monotonic()
    results = [None] * len(tasks)
    items = list(enumerate(tasks))
    if jobs <= 1:
        for item in items:
            number, result = _work(item)
            results[number] = result
            if bar is not None:
                bar.update()
    else:
        context = multiprocessing.get_context('spawn')
        with context.Pool(min(jobs, len(tasks))) as pool:
            for number, result in pool.imap_unordered(_work, items):
                results[number] = result
                if bar is not None:
                    bar.update()
    wall = time.monotonic() - started
    out = [{'settings': dict(settings),
            'controllers': {name: results[index[(c, name)]] for name in controllers}}
           for c, settings in enumerate(cells)]
    summary = summarise(out)
    summary.update({'flights': len(tasks), 'jobs': int(jobs), 'seed': int(seed),
                    'duration_s': float(duration), 'physics_rate_hz': PHYSICS_RATE_HZ,
                    'exact_position': bool(exact_position and sim_overrides is None),
                    'sim_set': dict(sim_set or {}) if sim_overrides is None else {}})
    return {'cells': out, 'wall_s': wall, 'summary': summary,
            'design': json_safe(designs(controllers))}


def _label(settings):
    if settings['grid'] == 'A':
        return (f"A wn {settings['natural_frequency']:4.1f} delay {settings['delay']:.2f} "
                f"motor {settings['motor_time_constant']:.2f} "
                f"drag {'on ' if settings['rotor_drag'] else 'off'} wind {settings['wind']:4.2f}")
    return f"B {settings['trajectory']:<24} wind {settings['wind']:4.2f}"


def table(result):
    """Return the printed table: one row per cell, max error norm [cm] per controller."""
    cells = result['cells']
    names = list(cells[0]['controllers']) if cells else []
    width = max(10, *(len(n) + 1 for n in names)) if names else 10
    lines = [f"{'cell':>4}  {'settings':<60}" + ''.join(f'{n:>{width - 2}}  ' for n in names)]
    for c, cell in enumerate(cells):
        row = f'{c:4d}  {_label(cell["settings"]):<60}'
        for name in names:
            r = cell['controllers'][name]
            flag = ('D' if r['diverged'] else '') + ('L' if r['limit_cycle'] else '')
            row += f'{100.0 * max(r["max_error_m"]):>{width - 2}.1f}{flag:<2}'
        lines.append(row)
    lines.append('(max over x, y, z of the max error after the start [cm]; D diverged, '
                 'L limit cycle)')
    summary = result['summary']
    for name, s in summary['controllers'].items():
        lines.append(f"  {name:<20} diverged {s['diverged']:3d}, limit cycle "
                     f"{s['limit_cycle']:3d}, worst max error {100 * s['worst_max_error_m']:.1f}"
                     f" cm (cell {s['worst_cell']})")
    for key, how in ACCEPTANCE_READINGS.items():
        check = summary.get(key)
        if check is None:
            continue
        lines.append(f"  acceptance of {check['controller']}, {how}: "
                     f"{'PASS' if check['passed'] else 'FAIL'} ({len(check['failing_cells'])} "
                     f"failing cells, {len(check['excludable_cells'])} excludable)")
    if summary.get('exact_position'):
        lines.append('  flown with the GNSS position error off (--exact-position)')
    for name, value in summary.get('sim_set', {}).items():
        lines.append(f'  flown with the sim parameter {name} = {value} (--sim)')
    lines.append(f"  {summary['flights']} flights, wall {result['wall_s']:.1f} s with "
                 f"{summary['jobs']} job(s)")
    return '\n'.join(lines)


def write_json(result, path):
    """Write an :func:`execute` result to ``path`` as the committed matrices are (JSON)."""
    with open(path, 'w', encoding='utf-8') as stream:
        json.dump(json_safe(result), stream, indent=1)
        stream.write('\n')


def _sim_settings(pairs):
    """Return {name: value} of ``--sim NAME=VALUE`` pairs (values parsed as YAML)."""
    import yaml
    settings = {}
    for pair in pairs:
        name, sep, text = pair.partition('=')
        if not sep or not name.strip():
            raise ValueError(f'expected NAME=VALUE, got {pair!r}')
        try:
            settings[name.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ValueError(f'{name.strip()}: cannot read the value {text!r}') from error
    return settings


def main(argv=None):
    """Run ``python -m quadrnn_ros robustness``; return the exit status."""
    parser = argparse.ArgumentParser(prog='quadrnn_ros robustness',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--jobs', type=int_at_least(1), default=os.cpu_count() or 1,
                        help='worker processes (default: the number of CPUs)')
    parser.add_argument('--json', metavar='FILE', help='write the cells and summary as JSON')
    parser.add_argument('--quick', action='store_true', help='a representative subset')
    parser.add_argument('--grid', choices=('A', 'B', 'all'), default='all')
    parser.add_argument('--controllers', default=','.join(CONTROLLERS),
                        help='comma-separated names (default: all of ' + ', '.join(CONTROLLERS)
                        + '; the probe ' + ', '.join(PROBES) + ' on request)')
    parser.add_argument('--seed', type=int_at_least(0), default=0)
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    parser.add_argument('--exact-position', action='store_true',
                        help='fly without the GNSS position error (local_position noise 0; '
                        'everything else stays): what the controllers do without the sensor')
    parser.add_argument('--sim', action='append', default=[], metavar='NAME=VALUE',
                        help='set a sim parameter in every cell, value in YAML (repeatable; e.g. '
                        'imu.accel_noise=0 for a noise-free accelerometer)')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        sim_set = _sim_settings(args.sim)
        plant_parameters(grid_a()[0], args.exact_position, sim_set)
    except ValueError as error:
        parser.error(f'--sim: {error}')
    controllers = [name.strip() for name in args.controllers.split(',') if name.strip()]
    if not controllers:
        parser.error('--controllers: no name given')
    try:
        _check_names(controllers)
    except ValueError as error:
        parser.error(str(error))
    if args.quick:
        cells = [cell for cell in quick_cells() if args.grid in ('all', cell['grid'])]
    else:
        cells = (grid_a() if args.grid in ('A', 'all') else []) + \
            (grid_b() if args.grid in ('B', 'all') else [])
    try:
        result = execute(cells, controllers, args.jobs, seed=args.seed,
                         progress=not args.quiet, exact_position=args.exact_position,
                         sim_set=sim_set)
    except KeyboardInterrupt:
        return 130
    print(table(result))
    if args.json:
        write_json(result, args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
