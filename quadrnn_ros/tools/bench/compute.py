"""The ``compute`` section: controller tick, physics step, offline and SIL real-time factors.

The latency of the controller node is :mod:`quadrnn_ros.tools.bench.latency`'s part of it.
"""

from dataclasses import replace
import time

import numpy as np

from quadrnn_ros.tools import report
from quadrnn_ros.tools.bench.common import (check, guarded, import_measured, module_missing,
                                            TARGETS, timing_stats)
from quadrnn_ros.tools.bench.latency import measure_latency


class TimedController:
    """Wrap a controller and record the wall time of each ``update`` call [ns].

    Attribute access is forwarded, so the offline simulator finds the observers as usual.
    """

    def __init__(self, inner):
        """Wrap ``inner`` (a core Controller)."""
        self.inner = inner
        self.times_ns = []

    def __getattr__(self, name):
        """Forward everything else to the wrapped controller."""
        return getattr(self.inner, name)

    def update(self, t, state, ref):
        """Call the wrapped controller (see core Controller) and record how long it took."""
        start = time.perf_counter_ns()
        out = self.inner.update(t, state, ref)
        self.times_ns.append(time.perf_counter_ns() - start)
        return out


def _fly_timed(scenario, kind, ticks, seed, rnn_backend=None):
    """Fly ``scenario`` closed loop for ``ticks`` control steps; return per-tick times [ns]."""
    from quadrnn_ros.common.params import load_vehicle
    from quadrnn_ros.common.trajectory import make_trajectory
    from quadrnn_ros.tools import scenarios
    from quadrnn_ros.tools.sim import simulate
    controller = TimedController(scenarios.build_controller(kind, scenario, seed,
                                                            rnn_backend))
    disturbance, wind = scenarios.environment(scenario, seed)
    simulate(load_vehicle(scenario.vehicle), controller, make_trajectory(scenario.trajectory),
             ticks * scenario.control_dt, scenario.dt, scenario.control_dt, None, disturbance,
             wind, scenario.rotor_limits)
    return controller.times_ns


#: Controller label of the rnn rows timed with the observers' numpy backend.
NUMPY_RNN = 'rnn (numpy backend)'


def measure_tick(config, progress):
    """Time ``BacksteppingController.update`` (both laws, both RNN updates) per neuron count.

    Each controller flies the lemniscate scenario closed loop in the offline simulator (M100
    plant, wind, control at 1 kHz); every call of ``update`` is timed with
    ``time.perf_counter_ns`` and the first ``tick_warmup`` ticks are discarded. The rnn rows
    use the observers' default backend (the compiled kernel where it is built); 5 neurons
    are also timed with the numpy backend, and classical and pid the same way, for
    comparison.
    """
    from quadrnn_ros.control import rnn
    from quadrnn_ros.tools import scenarios
    scenario = scenarios.LEMNISCATE
    ticks = config.tick_warmup + config.tick_samples
    rows = []
    # (row label, controller kind, neurons, RNN backend: None for the default)
    cases = [('rnn', 'rnn', n, None) for n in config.neurons]
    if rnn.DEFAULT_BACKEND != 'numpy':
        cases.append((NUMPY_RNN, 'rnn', 5, 'numpy'))
    cases += [('classical', 'classical', None, None), ('pid', 'pid', None, None)]
    for label, kind, neurons, backend in cases:
        progress(f'compute: tick {label}' + (f' {neurons} neurons' if neurons else ''))
        if kind == 'pid' and module_missing('quadrnn_ros.control.pid'):
            rows.append({'controller': kind, 'neurons': None,
                         **module_missing('quadrnn_ros.control.pid')})
            continue
        run = scenario if neurons is None else replace(
            scenario, rnn=replace(scenario.rnn, neurons=neurons))
        times = _fly_timed(run, kind, ticks, config.seed, backend)[config.tick_warmup:]
        row = {'controller': label, 'neurons': neurons,
               'rnn_backend': (backend or rnn.DEFAULT_BACKEND) if kind == 'rnn' else None,
               **timing_stats(times)}
        if label == 'rnn' and neurons == 5:
            row['check'] = check(row['median_us'], TARGETS['tick_median_us_5_neurons'], '<=')
        rows.append(row)
    medians = {(r['controller'], r['neurons']): r['median_us'] for r in rows if 'median_us' in r}
    ratios = []
    base = medians.get(('rnn', 5))
    if base:
        for n in config.neurons:
            if n != 5 and ('rnn', n) in medians:
                ratios.append({'label': f'rnn {n} neurons / rnn 5 neurons',
                               'value': medians[('rnn', n)] / base})
        if (NUMPY_RNN, 5) in medians:
            ratios.append({'label': f'{NUMPY_RNN} 5 neurons / rnn 5 neurons',
                           'value': medians[(NUMPY_RNN, 5)] / base})
        for kind in ('classical', 'pid'):
            if (kind, None) in medians:
                ratios.append({'label': f'rnn 5 neurons / {kind}',
                               'value': base / medians[(kind, None)]})
    return {'what': (f'One call of `update(t, state, ref)` of the controller built by '
                     '`scenarios.build_controller(kind, LEMNISCATE)` (for rnn: position and '
                     'attitude laws with both RNN updates, `RNNConfig(neurons=N)`, the observers '
                     'on their compiled kernel `control/_rnn_kernel.c` unless the row says numpy '
                     'backend), flown closed loop on the lemniscate scenario in the offline '
                     f'simulator at {report.fmt(1.0 / scenario.control_dt)} Hz; each call timed '
                     f'with `time.perf_counter_ns`, the first {config.tick_warmup} ticks '
                     'discarded. Garbage collection stays on, as in a node.'),
            'scenario': scenario.name, 'warmup': config.tick_warmup, 'rows': rows,
            'ratios': ratios}


