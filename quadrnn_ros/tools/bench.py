"""``python -m quadrnn_ros bench``: measure, then rewrite ``docs/results.md`` from the results.

Usage::

    python -m quadrnn_ros bench [--quick] [--out docs/results.md] [--figures docs/figures]
                                [--json docs/results.json] [--sections a,b,...]
                                [--rerun-matrix] [--merge]

``--merge`` measures only ``--sections`` and keeps the others from the existing ``--json``
(the report names them and the commit they come from); ``--rerun-matrix`` flies the robustness
matrix even when ``docs/robustness_matrix.json`` is current.

Sections (each a function that returns a JSON-ready dict; a section whose module does not
exist yet returns ``{'status': 'not measured', 'reason': '<module> missing'}``, never a
number):

* ``machine``: CPU, cores, Python/numpy/rclpy versions, date, git commit.
* ``headline``: the section VI headline on the realistic plant: the lockstep sim-in-the-loop
  (:func:`quadrnn_ros.tools.sil.fly`, its default realistic M100) flying the 40 s lemniscate in
  the paper's 2.85 m/s wind over several seeds (sensor noise, turbulence, RNN initial weights),
  rnn and classical; the maximum error over the seeds beside the paper's hardware figures, and
  the paper's "less u1 effort" claim checked on these flights and on the regulation study.
* ``matrix``: the robustness matrix (:mod:`quadrnn_ros.tools.robustness`) summarised: a table
  per controller and a heat map of the max error per cell; reused from
  ``docs/robustness_matrix.json`` when that file is current (its cells and controllers are
  today's), else flown here (about 7 minutes on 2 cores).
* ``compute``: controller tick for 3/5/10/20 neurons (plus classical and pid), physics
  step, the offline regulation run's wall time and real-time factor, state-in to
  setpoint-out latency of the controller node (one process, two processes), and the
  sim-in-the-loop real-time factor.
* ``quality``: rnn, classical and pid on the regulation study and on the lemniscate at
  several mean wind speeds; per-axis RMS and max error, RMS effort, ratios.
* ``robustness``: the Monte Carlo fault campaign's summary.
* ``figures``: the paper's figures of the regulation study and of the lemniscate at the
  paper's wind, drawn by :mod:`quadrnn_ros.tools.plotting` from the quality runs.

Every derived figure (centimetres, ratios, real-time factors, PASS/MISS against the targets
of issues 2 and 3) is computed here and stored in the dict; :mod:`quadrnn_ros.tools.report` only
formats it. All flights are simulated.
"""

import argparse
from dataclasses import asdict, dataclass, replace
import datetime
import importlib
import importlib.metadata
import importlib.util
import json
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np
from quadrnn_ros.nodes import use_local_ros

from quadrnn_ros.tools import report
from quadrnn_ros.tools.cli import json_safe, stop_process

#: Targets: controller tick and offline run (compute), latency and sim in the loop.
TARGETS = {
    'tick_median_us_5_neurons': 100.0,
    'regulation_duration_s': 20.0,
    'regulation_wall_s': 2.0,
    'latency_median_ms_one_process': 0.5,
    'sil_real_time_factor': 3.0,
}

SECTIONS = ('machine', 'headline', 'matrix', 'compute', 'quality', 'robustness', 'figures')


@dataclass(frozen=True)
class BenchConfig:
    """What to measure and for how long.

    Attributes:
        quick: the short configuration (for the test); stated in the report.
        neurons: RNN sizes of the tick benchmark.
        tick_warmup, tick_samples: controller ticks discarded, then timed, per controller.
        physics_samples: physics steps timed per plant.
        regulation_duration: simulated time of the offline regulation runs [s].
        regulation_repeats: how often the timed regulation run is repeated.
        lemniscate_duration: simulated time of the lemniscate runs [s].
        wind_speeds: mean wind speeds of the lemniscate study [m/s].
        controllers: controller kinds of the quality study.
        latency_samples: state messages timed per latency path.
        sil_duration: simulated time of the sim-in-the-loop run [s].
        campaign_runs: Monte Carlo runs of the campaign (None: the campaign's default).
        campaign_duration: simulated time of each campaign run [s] (None: default).
        seed: seed of turbulence and RNN initialisation.
        headline_duration: simulated time of each headline SIL flight [s].
        headline_seeds: seeds of the headline flights (the headline is the max over them).
        headline_controllers: controller kinds of the headline flights.
        headline_settle_s: the 'after the start' figures count from this time [s].
        matrix_reuse: reuse docs/robustness_matrix.json when it is current.
        matrix_quick: fly only the first two cells of ``robustness.quick_cells`` with rnn and
            classical for ``matrix_duration`` s (the quick configuration's stand-in).
        matrix_duration: simulated time per matrix flight [s] (None: the matrix's 30 s).
    """

    quick: bool = False
    neurons: tuple = (3, 5, 10, 20)
    tick_warmup: int = 1000
    tick_samples: int = 20000
    physics_samples: int = 20000
    regulation_duration: float = 20.0
    regulation_repeats: int = 3
    lemniscate_duration: float = 40.0
    wind_speeds: tuple = (0.0, 2.85, 5.0, 8.0)
    controllers: tuple = ('rnn', 'classical', 'pid')
    latency_samples: int = 2000
    sil_duration: float = 30.0
    campaign_runs: int = None
    campaign_duration: float = None
    seed: int = 0
    headline_duration: float = 40.0
    headline_seeds: tuple = (0, 1, 2, 3, 4)
    headline_controllers: tuple = ('rnn', 'classical')
    headline_settle_s: float = 5.0
    matrix_reuse: bool = True
    matrix_quick: bool = False
    matrix_duration: float = None


