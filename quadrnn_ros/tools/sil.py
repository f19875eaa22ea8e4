"""Sim in the loop: the sim, trajectory and controller nodes in one process, lockstep.

``python -m quadrnn_ros sil [--duration S] [--json FILE] [--plot DIR] [--record FILE.mcap]
[--params-file FILE] [--controller rnn|classical] [--seed N] [--bring-up] [--profile N]``

The three nodes run on one single-threaded executor
(:class:`~quadrnn_ros.tools.sil_lockstep.LockstepExecutor`) with the package's config files
(``--plant`` as the sim's ``plant``, then ``--params-file``), the sim in lockstep and the
others on sim time. ``--bring-up`` starts on the ground and flies the M100 bring-up through the
sim's services, then ``/trajectory/start``, the flight and the landing. A passive recorder keeps
the ground truth, inputs, reference, setpoints and weights; the metrics are those of
``evaluate`` plus the wall time and real-time factor. :func:`run_sil` is the same flight as a
function of its case, in its own rclpy context. The defaults, the bring-up and the outputs:
docs/interfaces.md, 'Sim in the loop'.
"""

import argparse
import json
import math
import os
import signal
import sys
import time

from quadrnn_ros.nodes import use_local_ros
from quadrnn_ros.tools.plotting import plot_sil_flight as plot_flight
from quadrnn_ros.tools.sil_bringup import BringUp
from quadrnn_ros.tools.sil_config import (DEFAULT_PLANT, NODE_NAMES, package_params_files,
                                          PLANTS, run_overrides)
from quadrnn_ros.tools.sil_executor import (check_alone, destroy, detach_event_handlers, turn,
                                            wait_for_graph)
from quadrnn_ros.tools.sil_record import BagRecorder, Recorder, WeightSampler

DEFAULT_DURATION = 30.0
#: Wall seconds allowed per simulated second before a run is declared stuck.
WALL_LIMIT_PER_SIM_S = 5.0
#: Check every this many physics ticks (1 s) that no other graph joined the domain.
ALONE_CHECK_TICKS = 1000
#: Stop early once the position error exceeds this [m] (a diverged run).
STOP_ERROR_M = 10.0
#: Bring-up: simulated seconds allowed for take-off plus engagement, and for the landing.
BRING_UP_LIMIT_S = 20.0
_NANO = 1_000_000_000


def fly(config=None, duration=DEFAULT_DURATION, seed=0, controller=None, params_file=None,
        record=None, progress=None, domain_id=None, hook=None, bring_up=False,
        plant=DEFAULT_PLANT):
    """Fly one SIL run and return its :class:`~.sil_record.Flight` (metrics in ``metrics``).

    Args:
        config: per-node parameter values (see :func:`.sil_config.run_overrides`).
        duration: simulated time [s] to fly (with ``bring_up``: of the flight phase).
        bring_up: start on the ground and fly the bring-up through the services (see the
            module docstring); False: start in the air (the configuration's start).
        seed: run seed (see :func:`.sil_config.run_overrides`).
        controller: 'rnn' | 'classical' | None (the configuration's).
        params_file: optional ROS parameter YAML applied over the package's config files.
        record: optional path of a rosbag2 MCAP file to write with every topic.
        progress: optional callable(sim_time [s], duration [s], wall [s]) called ~20 times.
        domain_id: ROS domain of this run's private context (None: ``ROS_DOMAIN_ID``). Runs in
            parallel processes need distinct domains.
        hook: optional callable(nodes) called once per executor turn with the dict of the
            run's nodes ('sim', 'trajectory', 'controller', 'recorder'): for tests that act
            on the flight through the real interfaces (services, parameters) while it runs.
        plant: a :data:`.sil_config.PLANTS` name, the sim's ``plant`` parameter: 'realistic'
            (the default) or 'ideal'; ``params_file`` and ``config`` apply over either.

    Raises:
        ValueError: for an invalid configuration (the node's reason).
        RuntimeError: if the flight does not progress (discovery or a stuck lockstep).
    """
    duration = float(duration)
    if not math.isfinite(duration) or duration <= 0.0:
        raise ValueError(f'duration must be a positive number of seconds, got {duration}')
    if params_file is not None and not os.path.isfile(params_file):
        raise ValueError(f'params file not found: {params_file}')
    overrides = _flight_overrides(config, seed, controller, bring_up, plant)
    files_of = {name: package_params_files(name) for name in NODE_NAMES}
    use_local_ros()
    run = _SilRun(domain_id)
    try:
        run.create_nodes(overrides, files_of, params_file)
        run.connect(duration if bring_up else None, record)
        diverged_early = run.fly_until_done(duration, progress, hook)
        return run.flight(duration, seed, diverged_early, progress)
    finally:
        run.close()