def measure_physics(config, progress):
    """Time one physics step (``QuadrotorModel.actuate`` + ``step``, RK4) of each plant.

    The vehicle hovers under hover thrust with the scenario's wind and disturbance applied,
    so every step does the full work.
    """
    from quadrnn_ros.common.params import load_vehicle
    from quadrnn_ros.common.state import State
    from quadrnn_ros.plant.model import QuadrotorModel
    from quadrnn_ros.tools import scenarios
    rows = []
    for scenario in (scenarios.REGULATION, scenarios.LEMNISCATE):
        progress(f'compute: physics step, {scenario.name} plant')
        params = load_vehicle(scenario.vehicle)
        model = QuadrotorModel(params, rotor_limits=scenario.rotor_limits)
        disturbance, wind = scenarios.environment(scenario, config.seed)
        x = State.hover((0.0, 0.0, 1.0), 0.0).to_vector()
        u_cmd = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
        dt = scenario.dt
        times = []
        for k in range(config.physics_samples):
            t = k * dt
            wind_now = wind.step(dt, x[0:3], x[3:6]) if wind is not None else (0.0, 0.0, 0.0)
            start = time.perf_counter_ns()
            u, w_bar = model.actuate(u_cmd)
            x = model.step(x, u, w_bar, dt, t, wind_now, disturbance)
            times.append(time.perf_counter_ns() - start)
        label = (f'{scenario.name}: {scenario.vehicle} parameters, rotor limits '
                 f'{"on" if scenario.rotor_limits else "off"}')
        rows.append({'label': label, **timing_stats(times)})
    return {'what': ('One `model.actuate(u_cmd)` plus `model.step(...)` (RK4, dt '
                     f'{report.fmt(scenarios.REGULATION.dt * 1e3)} ms) with the wind or '
                     'disturbance of the scenario, near hover; each timed with '
                     '`time.perf_counter_ns` (the step of the wind model itself is outside the '
                     'timed part).'),
            'rows': rows}