FULL = BenchConfig()
QUICK = BenchConfig(quick=True, tick_warmup=100, tick_samples=400, physics_samples=1000,
                    regulation_duration=2.0, regulation_repeats=1, lemniscate_duration=3.0,
                    wind_speeds=(0.0, 2.85), latency_samples=100, sil_duration=2.0,
                    campaign_runs=2, campaign_duration=2.0, headline_duration=2.0,
                    headline_seeds=(0, 1), headline_settle_s=1.0, matrix_reuse=False,
                    matrix_quick=True, matrix_duration=3.0)


def not_measured(reason):
    """Return the marker dict of something that was not measured, with its reason."""
    return {'status': report.NOT_MEASURED, 'reason': str(reason)}


def module_missing(name):
    """Return the not-measured dict if module ``name`` does not exist, else None."""
    try:
        found = importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        found = False
    return None if found else not_measured(f'{name} missing')


def check(value, target, op):
    """Return {'target', 'op', 'pass'}: whether ``value`` meets ``target`` (op '<=' or '>=')."""
    ok = value <= target if op == '<=' else value >= target
    return {'target': float(target), 'op': op, 'pass': bool(ok)}


#: Below this magnitude a denominator counts as zero (a u4 RMS of 1e-17 N m is round-off).
RATIO_FLOOR = 1e-9


def ratio(numerator, denominator):
    """Return numerator / denominator, or None where the denominator is ~0 or not finite."""
    if not (math.isfinite(numerator) and math.isfinite(denominator)) \
            or abs(denominator) < RATIO_FLOOR:
        return None
    return numerator / denominator


def timing_stats(samples_ns):
    """Return median, p99, mean and max [us] and the count of per-call times [ns]."""
    a = np.asarray(samples_ns, dtype=float) * 1e-3
    return {'median_us': float(np.median(a)), 'p99_us': float(np.percentile(a, 99.0)),
            'mean_us': float(np.mean(a)), 'max_us': float(np.max(a)), 'samples': int(a.size)}


# --- machine -------------------------------------------------------------------------------------