def _flight_overrides(config, seed, controller, bring_up, plant):
    """Return the run's per-node overrides; with ``bring_up``, the start on the ground.

    On the ground: below the configured start, and the trajectory waits for its start service.
    """
    overrides = run_overrides(config, seed, controller, plant)
    if bring_up:
        overrides['sim']['start_in_air'] = False
        position = list(overrides['sim'].get('initial_position', [0.0, 0.0, 0.0]))
        overrides['sim']['initial_position'] = [float(position[0]), float(position[1]), 0.0]
        overrides['trajectory']['wait_for_start'] = True   # the path flies on /trajectory/start
    return overrides


class _SilRun:
    """One SIL flight's context, nodes and executor, from creation to clean-up (:func:`fly`)."""

    def __init__(self, domain_id):
        """Create the run's private rclpy context on ``domain_id`` (None: ROS_DOMAIN_ID)."""
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions
        self.context = Context()
        # No rclpy signal handlers: they would shut the context down under the loop below,
        # which would then fly on without a controller; Ctrl-C raises KeyboardInterrupt here.
        rclpy.init(context=self.context, args=[], domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.nodes, self.detached = {}, {}   # by name; each node's detached event handlers
        self.executor = self.recorder = self.bring = self.bag = None
        self.weights = WeightSampler()
        self.started = None                 # wall time [s] the flight loop started

    def create_nodes(self, overrides, files_of, params_file):
        """Create the sim, trajectory and controller nodes on their files and overrides.

        Raises ValueError when a node refuses its parameters.
        """
        from rclpy.parameter import Parameter
        from quadrnn_ros.nodes.controller_node import ControllerNode
        from quadrnn_ros.nodes.sim_node import SimNode
        from quadrnn_ros.nodes.trajectory_node import TrajectoryNode
        classes = {'sim': SimNode, 'trajectory': TrajectoryNode, 'controller': ControllerNode}
        for name in NODE_NAMES:
            files = files_of[name] + ([params_file] if params_file else [])
            cli_args = ['--ros-args'] + [arg for path in files
                                         for arg in ('--params-file', path)]
            parameters = [Parameter(key, value=value) for key, value in overrides[name].items()]
            try:
                self.nodes[name] = classes[name](context=self.context, cli_args=cli_args,
                                                 parameter_overrides=parameters)
            except Exception as error:  # noqa: BLE001 - report any refusal as a config error
                raise ValueError(f'{name} node refused its parameters: {error}') from error

    def connect(self, bring_up_duration, record):
        """Add the recorder, spin every node in lockstep, wait for the graph; start the sim.

        ``bring_up_duration``: the flight phase [s] of a bring-up (None: start in the air).
        ``record``: the MCAP file to write every topic to (None: no bag).
        """
        import rclpy
        from quadrnn_ros.tools.sil_lockstep import LockstepExecutor
        nodes = self.nodes
        recorder_node = rclpy.create_node('sil_recorder', context=self.context,
                                          start_parameter_services=False)
        nodes['recorder'] = recorder_node
        self.recorder = Recorder(recorder_node)
        if bring_up_duration is not None:
            self.bring = BringUp(recorder_node, bring_up_duration)
        sim = nodes['sim']
        for name, node in nodes.items():
            self.detached[name] = detach_event_handlers(node)
        self.executor = LockstepExecutor(context=self.context)
        for name in NODE_NAMES + ('recorder',):
            self.executor.add_node(nodes[name])
        wait_for_graph(self.executor, sim, nodes)
        self._wait_for_bring_up_services()
        if record is not None:
            self.bag = BagRecorder(recorder_node, record, lambda: sim.now_ns)
            self.bag.subscribe_all()
            for _ in range(20):
                turn(self.executor)
        sim.start()

    def _wait_for_bring_up_services(self):
        """Turn until the sim's bring-up services answer (10 s wall; none without bring-up)."""
        deadline = time.monotonic() + 10.0
        while self.bring is not None and not self.bring.ready():
            if time.monotonic() > deadline:
                raise RuntimeError('SIL: the sim offers no bring-up services')
            turn(self.executor)

    def fly_until_done(self, duration, progress, hook):
        """Turn the executor until the flight (or the bring-up) is over; return diverged early.

        Raises RuntimeError for a stuck bring-up or lockstep.
        """
        sim = self.nodes['sim']
        autopilot, controller, recorder = sim.autopilot, self.nodes['controller'], self.recorder
        sample_weights, bring = self.weights.sample, self.bring
        lockstep_turn = self.executor.turn  # a LockstepExecutor: what turn() calls
        end_tick = int(round(duration / autopilot.dt))
        total = duration + (2.0 * BRING_UP_LIMIT_S if bring is not None else 0.0)
        wall_limit = WALL_LIMIT_PER_SIM_S * total + 30.0
        self.started = time.monotonic()
        next_report = 0.0
        checked_tick = None
        while (bring.phase != 'done') if bring is not None else autopilot.tick < end_tick:
            if hook is not None:
                hook(self.nodes)
            sample_weights(controller, sim)
            if bring is not None:
                self._poll_bring_up(duration, autopilot.time)
            if not lockstep_turn(0.0) and sim.waiting:
                # Every node is in this executor and delivery is synchronous: an idle executor
                # means the controller decided not to answer (disabled, waiting for in-air
                # status, ...). Advance at once instead of after the wall-clock timeout.
                sim.advance_unanswered()
            now = time.monotonic()
            if progress is not None and autopilot.time >= next_report:
                progress(autopilot.time, duration, now - self.started)
                next_report += duration / 20.0
            if recorder.max_error > STOP_ERROR_M:
                return True
            if autopilot.tick % ALONE_CHECK_TICKS == 0 and autopilot.tick != checked_tick:
                checked_tick = autopilot.tick  # once per tick, not on every turn at it
                check_alone(sim)
            if now - self.started > wall_limit:
                raise RuntimeError(f'SIL stuck: {autopilot.time:.2f} s of {duration} s '
                                   f'simulated after {now - self.started:.1f} s wall')
        return False

    def _poll_bring_up(self, duration, now_s):
        """Advance the bring-up at ``now_s`` [s]; raise RuntimeError if a phase takes too long."""
        bring, nodes = self.bring, self.nodes
        bring.poll(now_s, nodes['sim'], nodes['controller'], nodes['trajectory'])
        times = bring.times
        limit = times.get('flight_end_s', times.get('takeoff_call_s', 0.0) + duration) \
            + BRING_UP_LIMIT_S
        if now_s > limit:
            raise RuntimeError(f'SIL bring-up stuck in phase {bring.phase} at '
                               f'{now_s:.2f} s (flight statuses {bring.statuses})')

    def flight(self, duration, seed, diverged_early, progress):
        """Return the recorded :class:`~.sil_record.Flight` of the flight phase with its metrics.

        Raises RuntimeError when nothing was recorded.
        """
        sim = self.nodes['sim']
        since_ns, end_ns = self._flight_phase_ns(duration)
        for _ in range(50):  # until the reference of the last instant reaches the recorder
            if end_ns in self.recorder.reference or diverged_early:
                break
            turn(self.executor)
        wall = time.monotonic() - self.started
        if progress is not None:
            progress(min(sim.autopilot.time, duration), duration, wall)
        flight = self.recorder.flight(until_ns=end_ns, since_ns=since_ns)
        self.weights.attach(flight, end_ns / _NANO,
                            None if since_ns is None else since_ns / _NANO)
        if len(flight.time) < 2:
            raise RuntimeError('SIL recorded no paired ground truth and reference')
        flight.metrics = self._metrics(flight, duration, seed, diverged_early, wall)
        if self.bag is not None:
            flight.metrics['bag_messages'] = self.bag.messages
            self.bag.close()
            self.bag = None
        return flight

    def _flight_phase_ns(self, duration):
        """Return (start or None, end) [ns] of the flight phase the metrics cover."""
        if self.bring is None:
            sim = self.nodes['sim']
            return None, int(round(duration / sim.autopilot.dt)) * sim.tick_ns
        return (int(round(self.bring.times['flight_start_s'] * _NANO)),
                int(round(self.bring.times['flight_end_s'] * _NANO)))

    def _metrics(self, flight, duration, seed, diverged_early, wall):
        """Return the flight's metrics dict (see :func:`run_sil`)."""
        from quadrnn_ros.tools.metrics import tracking_metrics
        sim = self.nodes['sim']
        bring = self.bring
        metrics = tracking_metrics(flight.time, flight.position, flight.ref_position,
                                   flight.euler[:, 2], flight.ref_yaw, flight.inputs,
                                   self.recorder.weights_max_abs)
        stats = sim.autopilot.stats
        simulated_s = sim.autopilot.time
        if bring is None:
            simulated_s = min(simulated_s, duration)
        result = {
            'scenario': 'sil_' + str(self.nodes['trajectory'].values['shape']),
            'controller': self.nodes['controller'].values['controller'],
            'duration_s': float(flight.time[-1] - (flight.time[0] if bring is not None else 0.0)),
            **metrics,
            'diverged': bool(metrics['diverged'] or diverged_early),
            'wall_s': wall,
            'real_time_factor': simulated_s / wall if wall > 0.0 else math.inf,
            'seed': int(seed),
            'failsafe_activations': int(stats['controller_brakes']),
            'nonfinite_setpoints': int(stats['rejected_by_reason']['nonfinite']),
            'setpoints_received': int(stats['received']),
            'setpoints_rejected': int(stats['rejected']),
            'autopilot_timeout_brakes': int(stats['timeout_brakes']),
            'lockstep_timeouts': int(sim.lockstep_timeouts),
            'unanswered_chunks': int(sim.unanswered_chunks),
        }
        if bring is not None:
            result['bring_up'] = {**bring.times, 'flight_statuses': bring.statuses,
                                  'setpoints_ignored': int(sim.ignored_setpoints)}
        return result

    def close(self):
        """Discard an unfinished bag, stop the executor, destroy the nodes, end the context."""
        if self.bag is not None:
            self.bag.close(keep=False)
        if self.executor is not None:
            self.executor.shutdown()
        for name, node in self.nodes.items():
            destroy(node, self.detached.get(name, ()))
        self.context.try_shutdown()


def run_sil(config=None, duration=DEFAULT_DURATION, seed=0, domain_id=None,
            plant=DEFAULT_PLANT):
    """Fly one SIL case and return its metrics dict (a pure function of config and seed).

    Args:
        config: ``{'sim': {...}, 'trajectory': {...}, 'controller': {...}}`` parameter values
            over the package config files (see :func:`.sil_config.run_overrides`); None for
            the defaults.
        duration: simulated seconds [s].
        seed: the run's seed.
        domain_id: ROS domain of the run (None: ``ROS_DOMAIN_ID``); parallel runs (campaign
            workers) need distinct ones, else they feed each other messages (the run then
            raises RuntimeError).
        plant: 'realistic' (the default) or 'ideal' (see :func:`fly`).

    Returns:
        dict with ``scenario``, ``controller``, ``duration_s``, ``rms_error_m`` [x, y, z],
        ``max_error_m``, ``steady_rms_error_m`` (m, ENU), ``yaw_rms_error_rad``, ``u_rms``
        [u1 N, u2..u4 N m], ``weights_max_abs``, ``diverged``, ``wall_s``,
        ``real_time_factor``, ``seed``, ``failsafe_activations`` (brake setpoints the
        controller began to send), ``nonfinite_setpoints`` (setpoints with a NaN/inf axis the
        sim refused), ``setpoints_received``, ``setpoints_rejected``,
        ``autopilot_timeout_brakes``, ``lockstep_timeouts`` (waits that ran into the wall-clock
        timeout), ``unanswered_chunks`` (chunks the controller chose not to answer, advanced
        at once). The tracking figures do not depend on the machine; ``wall_s`` and
        ``real_time_factor`` do.
    """
    return fly(config, duration, seed, domain_id=domain_id, plant=plant).metrics


# -- command line --------------------------------------------------------------------------------
#: Maximum tracking error of the paper's hardware run (section VI, DJI M100 outdoors, 2.85 m/s
#: wind), quoted from the paper [cm] for comparison; never a measurement of this package.
PAPER_HARDWARE_MAX_ERROR_CM = (18.32, 23.22, 17.14)


def _summary(metrics):
    lines = [f"SIL {metrics['scenario']} with controller {metrics['controller']}, "
             f"{metrics['duration_s']:.1f} s simulated",
             '',
             '  axis   RMS [cm]   max [cm]   steady RMS [cm]   paper hardware max [cm]',
             '  ----   --------   --------   ---------------   -----------------------']
    for i, axis in enumerate('xyz'):
        lines.append(f"  {axis:<4}   {100.0 * metrics['rms_error_m'][i]:8.2f}   "
                     f"{100.0 * metrics['max_error_m'][i]:8.2f}   "
                     f"{100.0 * metrics['steady_rms_error_m'][i]:15.2f}   "
                     f'{PAPER_HARDWARE_MAX_ERROR_CM[i]:23.2f}')
    lines.append("  (ours: simulated M100 in the loop; the paper's: its real M100 outdoors)")
    lines.append('')
    lines.append('  RMS effort u1..u4 [N, N m]: '
                 + ', '.join(f'{v:.3g}' for v in metrics['u_rms']))
    lines.append(f"  diverged: {metrics['diverged']}, weights max |w| "
                 f"{metrics['weights_max_abs']:.3g}, failsafe activations "
                 f"{metrics['failsafe_activations']}, lockstep timeouts "
                 f"{metrics['lockstep_timeouts']}")
    lines.append(f"  wall {metrics['wall_s']:.2f} s, real-time factor "
                 f"{metrics['real_time_factor']:.2f}")
    return '\n'.join(lines)


_INTERRUPTED = []  # holds the signal number once SIGINT or SIGTERM arrived


def _interrupt(signum, frame):
    """SIGINT/SIGTERM handler: note the signal; the flight stops at its next loop turn.

    Raising KeyboardInterrupt from the handler would interrupt whatever runs at that instant,
    e.g. an rclpy Task half-way through its constructor, whose finaliser then prints a
    traceback; :func:`_stop_if_interrupted` raises it between two turns of the loop instead.
    """
    del frame
    _INTERRUPTED.append(signum)


def _stop_if_interrupted(nodes):
    """Flight-loop hook: raise KeyboardInterrupt (clean-up, status 130) once a signal came."""
    del nodes
    if _INTERRUPTED:
        raise KeyboardInterrupt


def main(argv=None):
    """Run ``python -m quadrnn_ros sil``; return the exit status."""
    parser = _parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.profile < 0:
        parser.error('--profile must be >= 0')
    use_local_ros()
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    profiler = None
    if args.profile:
        import cProfile
        profiler = cProfile.Profile()
        profiler.enable()
    try:
        flight = fly(duration=args.duration, seed=args.seed, controller=args.controller,
                     params_file=args.params_file, record=args.record,
                     progress=None if args.quiet else _print_progress, bring_up=args.bring_up,
                     plant=args.plant, hook=_stop_if_interrupted)
        _stop_if_interrupted(None)  # a signal after the loop: the flight is not complete
    except KeyboardInterrupt:
        print('\nquadrnn_ros sil: interrupted; no results', file=sys.stderr)
        return 130
    except (ValueError, RuntimeError, TypeError) as error:
        if _INTERRUPTED:
            print('\nquadrnn_ros sil: interrupted; no results', file=sys.stderr)
            return 130
        print(f'\nquadrnn_ros sil: {error}', file=sys.stderr)
        return 1
    if not args.quiet:
        print(file=sys.stderr)
    _report(flight, args, profiler)
    return 0


def _parser():
    """Return the argument parser of ``python -m quadrnn_ros sil``."""
    parser = argparse.ArgumentParser(prog='quadrnn_ros sil', description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=DEFAULT_DURATION,
                        help='simulated seconds (default %(default)s)')
    parser.add_argument('--json', metavar='FILE', help='write the metrics as JSON')
    parser.add_argument('--plot', metavar='DIR', help='write PNG plots into DIR')
    parser.add_argument('--record', metavar='FILE.mcap',
                        help='write a rosbag2 (MCAP) of every topic')
    parser.add_argument('--params-file', metavar='FILE',
                        help='ROS parameter YAML applied over config/{sim,trajectory,'
                             'controller}.yaml')
    parser.add_argument('--controller', choices=('rnn', 'classical', 'pid'),
                        help="position law (default: the configuration's, rnn)")
    parser.add_argument('--seed', type=int, default=0, help='run seed (default 0)')
    parser.add_argument('--plant', choices=tuple(PLANTS), default=DEFAULT_PLANT,
                        help="the sim's plant parameter: realistic (a real M100 outdoors) or "
                             "ideal (the paper's attitude law; default %(default)s)")
    parser.add_argument('--quiet', action='store_true', help='no progress output')
    parser.add_argument('--bring-up', action='store_true',
                        help='start on the ground: authority, local reference, take-off, '
                             'fly --duration s, land (metrics over the flight phase)')
    parser.add_argument('--profile', type=int, metavar='N', default=0,
                        help='fly under cProfile and print the N functions with the most own '
                             'time (the flight is slower under the profiler)')
    return parser


def _print_progress(sim_time, duration, wall):
    """Show how far the flight is on one line of stderr."""
    rtf = sim_time / wall if wall > 0.0 else 0.0
    print(f'\r  {sim_time:6.1f} / {duration:.1f} s simulated, {wall:6.1f} s wall, '
          f'x{rtf:.1f} real time', end='', file=sys.stderr, flush=True)


def _report(flight, args, profiler):
    """Print the summary (and the profile); write the JSON and the plots the args ask for."""
    metrics = flight.metrics
    print(_summary(metrics))
    if profiler is not None:
        import pstats
        from quadrnn_ros.tools.sil_profile import format_table, profile_table
        profiler.disable()
        print("  (under cProfile: wall time and real-time factor above are the profiler's)")
        for line in format_table(profile_table(pstats.Stats(profiler), args.profile)):
            print('  ' + line)
    if args.record:
        print(f'  recorded {metrics.get("bag_messages", 0)} messages to {args.record}')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump(metrics, stream, indent=2)
            stream.write('\n')
    if args.plot:
        for path in plot_flight(flight, args.plot):
            print(f'  wrote {path}')


if __name__ == '__main__':
    sys.exit(main())