def _regulation_walls(config, progress, rnn_backend=None):
    """Time ``regulation_repeats`` runs of the regulation study.

    Returns a dict: ``wall_s`` (each whole call) and ``loop_wall_s`` (each simulator loop)
    [s], ``wall_s_median``, ``wall_s_min`` [s] and the median's ``real_time_factor``.
    """
    from quadrnn_ros.tools import scenarios
    walls, loops = [], []
    for index in range(config.regulation_repeats):
        progress(f'compute: offline regulation run {index + 1}/{config.regulation_repeats}'
                 + (f' ({rnn_backend} backend)' if rnn_backend else ''))
        start = time.perf_counter()
        _, result = scenarios.run(scenarios.REGULATION, 'rnn', config.regulation_duration,
                                  config.seed, rnn_backend=rnn_backend)
        walls.append(time.perf_counter() - start)
        loops.append(result.wall_time_s)
    median = float(np.median(walls))
    return {'wall_s': walls, 'loop_wall_s': loops, 'wall_s_median': median,
            'wall_s_min': float(min(walls)),
            'real_time_factor': config.regulation_duration / median}


def measure_offline(config, progress):
    """Wall time and real-time factor of ``scenarios.run(REGULATION, 'rnn')``.

    Timed with the observers' default backend (the target applies to it) and then, for
    comparison, with the numpy backend.
    """
    from quadrnn_ros.control import rnn
    from quadrnn_ros.tools import scenarios
    timed = _regulation_walls(config, progress)
    reference = None
    if rnn.DEFAULT_BACKEND != 'numpy':
        reference = {'label': 'regulation, rnn, numpy backend',
                     **_regulation_walls(config, progress, 'numpy')}
    target_rtf = TARGETS['regulation_duration_s'] / TARGETS['regulation_wall_s']
    return {'what': ("`scenarios.run(REGULATION, 'rnn', duration)`: controller and physics at "
                     f'{report.fmt(1.0 / scenarios.REGULATION.dt)} Hz in one Python loop, wall '
                     'time of the whole call (set-up included) with `time.perf_counter`. The '
                     f'target, a {report.fmt(TARGETS["regulation_duration_s"])} s run '
                     f'in at most {report.fmt(TARGETS["regulation_wall_s"])} s, is a real-time '
                     f'factor of at least {report.fmt(target_rtf)}.'),
            'label': 'regulation, rnn', 'rnn_backend': rnn.DEFAULT_BACKEND,
            'numpy_backend': reference, 'duration_s': config.regulation_duration,
            'repeats': config.regulation_repeats, **timed,
            'target_real_time_factor': target_rtf,
            'check': check(timed['real_time_factor'], target_rtf, '>=')}


def measure_sil(config, progress):
    """Real-time factor of the one-process sim-in-the-loop run (:mod:`quadrnn_ros.tools.sil`)."""
    sil, missing = import_measured('quadrnn_ros.tools.sil', 'run_sil')
    if missing:
        return missing
    progress(f'compute: sim in the loop, {report.fmt(config.sil_duration)} s')
    result = sil.run_sil(duration=config.sil_duration)
    rtf = float(result['real_time_factor'])
    return {'what': ('`quadrnn_ros.tools.sil.run_sil(duration)`: sim, trajectory and controller '
                     'nodes in one process on one executor, lockstep, simulated time; the '
                     'real-time factor is simulated time over wall time as sil reports it.'),
            'label': 'sil, lemniscate', 'duration_s': config.sil_duration,
            'wall_s': float(result['wall_s']), 'real_time_factor': rtf,
            'max_error_cm': [100.0 * v for v in result['max_error_m']],
            'rms_error_cm': [100.0 * v for v in result['rms_error_m']],
            'check': check(rtf, TARGETS['sil_real_time_factor'], '>=')}


def measure_compute(config, progress):
    """Run every compute benchmark; return their dicts by name."""
    # sil before latency: a sil run refuses to share its ROS domain with another graph, and
    # the latency benchmark's nodes (and its controller process) are on that domain.
    return {'tick': guarded(measure_tick, config, progress),
            'physics_step': guarded(measure_physics, config, progress),
            'offline_run': guarded(measure_offline, config, progress),
            'sil': guarded(measure_sil, config, progress),
            'latency': guarded(measure_latency, config, progress)}