def _git(*args):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        done = subprocess.run(['git', *args], cwd=root, capture_output=True, text=True,
                              timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.rstrip('\n')  # keep the leading blanks of `git status --porcelain`


def _version(*distributions):
    for name in distributions:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return 'not installed'


def _cpu_model():
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as stream:
            for line in stream:
                if line.lower().startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def measure_machine(own_outputs=()):
    """Describe the machine and the code: CPU, cores, versions, date (UTC), git commit.

    Args:
        own_outputs: paths this run writes; left out of the list of uncommitted files.
    """
    status = _git('status', '--porcelain') or ''
    root = _git('rev-parse', '--show-toplevel') or '.'
    own = tuple(os.path.relpath(path, root) for path in own_outputs)
    dirty = [line[3:] for line in status.splitlines()
             if line[3:] and not any(line[3:].startswith(o.rstrip('/')) for o in own)]
    return {
        'cpu_model': _cpu_model(),
        'cores': os.cpu_count(),
        'python': platform.python_version(),
        'numpy': np.__version__,
        'rclpy': _version('ros-jazzy-rclpy', 'rclpy'),
        'matplotlib': _version('matplotlib'),
        'platform': platform.platform(),
        'date': datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
        'commit': _git('rev-parse', 'HEAD') or 'unknown',
        'load_average_1min_at_start': os.getloadavg()[0],
        'commit_dirty': bool(dirty),
        'dirty_files': dirty,
    }


# --- compute -------------------------------------------------------------------------------------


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


#: Label of the in-node latency row ("state message arriving -> setpoint published").
IN_NODE_LABEL = ('controller node, one process, inside the node: state message arriving -> '
                 'setpoint published')
#: Controller parameters of the latency benchmark (see :func:`measure_latency`).
LATENCY_CONTROLLER_PARAMETERS = {'use_sim_time': True, 'auto_enable': True,
                                 'require_in_air': False, 'reference_timeout': 60.0}
#: Ticks before the timed ones (engagement, first RNN steps, DDS warm-up).
LATENCY_WARMUP = 50
#: A reference is (re)published every this many ticks; those ticks are not timed.
LATENCY_REFERENCE_EVERY = 500
#: Wall time [s] to wait for the setpoint of one tick before counting it lost.
LATENCY_TIMEOUT_S = 0.5


class LatencyDriver:
    """Stand in for dji_sdk and /clock around a controller node; time its setpoints.

    Per tick it publishes the state (local_position, velocity, attitude, imu, all stamped
    with the tick time, a level hover at the reference) and then the /clock message of that
    time, which fires the controller's timer; the setpoint callback records when the Joy of
    that tick (header stamp = tick time) arrives and whether it is DJI's brake setpoint (the
    tick did not see this tick's state: the state timeout is one period).
    """

    def __init__(self, node, reference_position=(0.0, 0.0, 2.0)):
        """Create the publishers and the setpoint subscription on ``node``."""
        from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, Joy
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from quadrnn_ros.common import dji
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node = node
        self.position = np.asarray(reference_position, dtype=float)
        self.types = {'position': PointStamped, 'velocity': Vector3Stamped,
                      'attitude': QuaternionStamped, 'imu': Imu, 'clock': Clock}
        topics = {'position': dji.TOPIC_LOCAL_POSITION, 'velocity': dji.TOPIC_VELOCITY,
                  'attitude': dji.TOPIC_ATTITUDE, 'imu': dji.TOPIC_IMU, 'clock': '/clock'}
        self.pubs = {name: node.create_publisher(self.types[name], topic, qos)
                     for name, topic in topics.items()}
        self.pubs['reference'] = node.create_publisher(MultiDOFJointTrajectory,
                                                       dji.TOPIC_REFERENCE, qos)
        self.setpoint_sub = node.create_subscription(Joy, dji.TOPIC_SETPOINT, self._on_joy, qos)
        self.brake_flag = dji.BRAKE_FLAG
        self.expected_ns = None
        self.arrival_ns = None
        self.braked = False

    def matched(self):
        """Return True once every publisher and the setpoint subscription are matched."""
        return all(pub.get_subscription_count() > 0 for pub in self.pubs.values()) \
            and self.setpoint_sub.get_publisher_count() > 0

    def _on_joy(self, msg):
        arrival = time.perf_counter_ns()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp == self.expected_ns and self.arrival_ns is None:
            self.arrival_ns = arrival
            self.braked = int(round(msg.axes[4])) == self.brake_flag

    def publish_reference(self, t_ns):
        """Publish a hover reference at the state's position, valid at ``t_ns`` [ns]."""
        from quadrnn_ros.common.trajectory import Hover
        from quadrnn_ros.nodes import conversions
        reference = Hover(self.position, 0.0).sample(t_ns * 1e-9)
        self.pubs['reference'].publish(conversions.reference_to_msg(reference, t_ns * 1e-9))

    def tick(self, t_ns):
        """Publish the state stamped ``t_ns`` [ns], then the clock; return the start [ns]."""
        from builtin_interfaces.msg import Time
        from quadrnn_ros.nodes import conversions
        stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        self.expected_ns, self.arrival_ns, self.braked = t_ns, None, False
        position = self.types['position']()
        position.header.stamp = stamp
        position.point = conversions.array_to_point(self.position)
        velocity = self.types['velocity']()
        velocity.header.stamp = stamp
        attitude = self.types['attitude']()
        attitude.header.stamp = stamp
        attitude.quaternion = conversions.euler_to_quaternion(0.0, 0.0, 0.0)
        imu = self.types['imu']()
        imu.header.stamp = stamp
        imu.orientation = attitude.quaternion
        clock = self.types['clock'](clock=stamp)
        start = time.perf_counter_ns()
        for name, msg in (('position', position), ('velocity', velocity),
                          ('attitude', attitude), ('imu', imu), ('clock', clock)):
            self.pubs[name].publish(msg)
        return start


def _latency_run(driver, spin_once, samples, period_ns, node=None):
    """Drive ``samples`` timed ticks (after a warm-up); return the latency row's numbers.

    With ``node`` (a controller node in this process) the row also gets ``in_node``: the
    node's own ``last_state_to_setpoint_ns`` of each timed tick, from the callback of its
    newest state message to the return of the setpoint's publish() call.
    """
    t_ns = 100 * period_ns
    latencies, stale, lost, in_node = [], 0, 0, []
    for k in range(LATENCY_WARMUP + samples):
        t_ns += period_ns
        timed = k >= LATENCY_WARMUP and k % LATENCY_REFERENCE_EVERY != 0
        if k % LATENCY_REFERENCE_EVERY == 0:
            driver.publish_reference(t_ns)
        if node is not None:
            node.last_state_to_setpoint_ns = None
        start = driver.tick(t_ns)
        deadline = time.perf_counter() + LATENCY_TIMEOUT_S
        while driver.arrival_ns is None and time.perf_counter() < deadline:
            spin_once(0.05)
        if not timed:
            continue
        if driver.arrival_ns is None:
            lost += 1
        elif driver.braked:
            stale += 1
        else:
            latencies.append(driver.arrival_ns - start)
            if node is not None and node.last_state_to_setpoint_ns is not None:
                in_node.append(node.last_state_to_setpoint_ns)
    if not latencies:
        raise RuntimeError(f'no setpoint answered a fresh state ({lost} lost, {stale} stale)')
    stats = timing_stats(latencies)
    return {'median_ms': stats['median_us'] * 1e-3, 'p99_ms': stats['p99_us'] * 1e-3,
            'max_ms': stats['max_us'] * 1e-3, 'samples': stats['samples'], 'lost': lost,
            'stale': stale, **({'in_node': _ms_row(in_node, stale, lost)} if in_node else {})}


def _ms_row(samples_ns, stale, lost):
    stats = timing_stats(samples_ns)
    return {'median_ms': stats['median_us'] * 1e-3, 'p99_ms': stats['p99_us'] * 1e-3,
            'max_ms': stats['max_us'] * 1e-3, 'samples': stats['samples'], 'lost': lost,
            'stale': stale}


def _wait_matched(driver, spin_once, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not driver.matched():
        if time.monotonic() > deadline:
            raise RuntimeError(f'the controller node was not discovered within {timeout_s} s')
        spin_once(0.05)


def _controller_node(context, period_ns):
    from rclpy.parameter import Parameter
    from quadrnn_ros.nodes.controller_node import ControllerNode
    overrides = dict(LATENCY_CONTROLLER_PARAMETERS, state_timeout=period_ns * 1e-9)
    return ControllerNode(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in overrides.items()])


def _echo_node(context, period_ns):
    """Return a node with the controller's subscriptions that answers each /clock at once.

    It keeps the latest state messages and, on a /clock message, publishes a constant Joy
    stamped with that time: the same message pattern with no control law, i.e. the floor
    that rclpy and the DDS transport set for the latency figure.
    """
    import rclpy
    from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
    from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, Joy
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from quadrnn_ros.common import dji
    node = rclpy.create_node('bench_latency_echo', context=context,
                             start_parameter_services=False)
    latest = {}
    for msg_type, topic in ((PointStamped, dji.TOPIC_LOCAL_POSITION),
                            (Vector3Stamped, dji.TOPIC_VELOCITY),
                            (QuaternionStamped, dji.TOPIC_ATTITUDE), (Imu, dji.TOPIC_IMU),
                            (MultiDOFJointTrajectory, dji.TOPIC_REFERENCE)):
        node.create_subscription(msg_type, topic,
                                 lambda msg, topic=topic: latest.__setitem__(topic, msg),
                                 qos_profile_sensor_data)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(Joy, dji.TOPIC_SETPOINT, qos)

    def on_clock(msg):
        joy = Joy(axes=[0.0, 0.0, 0.0, 0.0, float(dji.DEFAULT_FLAG)])
        joy.header.stamp = msg.clock
        publisher.publish(joy)

    node.create_subscription(Clock, '/clock', on_clock, qos)
    return node


def _latency_one_process(samples, period_ns, make_node=_controller_node):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    context = Context()
    rclpy.init(context=context, args=[])
    nodes, executor = [], None
    try:
        nodes.append(make_node(context, period_ns))
        nodes.append(rclpy.create_node('bench_latency_driver', context=context,
                                       start_parameter_services=False))
        driver = LatencyDriver(nodes[-1])
        executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)

        def spin_once(timeout):
            executor.spin_once(timeout_sec=timeout)

        _wait_matched(driver, spin_once, 10.0)
        node = nodes[0] if hasattr(nodes[0], 'last_state_to_setpoint_ns') else None
        return _latency_run(driver, spin_once, samples, period_ns, node)
    finally:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        context.try_shutdown()


def _latency_two_processes(samples, period_ns):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    overrides = dict(LATENCY_CONTROLLER_PARAMETERS, state_timeout=period_ns * 1e-9)
    command = [sys.executable, '-m', 'quadrnn_ros', 'controller', '--ros-args']
    for name, value in overrides.items():
        command += ['-p', f'{name}:={str(value).lower() if isinstance(value, bool) else value}']
    controller = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True)
    context = Context()
    rclpy.init(context=context, args=[])
    node, executor = None, None
    try:
        node = rclpy.create_node('bench_latency_driver', context=context,
                                 start_parameter_services=False)
        driver = LatencyDriver(node)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def spin_once(timeout):
            if controller.poll() is not None:
                raise RuntimeError(f'the controller process exited ({controller.returncode}): '
                                   f'{controller.stderr.read()[-500:]}')
            executor.spin_once(timeout_sec=timeout)

        _wait_matched(driver, spin_once, 30.0)
        return _latency_run(driver, spin_once, samples, period_ns)
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
        stop_process(controller)
        controller.stderr.close()


def measure_latency(config, progress):
    """State-in to setpoint-out latency of the controller node, in one and in two processes.

    The node runs on simulated time (``use_sim_time``) with its default 50 Hz timer; a
    driver node publishes a tick's state messages and then the /clock message of that tick,
    so the timer fires right after the state is sent and the timer's phase (up to one control
    period of waiting in wall-clock operation) is not part of the figure. See
    :class:`LatencyDriver`.
    """
    missing = module_missing('quadrnn_ros.nodes.controller_node')
    if missing:
        return missing
    from quadrnn_ros.nodes import controller_node
    use_local_ros()
    rate = float(controller_node.PARAMETERS['control_rate'][0])
    period_ns = int(round(1e9 / rate))
    paths = (
        ('controller node, one process (one SingleThreadedExecutor)', _latency_one_process),
        ('controller node, two processes (controller in its own process)',
         _latency_two_processes),
        ('echo node instead of the controller, one process (transport floor)',
         lambda samples, period: _latency_one_process(samples, period, _echo_node)))
    rows = []
    for index, (label, function) in enumerate(paths):
        progress(f'compute: latency, {label}, {config.latency_samples} ticks')
        try:
            row = {'label': label, **function(config.latency_samples, period_ns)}
        except Exception as error:  # noqa: B902 - report it, measure the other paths
            row = {'label': label, **not_measured(f'failed: {type(error).__name__}: {error}')}
        in_node = row.pop('in_node', None)
        rows.append(row)
        if index == 0 and in_node is not None:
            # The target's definition: from a state message arriving to the setpoint being
            # published, timed inside the node; the target applies to it.
            in_node = {'label': IN_NODE_LABEL, **in_node}
            in_node['check'] = check(in_node['median_ms'],
                                     TARGETS['latency_median_ms_one_process'], '<=')
            rows.append(in_node)
    ratios = []
    by_label = {row['label']: row for row in rows}
    one, two, echo = (by_label.get(label) for label, _ in paths)
    if all(row is not None and report.measured(row) for row in (one, two, echo)):
        ratios = [{'label': 'controller one process / echo one process (median)',
                   'value': one['median_ms'] / echo['median_ms']},
                  {'label': 'controller two processes / one process (median)',
                   'value': two['median_ms'] / one['median_ms']}]
    settings = ', '.join(f'{k}={v}' for k, v in LATENCY_CONTROLLER_PARAMETERS.items())
    what = ('From the driver publishing the first state message of a tick (local_position, '
            'then velocity, attitude, imu, all stamped with the tick time, then the /clock '
            'message of that time) to the Joy of that tick (header stamp = tick time) arriving '
            'in the driver, both times from `time.perf_counter_ns` in the driver process. The '
            f'controller node (default parameters, rnn, {report.fmt(rate)} Hz timer) runs on '
            'simulated time, so its timer fires on the /clock message just after the state: '
            'the figure is transport + executor + one supervisor tick + transport back, without '
            'the wait for the timer, which in wall-clock operation adds up to one control '
            'period. Its state timeout is one period, so a tick that did not see the state '
            'of its own tick sends the brake setpoint and is counted as stale, not timed. '
            f'Parameters set: {settings}, state_timeout = one period; the first '
            f'{LATENCY_WARMUP} ticks and every {LATENCY_REFERENCE_EVERY}th '
            '(which also carries a reference message) are not timed.')
    what += (' The echo node has the same subscriptions and answers each /clock message with a '
             'constant Joy at once: the part of the figure that is rclpy and DDS, not the '
             'controller. The last row is the definition of the latency target, timed inside the '
             'node '
             'in the one-process run: from the callback of the newest state message of the '
             'tick to the return of the setpoint publish() (`ControllerNode.'
             'last_state_to_setpoint_ns`); the latency target applies to it. The rows above '
             'it also count the driver publishing five messages and the setpoint transport '
             'back: they are the stricter round trip.')
    return {'what': what, 'control_rate_hz': rate, 'warmup': LATENCY_WARMUP, 'rows': rows,
            'ratios': ratios}


def measure_sil(config, progress):
    """Real-time factor of the one-process sim-in-the-loop run (:mod:`quadrnn_ros.tools.sil`)."""
    missing = module_missing('quadrnn_ros.tools.sil')
    if missing:
        return missing
    sil = importlib.import_module('quadrnn_ros.tools.sil')
    if not hasattr(sil, 'run_sil'):
        return not_measured('quadrnn_ros.tools.sil has no run_sil()')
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


def _guarded(function, config, progress):
    try:
        return function(config, progress)
    except Exception as error:  # noqa: B902 - a failing part must not hide the others
        progress(f'  {function.__name__} failed: {type(error).__name__}: {error}')
        return not_measured(f'{function.__name__} failed: {type(error).__name__}: {error}')


def measure_compute(config, progress):
    """Run every compute benchmark; return their dicts by name."""
    # sil before latency: a sil run refuses to share its ROS domain with another graph, and
    # the latency benchmark's nodes (and its controller process) are on that domain.
    return {'tick': _guarded(measure_tick, config, progress),
            'physics_step': _guarded(measure_physics, config, progress),
            'offline_run': _guarded(measure_offline, config, progress),
            'sil': _guarded(measure_sil, config, progress),
            'latency': _guarded(measure_latency, config, progress)}


# --- control quality -----------------------------------------------------------------------------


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


# --- robustness ----------------------------------------------------------------------------------


def _cm(values):
    return [None if v is None or not math.isfinite(v) else 100.0 * v for v in values]


def measure_robustness(config, progress):
    """Summary of the Monte Carlo fault campaign (``quadrnn_ros.tools.campaign.run_campaign``).

    The campaign's own summary is kept as it is under ``summary``; the errors in it [m] are
    also given in centimetres for the report.
    """
    missing = module_missing('quadrnn_ros.tools.campaign')
    if missing:
        return missing
    campaign = importlib.import_module('quadrnn_ros.tools.campaign')
    if not hasattr(campaign, 'run_campaign'):
        return not_measured('quadrnn_ros.tools.campaign has no run_campaign()')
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
            'turn (see `quadrnn_ros/campaign.py`). Errors are measured on the ground truth '
            f'after the first {report.fmt(summary["transient_s"])} s (engagement transient); '
            '"from the start" includes it.')
    return {'what': what, 'summary': summary, 'derived': derived}


# --- figures -------------------------------------------------------------------------------------


def compact_png(path, colours=64):
    """Rewrite the PNG at ``path`` with a palette of ``colours`` (about 4x smaller)."""
    from PIL import Image
    with Image.open(path) as image:
        palette = image.convert('RGB').quantize(colors=colours, method=Image.Quantize.MEDIANCUT)
    palette.save(path, optimize=True)


def draw_figures(kept, figures_dir, report_dir, progress):
    """Draw the paper's figures from the quality runs with :mod:`quadrnn_ros.tools.plotting`.

    Each file is listed with its ``path`` (as written) and its ``link`` (relative to
    ``report_dir``, the folder of the report).
    """
    missing = module_missing('quadrnn_ros.tools.plotting')
    if missing:
        return missing
    import matplotlib
    matplotlib.use('Agg')
    from quadrnn_ros.tools import plotting
    files = []
    for name, results in kept.items():
        if not results:
            continue
        progress(f'figures: {name}')
        for path in plotting.scenario_figures(name, results, figures_dir):
            compact_png(path)
            stem = os.path.splitext(os.path.basename(path))[0]
            files.append({'path': path, 'link': os.path.relpath(path, report_dir),
                          'title': stem.replace('_', ' ')})
    return {'what': ('Drawn by `quadrnn_ros.tools.plotting.scenario_figures` from the runs of the '
                     'control-quality section: the regulation study, and the lemniscate at the '
                     'wind closest to that of the paper; saved as palette PNGs of 64 colours.'),
            'files': files}


# --- realistic-plant headline (section VI) and robustness matrix ---------------------------------


def _headline_flight(sil, kind, config, seed, settle):
    flight = sil.fly(None, config.headline_duration, seed, controller=kind)
    error = np.abs(flight.position - flight.ref_position)
    after = flight.time >= settle
    if not after.any():
        after = np.ones(len(flight.time), dtype=bool)
    u1 = flight.inputs[:, 0]
    metrics = flight.metrics
    return {'seed': int(seed),
            'max_error_cm': [100.0 * v for v in error.max(axis=0)],
            'max_error_after_start_cm': [100.0 * v for v in error[after].max(axis=0)],
            'rms_error_cm': [100.0 * v for v in metrics['rms_error_m']],
            'u1_rms_n': float(metrics['u_rms'][0]),
            'u1_std_n': float(np.std(u1)),
            'diverged': bool(metrics['diverged']),
            'weights_max_abs': float(metrics['weights_max_abs']),
            'failsafe_activations': int(metrics['failsafe_activations']),
            'real_time_factor': float(metrics['real_time_factor'])}


def _u1_claim(rnn, classical, where):
    """Check the paper's claim that the RNN law needs less u1 than the classical (fig. 10)."""
    rms = ratio(rnn['u1_rms_n'], classical['u1_rms_n'])
    std = ratio(rnn['u1_std_n'], classical['u1_std_n'])
    return {'where': where, 'rnn_u1_rms_n': rnn['u1_rms_n'],
            'classical_u1_rms_n': classical['u1_rms_n'], 'u1_rms_ratio': rms,
            'rnn_u1_std_n': rnn['u1_std_n'], 'classical_u1_std_n': classical['u1_std_n'],
            'u1_std_ratio': std,
            'reproduced': bool(rms is not None and std is not None and rms < 1.0 and std < 1.0)}


def measure_headline(config, progress):
    """Fly the section VI lemniscate on the realistic plant in the SIL over several seeds.

    Per controller: each seed's max error [cm] over the whole flight and after
    ``headline_settle_s``, RMS error, RMS and standard deviation of the applied u1 [N]; the
    max over the seeds per axis (the headline) and the mean u1 figures. The paper's "less u1
    effort" claim is checked on these flights and on the regulation study of the offline
    simulator (the paper's section V setting, its fig. 10).
    """
    missing = module_missing('quadrnn_ros.tools.sil')
    if missing:
        return missing
    sil = importlib.import_module('quadrnn_ros.tools.sil')
    controllers = {}
    for kind in config.headline_controllers:
        runs = []
        for seed in config.headline_seeds:
            progress(f'headline: SIL lemniscate, realistic plant, {kind}, seed {seed}')
            runs.append(_headline_flight(sil, kind, config, seed, config.headline_settle_s))
        controllers[kind] = {
            'runs': runs,
            'max_error_cm': [max(r['max_error_cm'][i] for r in runs) for i in range(3)],
            'max_error_after_start_cm': [max(r['max_error_after_start_cm'][i] for r in runs)
                                         for i in range(3)],
            'rms_error_cm': [float(np.mean([r['rms_error_cm'][i] for r in runs]))
                             for i in range(3)],
            'u1_rms_n': float(np.mean([r['u1_rms_n'] for r in runs])),
            'u1_std_n': float(np.mean([r['u1_std_n'] for r in runs])),
            'diverged_runs': sum(r['diverged'] for r in runs)}
    target_cm = 10.0
    claims = []
    if 'rnn' in controllers and 'classical' in controllers:
        claims.append(_u1_claim(controllers['rnn'], controllers['classical'],
                                'SIL lemniscate, realistic plant (mean over the seeds)'))
    claims.append(_regulation_u1_claim(config, progress))
    rnn = controllers.get('rnn')
    check_target = None
    if rnn is not None:
        worst = max(rnn['max_error_cm'])
        check_target = {'target': target_cm, 'op': '<=', 'value': worst,
                        'pass': bool(worst <= target_cm),
                        'worst_after_start': max(rnn['max_error_after_start_cm'])}
    plant = getattr(sil, 'PLANTS', {}).get(getattr(sil, 'DEFAULT_PLANT', None))
    what = ('`quadrnn_ros.tools.sil.fly(None, duration, seed, controller=kind)`: the sim, '
            'trajectory and controller nodes in one process, lockstep, the package config '
            f"files with the realistic plant (`config/{plant}`: DJI's lagging attitude loop, "
            'motor lag, drag, 30 ms telemetry latency, position, velocity and attitude noise, a '
            '10 % weak thrust map), the controller of `config/controller.yaml` (the design the '
            'robustness matrix validates) with its model 20 % light, the 20 s lemniscate '
            '(2 m, start at 2 s, 5 s ramp) in 2.85 m/s of wind towards the south-west with '
            f'light turbulence. Each seed draws other sensor noise, gusts and initial RNN '
            f'weights; the headline is the maximum over the seeds per axis, over the whole '
            f'flight and from {fmt_s(config.headline_settle_s)} s on. Target (ours): '
            f'max error <= {fmt_s(target_cm)} cm per axis over the whole flight.')
    return {'what': what, 'duration_s': config.headline_duration,
            'seeds': list(config.headline_seeds), 'settle_s': config.headline_settle_s,
            'target_max_error_cm': target_cm, 'controllers': controllers,
            'check': check_target, 'u1_claims': claims}


def fmt_s(value):
    """Format a number for prose as the report formats table numbers."""
    return report.fmt(value)


def _regulation_u1_claim(config, progress):
    """Check the u1 claim on the offline regulation study (section V, the paper's fig. 10)."""
    from quadrnn_ros.tools import scenarios
    reg = replace(scenarios.REGULATION, duration=config.regulation_duration)
    runs = {}
    for kind in ('rnn', 'classical'):
        progress(f'headline: u1 effort, regulation, {kind}')
        _, result = scenarios.run(reg, kind, reg.duration, config.seed)
        u1 = result.inputs[:, 0]
        runs[kind] = {'u1_rms_n': float(np.sqrt(np.mean(u1 ** 2))), 'u1_std_n': float(np.std(u1))}
    return _u1_claim(runs['rnn'], runs['classical'],
                     f'offline regulation study (section V), {fmt_s(reg.duration)} s')


#: Where the committed robustness matrix lives (relative to the package's repository).
MATRIX_JSON = os.path.join('docs', 'robustness_matrix.json')


def _matrix_is_current(result, robustness):
    """Return True when a matrix result holds today's cells and controllers."""
    cells = result.get('cells', [])
    today = robustness.grid_a() + robustness.grid_b()
    return ([c.get('settings') for c in cells] == today
            and all(set(c.get('controllers', {})) == set(robustness.CONTROLLERS)
                    for c in cells))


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
    acceptance = result.get('summary', {}).get('acceptance', {})
    return {'rows': rows, 'labels': labels, 'winds': winds, 'max_error_cm': grid,
            'acceptance_passed': acceptance.get('passed')}


def measure_matrix(config, progress):
    """Summarise the robustness matrix: reuse the committed JSON if current, else fly it."""
    robustness = importlib.import_module('quadrnn_ros.tools.robustness')
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.path.join(root, MATRIX_JSON)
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
            source = (f'reused: `{MATRIX_JSON}` (its 84 cells and {len(robustness.CONTROLLERS)} '
                      "controllers are today's; `python -m quadrnn_ros robustness --jobs 2 "
                      f'--json {MATRIX_JSON}` regenerates it, or bench with matrix_reuse off)')
    if result is None:
        progress('matrix: flying the full matrix (84 cells x every controller)')
        result = robustness.execute(robustness.grid_a() + robustness.grid_b(),
                                    jobs=os.cpu_count() or 1, seed=config.seed)
        source = 'flown here: the full matrix (`robustness.execute`, grid A and grid B)'
    summary = matrix_summary(result)
    what = ('The robustness matrix (`quadrnn_ros.tools.robustness`, docs/robustness.md): each '
            'controller of `robustness.CONTROLLERS` over a family of realistic plants '
            '(attitude-loop bandwidth, command delay, motor lag, rotor drag; grid A) and '
            'trajectories (grid B), each in 0, 2.85 and 5 m/s of wind; max error per cell = '
            'the largest axis of the max error after the 5 s start. Source: ' + source + '.')
    return {'what': what, 'source': source, 'matrix_wall_s': result.get('wall_s'), **summary}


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


# --- the whole run -------------------------------------------------------------------------------


def merge_sections(data, previous, sections):
    """Return ``data`` with the sections not in ``sections`` taken from ``previous``.

    For re-measuring some sections into an existing report: the kept sections are marked in
    ``data['merged']`` with the commit and date of the run that measured them.
    """
    kept = [name for name in SECTIONS if name not in sections and name != 'machine'
            and name in previous]
    merged = dict(data)
    for name in kept:
        merged[name] = previous[name]
    machine = previous.get('machine', {})
    merged['merged'] = {'sections': kept, 'commit': machine.get('commit'),
                        'date': machine.get('date')}
    return merged


def run_bench(config, out, figures_dir, json_path, sections=SECTIONS, progress=None,
              merge=False):
    """Measure the chosen sections, write the JSON and the report; return the dict.

    Args:
        config: a :class:`BenchConfig` (:data:`FULL` or :data:`QUICK`).
        out: path of the Markdown report. figures_dir: folder of the PNGs.
        json_path: path of the measurement JSON.
        sections: names from :data:`SECTIONS`; the others are reported as not selected.
        progress: callable(str) for progress lines (default: none).
        merge: keep the other sections from the existing ``json_path`` instead (see
            :func:`merge_sections`).
    """
    progress = progress if progress is not None else (lambda message: None)
    started = time.perf_counter()
    skipped = not_measured('section not selected (--sections)')
    data = {'command': 'python -m quadrnn_ros bench' + (' --quick' if config.quick else ''),
            'json_name': os.path.relpath(json_path, os.path.dirname(os.path.abspath(out))),
            'config': asdict(config), 'targets': dict(TARGETS),
            'paper_quoted': report.PAPER_HARDWARE}
    progress('machine')
    data['machine'] = measure_machine((out, json_path, figures_dir))
    data['headline'] = (_guarded(measure_headline, config, progress)
                        if 'headline' in sections else skipped)
    data['matrix'] = _guarded(measure_matrix, config, progress) if 'matrix' in sections \
        else skipped
    if report.measured(data['matrix']):
        data['matrix']['figures'] = draw_matrix_figures(
            data['matrix'], figures_dir, os.path.dirname(os.path.abspath(out)), progress)
    data['compute'] = measure_compute(config, progress) if 'compute' in sections else skipped
    kept = {}
    if 'quality' in sections:
        data['quality'], kept = measure_quality(config, progress)
    else:
        data['quality'] = skipped
    data['robustness'] = (_guarded(measure_robustness, config, progress)
                          if 'robustness' in sections else skipped)
    if 'figures' not in sections:
        data['figures'] = skipped
    elif not kept:
        data['figures'] = not_measured('no quality runs to draw (quality section not run)')
    else:
        data['figures'] = draw_figures(kept, figures_dir, os.path.dirname(os.path.abspath(out)),
                                       progress)
    # The bridge latency needs the test rosbridge server: `make bench` adds it afterwards.
    data['bridge'] = not_measured('measured by `make bench` (test/bench_bridge.py), not here')
    data['machine']['load_average_1min_at_end'] = os.getloadavg()[0]
    data['wall_s'] = time.perf_counter() - started
    data = json_safe(data)
    if merge and os.path.isfile(json_path):
        with open(json_path, encoding='utf-8') as stream:
            data = merge_sections(data, json.load(stream), sections)
    os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
    with open(json_path, 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=1, allow_nan=False)
        stream.write('\n')
    report.write_report(data, out)
    return data


def _summary_lines(data):
    """Short console summary of the headline figures."""
    lines = []
    headline = data.get('headline', {})
    for kind, item in headline.get('controllers', {}).items() if report.measured(headline) \
            else ():
        lines.append('headline (SIL, realistic plant, max over {} seeds), {}: max error [cm] {}, '
                     'after the start {}'.format(
                         len(headline['seeds']), kind,
                         ' / '.join(report.fmt(v) for v in item['max_error_cm']),
                         ' / '.join(report.fmt(v) for v in item['max_error_after_start_cm'])))
    for claim in headline.get('u1_claims', []) if report.measured(headline) else ():
        lines.append('less u1 effort ({}): {} (RMS ratio {}, std ratio {})'.format(
            claim['where'], 'reproduced' if claim['reproduced'] else 'not reproduced',
            report.fmt(claim['u1_rms_ratio']), report.fmt(claim['u1_std_ratio'])))
    compute = data.get('compute', {})
    tick = compute.get('tick', {}) if report.measured(compute) else {}
    for row in tick.get('rows', []) if report.measured(tick) else []:
        if 'median_us' in row:
            verdict = ''
            if 'check' in row:
                verdict = '  (target <= {}: {})'.format(
                    report.fmt(row['check']['target']),
                    'PASS' if row['check']['pass'] else 'MISS')
            lines.append('tick {} {}: median {} us, p99 {} us{}'.format(
                row['controller'], row['neurons'] or '', report.fmt(row['median_us']),
                report.fmt(row['p99_us']), verdict))
    for name in ('offline_run', 'sil'):
        part = compute.get(name, {}) if report.measured(compute) else {}
        if report.measured(part) and part:
            lines.append('{}: {} s simulated in {} s wall, real-time factor {} ({})'.format(
                name, report.fmt(part['duration_s']),
                report.fmt(part.get('wall_s_median', part.get('wall_s'))),
                report.fmt(part['real_time_factor']),
                'PASS' if part['check']['pass'] else 'MISS'))
        elif part:
            lines.append(f'{name}: {report.not_measured_text(part)}')
    latency = compute.get('latency', {}) if report.measured(compute) else {}
    if report.measured(latency) and latency:
        for row in latency['rows']:
            if report.measured(row):
                lines.append('latency {}: median {} ms, p99 {} ms'.format(
                    row['label'], report.fmt(row['median_ms']), report.fmt(row['p99_ms'])))
    elif latency:
        lines.append(f'latency: {report.not_measured_text(latency)}')
    quality = data.get('quality', {})
    for study in quality.get('studies', []) if report.measured(quality) else []:
        for kind, values in study['controllers'].items():
            if report.measured(values):
                lines.append('{}, {}: max error [cm] {}'.format(
                    study['label'], kind,
                    ' / '.join(report.fmt(v) for v in values['max_error_cm'])))
    for name in ('robustness', 'figures'):
        if not report.measured(data.get(name)):
            lines.append(f'{name}: {report.not_measured_text(data.get(name))}')
    return lines


def main(argv=None):
    """Run the benchmarks and rewrite the report; return the exit status (0)."""
    parser = argparse.ArgumentParser(prog='quadrnn_ros bench', description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help='short configuration (few ticks, short flights, two winds)')
    parser.add_argument('--out', default=os.path.join('docs', 'results.md'),
                        help='Markdown report to write (default docs/results.md)')
    parser.add_argument('--figures', default=os.path.join('docs', 'figures'),
                        help='folder for the PNG figures (default docs/figures)')
    parser.add_argument('--json', default=os.path.join('docs', 'results.json'),
                        help='measurement JSON to write (default docs/results.json)')
    parser.add_argument('--sections', default=','.join(SECTIONS),
                        help='comma-separated subset of ' + ', '.join(SECTIONS))
    parser.add_argument('--rerun-matrix', action='store_true',
                        help='fly the robustness matrix (about 7 minutes on 2 cores) instead of '
                             'reusing a current docs/robustness_matrix.json')
    parser.add_argument('--merge', action='store_true',
                        help='keep the sections not selected from the existing --json file '
                             '(the report says which, and from which commit)')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    sections = tuple(s.strip() for s in args.sections.split(',') if s.strip())
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f'unknown section(s) {unknown}; choose from {", ".join(SECTIONS)}')
    config = QUICK if args.quick else FULL
    if args.rerun_matrix:
        config = replace(config, matrix_reuse=False)
    started = time.perf_counter()

    def progress(message):
        print(f'[bench {time.perf_counter() - started:7.1f} s] {message}', flush=True)

    data = run_bench(config, args.out, args.figures, args.json, sections, progress,
                     merge=args.merge)
    print()
    for line in _summary_lines(data):
        print(line)
    print(f'\nwrote {args.out}, {args.json} and {args.figures}/ in '
          f'{report.fmt(data["wall_s"])} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
