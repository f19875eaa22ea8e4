"""Monte Carlo fault-injection campaign: many sim-in-the-loop flights, in parallel.

``python -m quadrnn_ros campaign [--runs N] [--seed S] [--jobs J] [--json FILE]
[--duration S] [--set NODE.PARAM=VALUE]... [--log FILE] [--domains RANGE] [--quiet]``

Each run is one lockstep SIL flight of the lemniscate (:func:`quadrnn_ros.tools.sil.fly`: the sim,
trajectory and controller nodes in one process, the package's config files, so the realistic
M100 of config/sil_realistic.yaml with its lagging attitude loop, motor lag, drag, 30 ms
telemetry latency and sensor noise, and the validated design of config/controller.yaml) with

* wind: mean speed 0-8 m/s (stratified over the runs) blowing towards any direction, with
  Dryden turbulence of intensity 5-20 % of the mean speed (at 8 m/s up to 1.6 m/s, the
  low-altitude "light" level of MIL-F-8785C);
* model error: the nominal model of the controller (its position law, and the attitude law the
  sim emulates, as in the paper's study) off by -30 % .. +30 % (stratified) in mass, inertia and
  damping;
* one injected fault per run, in turn (:data:`FAULT_KINDS`): none; telemetry (30 % of every
  telemetry message dropped, 50 ms latency plus up to 10 ms jitter, the whole flight; the
  controller is set up for such a link as docs/interfaces.md prescribes: told the link's 55 ms
  mean delay (``measurement_delay``) and given a 200 ms ``state_timeout``, see
  :data:`TELEMETRY_CONTROLLER`); a NaN burst (0.05-0.5 s) on one state topic; a stuck sensor
  (a topic repeats its last value with fresh stamps for 0.1-0.5 s; both take the position,
  velocity, attitude and imu topics in turn); a wind gust step (2-6 m/s
  horizontal, up to 1 m/s vertical); one rotor losing 10-30 % of its thrust; a payload mass
  step of 10-20 % of the vehicle's mass, added or dropped; a blackout (every telemetry topic
  stopped for 0.05-0.2 s, so the controller brakes). Faults begin at half the flight.

A run is a pure function of its case (:func:`cases` makes them, :func:`run_case` flies one),
so the same cases can be mapped onto a cluster scheduler. Here they are spread over J worker
processes (multiprocessing, 'spawn'), each on its own ROS domain with discovery on loopback
only; the node logs of the workers go to one log file. The domains (:func:`domain_pool`):
``--domains`` (e.g. ``20-29``) if given, else ``ROS_DOMAIN_ID`` and the ones after it (one per
worker), else :data:`DOMAIN_POOL` from a PID-derived offset. Two campaigns on one machine
must get disjoint domains (distinct ``--domains``), or their runs feed each other messages.

Errors are measured against the reference published for the same instant, on the ground truth,
after the engagement transient: from :data:`ENGAGEMENT_TRANSIENT_S` (2 s: the hover the
lemniscate starts from, before it begins to move; shortened to half the flight for flights
shorter than twice that) to the end. ``max_error_from_start_m`` keeps the figure over the whole
flight. The bounds: no divergence, no non-finite setpoint, no failed run, every run's
maximum error below :data:`MAX_ERROR_BOUND_M` on every axis, and the telemetry runs at most
:data:`TELEMETRY_ERROR_BOUND_M`.

Output: a table with one line per case (stdout), a progress bar (stderr), ``--json FILE``:
``{"runs": [{"case", "seed", "fault", "max_error_m" [x, y, z], "rms_error_m" [x, y, z],
"max_error_from_start_m", "failsafe_activations", "brake_setpoints", "nonfinite_setpoints",
"weights_max_abs", "tilt_max_deg", "diverged", "passed", ...}, ...], "summary": {...}}``
(errors in m, ENU axes). Exit status 0 when every bound held, 1 when one did not, 2 for bad
arguments.
"""

import argparse
import json
import math
import multiprocessing
import os
import sys
import tempfile
import time

from quadrnn_ros.nodes import use_local_ros
from quadrnn_ros.tools.cli import int_at_least, json_safe, positive_float

#: Fault kinds, assigned to the cases in turn (case i gets FAULT_KINDS[i % 8]).
FAULT_KINDS = ('none', 'telemetry', 'nan_burst', 'stuck_sensor', 'gust', 'motor', 'payload',
               'blackout')
#: Simulated seconds of one run (one 20 s lemniscate period, 2 s of hover and a 5 s ramp).
DEFAULT_DURATION = 20.0
DEFAULT_RUNS = 50
#: Errors are measured from this time [s] on (see the module docstring).
ENGAGEMENT_TRANSIENT_S = 2.0
#: Largest maximum error [m] per axis a run may have. Measured: ``campaign --runs 50 --seed 0``
#: on the realistic plant, worst 83, 96, 14 cm (x, y, z; a rotor losing thrust in 7.4 m/s of
#: wind, the tilt at its 30 deg limit); the bound is 1.25 times the worst axis, rounded.
MAX_ERROR_BOUND_M = 1.20
#: Largest maximum error [m] per axis of a telemetry (drops + latency) run. Measured in the same
#: campaign: worst 78 cm (6.3 m/s of wind); 1.25 times that, rounded.
TELEMETRY_ERROR_BOUND_M = 1.00
WIND_SPEED_RANGE_MPS = (0.0, 8.0)
#: Turbulence intensity sigma_u = sigma_v as a fraction of the mean wind speed.
TURBULENCE_FRACTION_RANGE = (0.05, 0.20)
MODEL_ERROR_RANGE = (-0.3, 0.3)
TELEMETRY_DROP_PROBABILITY = 0.3
TELEMETRY_LATENCY_S = 0.05
TELEMETRY_JITTER_S = 0.01
#: Controller settings of a telemetry run, for a lossy, delayed link (docs/interfaces.md): the
#: link's mean transport delay (what identifying it would measure: latency + jitter / 2), and a
#: state timeout of 10 periods instead of 3 (with the default 60 ms, 30 % drops make three
#: missing samples in a row, hence a brake, about 5 times a second).
TELEMETRY_CONTROLLER = {'measurement_delay': TELEMETRY_LATENCY_S + 0.5 * TELEMETRY_JITTER_S,
                        'state_timeout': 0.2}
NAN_TOPICS = ('local_position', 'velocity', 'attitude', 'imu')  # taken in turn
NAN_DURATION_RANGE_S = (0.05, 0.5)
STUCK_TOPICS = ('local_position', 'velocity', 'attitude', 'imu')  # taken in turn
STUCK_DURATION_RANGE_S = (0.1, 0.5)
GUST_HORIZONTAL_RANGE_MPS = (2.0, 6.0)
GUST_VERTICAL_MAX_MPS = 1.0
#: Telemetry stopped (every topic): the controller brakes, so the vehicle stops while the
#: reference moves on; longer blackouts grow the tracking error by design (see docs/safety.md).
BLACKOUT_DURATION_RANGE_S = (0.05, 0.2)
MOTOR_FRACTION_RANGE = (0.1, 0.3)
PAYLOAD_FRACTION_RANGE = (0.1, 0.2)
#: Fault onset as a fraction of the flight's duration.
FAULT_ONSET_FRACTION = 0.5
#: ROS domains for the workers when neither ``--domains`` nor ``ROS_DOMAIN_ID`` is given. The
#: test and make set-ups derive theirs from a PID into 10..99, so these (the other valid ids on
#: Linux) are not taken by them.
DOMAIN_POOL = tuple(range(215, 233)) + (100, 101)
#: Valid ROS domain ids on Linux (DDS port ranges).
VALID_DOMAINS = frozenset(range(0, 102)) | frozenset(range(215, 233))
#: Keys every run result has (the metrics, plus the fault, the brake and tilt counts).
RESULT_KEYS = ('case', 'seed', 'fault', 'max_error_m', 'rms_error_m', 'max_error_from_start_m',
               'failsafe_activations', 'brake_setpoints', 'nonfinite_setpoints',
               'weights_max_abs', 'tilt_max_deg', 'diverged')
_CROSSTALK = 'another ROS graph'


# -- the cases -----------------------------------------------------------------------------------
def fault_onset(duration):
    """Return the simulated time [s] at which a run of ``duration`` [s] gets its fault."""
    return round(FAULT_ONSET_FRACTION * float(duration), 3)


def _uniform(rng, bounds):
    low, high = bounds
    return float(low + (high - low) * rng.random())


def _stratified(rng, runs, bounds):
    """Return ``runs`` values in ``bounds``, one in each of ``runs`` equal strata, shuffled."""
    low, high = bounds
    order = rng.permutation(runs)
    return [float(low + (high - low) * (order[i] + rng.random()) / runs) for i in range(runs)]


def _fault(kind, rng, onset, vehicle_mass, occurrence):
    """Return (description dict, sim parameter dict) of a fault of ``kind`` at ``onset`` [s].

    ``occurrence`` counts the earlier cases of the same kind: the topic of a NaN burst or a stuck
    sensor goes through :data:`NAN_TOPICS` / :data:`STUCK_TOPICS` in turn, so that every topic
    is hit (a random draw left the position untouched in a 50-run campaign).
    """
    if kind == 'none':
        return {}, {}
    if kind == 'telemetry':
        info = {'drop_probability': TELEMETRY_DROP_PROBABILITY,
                'latency_s': TELEMETRY_LATENCY_S, 'jitter_s': TELEMETRY_JITTER_S}
        return info, {'telemetry.drop_probability': TELEMETRY_DROP_PROBABILITY,
                      'telemetry.latency': TELEMETRY_LATENCY_S,
                      'telemetry.jitter': TELEMETRY_JITTER_S}
    if kind in ('nan_burst', 'stuck_sensor'):
        topics, bounds, key = ((NAN_TOPICS, NAN_DURATION_RANGE_S, 'nan') if kind == 'nan_burst'
                               else (STUCK_TOPICS, STUCK_DURATION_RANGE_S, 'freeze'))
        topic = topics[occurrence % len(topics)]
        duration = round(_uniform(rng, bounds), 3)
        info = {'topic': topic, 'start_s': onset, 'duration_s': duration}
        return info, {f'faults.{key}.topic': topic, f'faults.{key}.start': onset,
                      f'faults.{key}.duration': duration}
    if kind == 'blackout':
        duration = round(_uniform(rng, BLACKOUT_DURATION_RANGE_S), 3)
        return ({'topic': 'all', 'start_s': onset, 'duration_s': duration},
                {'faults.blackout.topic': 'all', 'faults.blackout.start': onset,
                 'faults.blackout.duration': duration})
    if kind == 'gust':
        speed = _uniform(rng, GUST_HORIZONTAL_RANGE_MPS)
        heading = 2.0 * math.pi * rng.random()
        velocity = [round(speed * math.cos(heading), 3), round(speed * math.sin(heading), 3),
                    round(GUST_VERTICAL_MAX_MPS * (2.0 * rng.random() - 1.0), 3)]
        return ({'start_s': onset, 'velocity_mps': velocity},
                {'faults.gust.start': onset, 'faults.gust.velocity': velocity})
    if kind == 'motor':
        index = int(rng.integers(1, 5))
        fraction = round(_uniform(rng, MOTOR_FRACTION_RANGE), 3)
        return ({'rotor': index, 'start_s': onset, 'thrust_lost': fraction},
                {'faults.motor.index': index, 'faults.motor.start': onset,
                 'faults.motor.fraction': fraction})
    if kind == 'payload':
        sign = 1.0 if rng.random() < 0.5 else -1.0
        fraction = sign * _uniform(rng, PAYLOAD_FRACTION_RANGE)
        mass = round(fraction * vehicle_mass, 4)
        return ({'start_s': onset, 'mass_kg': mass, 'fraction': round(fraction, 4)},
                {'faults.payload.start': onset, 'faults.payload.mass': mass})
    raise ValueError(f'unknown fault kind {kind!r}; one of {FAULT_KINDS}')


def _telemetry_controller():
    """Return the controller settings of a telemetry run that this controller node has."""
    from quadrnn_ros.nodes import controller_node
    return {key: value for key, value in TELEMETRY_CONTROLLER.items()
            if key in controller_node.PARAMETERS}


def cases(runs=DEFAULT_RUNS, seed=0, duration=DEFAULT_DURATION, overrides=None):
    """Return the campaign's cases: a deterministic list of JSON-serialisable dicts.

    Args:
        runs: number of cases (>= 1).
        seed: campaign seed; the same (runs, seed, duration, overrides) give the same cases.
        duration: simulated seconds [s] of each run.
        overrides: optional ``{node: {parameter: value}}`` applied to every run after the
            case's own values (e.g. to try a controller setting over the whole campaign).

    Returns:
        list of dicts with ``index``, ``case`` (name), ``seed`` (of the run), ``fault`` (one
        of :data:`FAULT_KINDS`), ``fault_params``, ``wind_speed_mps``, ``wind_towards_deg``
        (ENU azimuth, counter-clockwise from east), ``turbulence_mps``, ``model_error``,
        ``duration_s``, ``transient_s``, ``bound_m`` (maximum error bound per axis) and
        ``config`` (``{'sim': {...}, 'controller': {...}, 'trajectory': {...}}`` for
        :func:`quadrnn_ros.tools.sil.fly`).
    """
    import numpy as np
    from quadrnn_ros.common.params import load_vehicle
    runs = int(runs)
    if runs < 1:
        raise ValueError(f'runs must be >= 1, got {runs}')
    duration = float(duration)
    if not math.isfinite(duration) or duration <= 0.0:
        raise ValueError(f'duration must be a positive number of seconds, got {duration}')
    overrides = overrides or {}
    unknown = sorted(set(overrides) - {'sim', 'controller', 'trajectory'})
    if unknown:
        raise ValueError(f'unknown node(s) in the overrides: {", ".join(unknown)}')
    campaign_rng = np.random.default_rng([int(seed), 0])
    speeds = _stratified(campaign_rng, runs, WIND_SPEED_RANGE_MPS)
    errors = _stratified(campaign_rng, runs, MODEL_ERROR_RANGE)
    vehicle_mass = load_vehicle('m100').mass
    onset = fault_onset(duration)
    lossy_link = _telemetry_controller()
    out = []
    for index in range(runs):
        rng = np.random.default_rng([int(seed), 1, index])
        kind = FAULT_KINDS[index % len(FAULT_KINDS)]
        speed = round(speeds[index], 3)
        towards = round(360.0 * rng.random(), 1)
        turbulence = round(speed * _uniform(rng, TURBULENCE_FRACTION_RANGE), 3)
        model_error = round(errors[index], 4)
        fault_info, fault_params = _fault(kind, rng, onset, vehicle_mass,
                                          index // len(FAULT_KINDS))
        sim = {'wind.speed': speed, 'wind.towards_deg': towards, 'wind.turbulence': turbulence,
               'model_error': model_error}
        sim.update(fault_params)
        controller = {'model_error': model_error}
        if kind == 'telemetry':
            controller.update(lossy_link)
        config = {'sim': sim, 'controller': controller, 'trajectory': {}}
        for node, values in overrides.items():
            config[node].update(values)
        out.append({
            'index': index,
            'case': f'{index:03d}-{kind}',
            'seed': int(rng.integers(0, 2 ** 31 - 1)),
            'fault': kind,
            'fault_params': fault_info,
            'wind_speed_mps': speed,
            'wind_towards_deg': towards,
            'turbulence_mps': turbulence,
            'model_error': model_error,
            'duration_s': duration,
            'transient_s': transient(duration),
            'bound_m': TELEMETRY_ERROR_BOUND_M if kind == 'telemetry' else MAX_ERROR_BOUND_M,
            'config': config,
        })
    return out


def transient(duration):
    """Return the start [s] of the error window of a run of ``duration`` [s]."""
    return min(ENGAGEMENT_TRANSIENT_S, 0.5 * float(duration))


# -- one run -------------------------------------------------------------------------------------
def flight_results(flight, case):
    """Return the per-run figures of a :class:`quadrnn_ros.tools.sil.Flight` of ``case``.

    Errors [m] per ENU axis are |ground truth - reference| at the instants that have both;
    ``nonfinite_setpoints`` counts published setpoints with a NaN/inf axis, as seen on the topic
    or refused by the sim (the larger count: they are the same messages); ``brake_setpoints``
    the setpoints with DJI's brake flag; ``tilt_max_deg`` the largest tilt acos(cos roll cos
    pitch) among the angle setpoints.
    """
    import numpy as np
    from quadrnn_ros.common import dji
    metrics = flight.metrics
    error = np.abs(flight.position - flight.ref_position)
    finite_error = bool(np.isfinite(error).all())
    window = flight.time >= case['transient_s']
    if not window.any():
        window = np.ones(len(flight.time), dtype=bool)
    setpoints = np.asarray(flight.setpoints, dtype=float).reshape(-1, dji.AXES_COUNT)
    finite_rows = np.isfinite(setpoints).all(axis=1)
    flags = np.where(finite_rows, setpoints[:, -1], -1.0)
    brake = flags == float(dji.BRAKE_FLAG)
    angle = finite_rows & ~brake
    tilt = 0.0
    if angle.any():
        cosines = np.clip(np.cos(setpoints[angle, 0]) * np.cos(setpoints[angle, 1]), -1.0, 1.0)
        tilt = float(np.degrees(np.arccos(cosines)).max())
    nonfinite = max(int((~finite_rows).sum()), int(metrics.get('nonfinite_setpoints', 0)))
    max_error = error[window].max(axis=0) if finite_error else np.full(3, math.inf)
    rms_error = (np.sqrt(np.mean(np.square(error[window]), axis=0)) if finite_error
                 else np.full(3, math.inf))
    diverged = bool(metrics.get('diverged', False)) or not finite_error
    return {
        'max_error_m': [float(v) for v in max_error],
        'rms_error_m': [float(v) for v in rms_error],
        'max_error_from_start_m': [float(v) for v in (error.max(axis=0) if finite_error
                                                      else np.full(3, math.inf))],
        'failsafe_activations': int(metrics.get('failsafe_activations', 0)),
        'brake_setpoints': int(brake.sum()),
        'nonfinite_setpoints': nonfinite,
        'weights_max_abs': float(metrics.get('weights_max_abs', 0.0)),
        'tilt_max_deg': tilt,
        'diverged': diverged,
        'setpoints_received': int(metrics.get('setpoints_received', len(setpoints))),
        'setpoints_rejected': int(metrics.get('setpoints_rejected', 0)),
        'lockstep_timeouts': int(metrics.get('lockstep_timeouts', 0)),
        'duration_s': float(metrics.get('duration_s', flight.time[-1])),
        'wall_s': float(metrics.get('wall_s', math.nan)),
        'real_time_factor': float(metrics.get('real_time_factor', math.nan)),
    }


def _judge(result, case):
    """Return the reasons (list of str) a run result breaks the campaign's bounds."""
    reasons = []
    if result.get('error'):
        reasons.append('run failed: ' + result['error'])
        return reasons
    if result['diverged']:
        reasons.append('diverged')
    if result['nonfinite_setpoints']:
        reasons.append(f"{result['nonfinite_setpoints']} non-finite setpoints")
    bound = case['bound_m']
    worst = max(result['max_error_m'])
    if not worst < bound:
        reasons.append(f'max error {100.0 * worst:.1f} cm >= {100.0 * bound:.0f} cm')
    return reasons


def run_case(case, domain_id=None):
    """Fly one case (a dict of :func:`cases`) and return its result dict.

    A pure function of the case: the same case gives the same figures (except ``wall_s``,
    ``real_time_factor`` and ``setpoints_received``, which may miss the answer to the last
    instant) on any machine. ``domain_id`` is the ROS domain of the run's private
    context (None: ``ROS_DOMAIN_ID``); it changes nothing in the result.

    Returns:
        dict with ``case``, ``seed``, ``fault``, the figures of :func:`flight_results` (or
        ``error`` with the reason if the run could not be flown: then ``diverged`` is False and
        the figures are NaN), ``passed`` and ``reasons`` (why not).
    """
    from quadrnn_ros.tools import sil
    base = {'case': case['case'], 'seed': case['seed'], 'fault': case['fault'], 'error': None}
    try:
        flight = sil.fly(case['config'], case['duration_s'], case['seed'], domain_id=domain_id)
    except (RuntimeError, ValueError) as error:
        if _CROSSTALK in str(error):
            raise
        nan3 = [math.nan] * 3
        result = dict(base, error=f'{type(error).__name__}: {error}', max_error_m=nan3,
                      rms_error_m=nan3, max_error_from_start_m=nan3, failsafe_activations=0,
                      brake_setpoints=0, nonfinite_setpoints=0, weights_max_abs=math.nan,
                      tilt_max_deg=math.nan, diverged=False)
    else:
        result = dict(base, **flight_results(flight, case))
    reasons = _judge(result, case)
    result['passed'] = not reasons
    result['reasons'] = reasons
    return result


# -- workers -------------------------------------------------------------------------------------
_WORKER = {}


def _init_worker(domains, spares, log_path):
    """Worker start: loopback discovery, a ROS domain of its own, node logs to ``log_path``.

    ``domains`` is a queue holding one domain per worker; ``spares`` lists the pool's domains
    no worker holds, so a worker whose domain turns out to be shared with another graph retries
    on one of them.
    """
    domain = use_local_ros(domains.get())
    _WORKER['domain'] = domain
    _WORKER['spares'] = list(spares)
    if log_path:
        fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)


def _work(case):
    """Run one case in a worker (retrying on another domain if its own is shared)."""
    spares = _WORKER.get('spares') or []
    candidates = [_WORKER.get('domain')] + [spares[(case['index'] + k) % len(spares)]
                                            for k in range(min(3, len(spares)))]
    last = None
    for domain in candidates:
        try:
            return run_case(case, domain_id=domain)
        except RuntimeError as error:
            last = error
    nan3 = [math.nan] * 3
    result = {'case': case['case'], 'seed': case['seed'], 'fault': case['fault'],
              'error': f'RuntimeError: {last}', 'max_error_m': nan3, 'rms_error_m': nan3,
              'max_error_from_start_m': nan3, 'failsafe_activations': 0, 'brake_setpoints': 0,
              'nonfinite_setpoints': 0, 'weights_max_abs': math.nan, 'tilt_max_deg': math.nan,
              'diverged': False}
    result['reasons'] = _judge(result, case)
    result['passed'] = False
    return result


def parse_domains(text):
    """Return the tuple of ROS domain ids of ``text``: ``20-29``, ``20,22`` or ``5,20-23``.

    Raises ValueError (with the reason) for a malformed text, an invalid id (Linux: 0-101,
    215-232) or a repeated one.
    """
    domains = []
    for part in str(text).split(','):
        low, dash, high = part.strip().partition('-')
        try:
            first = int(low)
            last = int(high) if dash else first
        except ValueError:
            raise ValueError(f'domains must look like 20-29 or 20,22,30-31, got {text!r}') \
                from None
        if last < first:
            raise ValueError(f'domain range {part.strip()!r} is empty')
        domains.extend(range(first, last + 1))
    invalid = sorted(d for d in domains if d not in VALID_DOMAINS)
    if invalid:
        raise ValueError(f'invalid ROS domain ids {invalid} (valid: 0-101, 215-232)')
    if len(set(domains)) != len(domains):
        raise ValueError(f'domains repeat an id: {text!r}')
    return tuple(domains)


def domain_pool(jobs, domains=None, environ=None):
    """Return (the ``jobs`` domains of the workers, the spare domains) for a campaign.

    Args:
        jobs: number of worker processes.
        domains: ids to use (e.g. ``parse_domains('20-29')``), at least ``jobs`` of them; the
            ones beyond ``jobs`` are spares for a worker whose domain turns out to be shared.
        environ: the environment to read ``ROS_DOMAIN_ID`` from (None: ``os.environ``).
            Without ``domains``, ``ROS_DOMAIN_ID`` = N gives N, N+1, ..., N+jobs-1 (no spares).
            Without either, :data:`DOMAIN_POOL` from a PID-derived offset.

    Raises:
        ValueError: too few domains, or ids that are not valid ROS domains.
    """
    jobs = int(jobs)
    environ = os.environ if environ is None else environ
    if domains is not None:
        pool = tuple(domains)
        if len(pool) < jobs:
            raise ValueError(f'{jobs} workers need {jobs} domains, --domains gives {len(pool)}')
        return list(pool[:jobs]), list(pool[jobs:])
    given = str(environ.get('ROS_DOMAIN_ID', '')).strip()
    if given:
        try:
            first = int(given)
        except ValueError:
            raise ValueError(f'ROS_DOMAIN_ID must be an integer, got {given!r}') from None
        pool = tuple(range(first, first + jobs))
        invalid = [d for d in pool if d not in VALID_DOMAINS]
        if invalid:
            raise ValueError(f'ROS_DOMAIN_ID={first} with {jobs} workers needs domains '
                             f'{first}-{first + jobs - 1}, and {invalid} are not valid ROS '
                             'domains: use --domains')
        return list(pool), []
    start = os.getpid() % len(DOMAIN_POOL)
    pool = [DOMAIN_POOL[(start + k) % len(DOMAIN_POOL)] for k in range(len(DOMAIN_POOL))]
    if jobs > len(pool):
        raise ValueError(f'jobs must be in 1..{len(DOMAIN_POOL)}, got {jobs}')
    return pool[:jobs], pool[jobs:]


class ProgressBar:
    """A one-line progress bar written to a stream (stderr), rewritten in place."""

    def __init__(self, total, stream=None, width=30):
        """Start a bar for ``total`` runs."""
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.done = 0
        self.failed = 0
        self.started = time.monotonic()

    def update(self, result):
        """Count one finished run and redraw."""
        self.done += 1
        self.failed += int(not result.get('passed', False))
        elapsed = time.monotonic() - self.started
        left = elapsed / self.done * (self.total - self.done)
        filled = int(round(self.width * self.done / self.total))
        bar = '#' * filled + '.' * (self.width - filled)
        end = '\n' if self.done == self.total else ''
        print(f'\rcampaign [{bar}] {self.done}/{self.total} runs, {self.failed} out of bounds, '
              f'{elapsed:.0f} s elapsed, ~{left:.0f} s left ', end=end, file=self.stream,
              flush=True)


def execute(runs=DEFAULT_RUNS, seed=0, jobs=None, duration=DEFAULT_DURATION, overrides=None,
            progress=True, log_path=None, domains=None):
    """Run a whole campaign; return ``{'runs': [result, ...], 'summary': {...}}``.

    Args:
        runs, seed, duration, overrides: see :func:`cases`.
        jobs: worker processes (None: the number of CPUs, at most the number of domains
            given).
        progress: draw a progress bar on stderr.
        log_path: file the workers' node logs are appended to (None: a new temporary file,
            whose path is in the summary).
        domains: ROS domain ids for the workers (see :func:`domain_pool`; None: from
            ``ROS_DOMAIN_ID``, else :data:`DOMAIN_POOL`).
    """
    all_cases = cases(runs, seed, duration, overrides)
    explicit = jobs is not None
    jobs = int(jobs or os.cpu_count() or 1)
    if domains is not None and not explicit:
        jobs = min(jobs, len(domains))
    if jobs < 1:
        raise ValueError(f'jobs must be >= 1, got {jobs}')
    jobs = min(jobs, len(all_cases))
    assigned, spares = domain_pool(jobs, domains)
    if log_path is None:
        fd, log_path = tempfile.mkstemp(prefix='quadrnn-campaign-', suffix='.log')
        os.close(fd)
    context = multiprocessing.get_context('spawn')
    queue = context.Queue()
    for domain in assigned:
        queue.put(domain)
    bar = ProgressBar(len(all_cases)) if progress else None
    started = time.monotonic()
    results = []
    with context.Pool(jobs, initializer=_init_worker,
                      initargs=(queue, spares, log_path)) as pool:
        for result in pool.imap_unordered(_work, all_cases):
            results.append(result)
            if bar is not None:
                bar.update(result)
    wall = time.monotonic() - started
    order = {case['case']: case['index'] for case in all_cases}
    results.sort(key=lambda r: order[r['case']])
    summary = summarise(results, all_cases)
    summary.update({'jobs': jobs, 'seed': int(seed), 'wall_s': wall, 'log': log_path})
    return {'runs': results, 'summary': summary}


def run_campaign(runs=DEFAULT_RUNS, seed=0, jobs=None, duration=DEFAULT_DURATION,
                 overrides=None, progress=True):
    """Run a campaign and return only its summary (what ``bench`` reports)."""
    return execute(runs, seed, jobs, duration, overrides, progress)['summary']


def _worst(vectors):
    finite = [v for v in vectors if all(math.isfinite(x) for x in v)]
    if not finite:
        return [math.nan] * 3
    return [max(v[axis] for v in finite) for axis in range(3)]


def summarise(results, all_cases):
    """Return the campaign summary of run results (see the module docstring for the bounds).

    Keys: ``runs``, ``duration_s``, ``transient_s``, ``bounds`` (m), ``divergences``,
    ``nonfinite_setpoints`` (total), ``failed_runs`` (runs that could not be flown),
    ``failsafe_activations`` (total), ``worst_max_error_m`` [x, y, z] (after the transient),
    ``worst_case``, ``worst_max_error_from_start_m``, ``weights_max_abs``, ``tilt_max_deg``,
    ``per_fault`` ({kind: runs, worst_max_error_m, failsafe_activations, out_of_bounds}),
    ``out_of_bounds`` (count), ``out_of_bounds_cases`` (names, at most 20) and ``passed``.
    """
    flown = [r for r in results if not r.get('error')]
    worst_case, worst_value = None, -math.inf
    for r in flown:
        value = max(r['max_error_m'])
        if value > worst_value:
            worst_case, worst_value = r['case'], value
    per_fault = {}
    for kind in FAULT_KINDS:
        of_kind = [r for r in results if r['fault'] == kind]
        if not of_kind:
            continue
        per_fault[kind] = {
            'runs': len(of_kind),
            'worst_max_error_m': _worst([r['max_error_m'] for r in of_kind if not r['error']]),
            'failsafe_activations': sum(r['failsafe_activations'] for r in of_kind),
            'out_of_bounds': sum(not r['passed'] for r in of_kind),
        }
    failing = [r['case'] for r in results if not r['passed']]
    duration = all_cases[0]['duration_s'] if all_cases else math.nan
    summary = {
        'runs': len(results),
        'duration_s': duration,
        'transient_s': transient(duration) if all_cases else math.nan,
        'bounds': {'max_error_m': MAX_ERROR_BOUND_M,
                   'telemetry_max_error_m': TELEMETRY_ERROR_BOUND_M},
        'divergences': sum(bool(r['diverged']) for r in results),
        'nonfinite_setpoints': sum(r['nonfinite_setpoints'] for r in results),
        'failed_runs': sum(bool(r.get('error')) for r in results),
        'failsafe_activations': sum(r['failsafe_activations'] for r in results),
        'worst_max_error_m': _worst([r['max_error_m'] for r in flown]),
        'worst_case': worst_case,
        'worst_max_error_from_start_m': _worst([r['max_error_from_start_m'] for r in flown]),
        'weights_max_abs': max([r['weights_max_abs'] for r in flown], default=math.nan),
        'tilt_max_deg': max([r['tilt_max_deg'] for r in flown], default=math.nan),
        'per_fault': per_fault,
        'out_of_bounds': len(failing),
        'out_of_bounds_cases': failing[:20],
        'passed': not failing and bool(results),
    }
    return summary


# -- output --------------------------------------------------------------------------------------
def _cm(values):
    return ' '.join(f'{100.0 * v:5.1f}' for v in values)


def table(results, all_cases):
    """Return the per-case table as text: conditions, errors [cm], failsafes, verdict."""
    by_case = {case['case']: case for case in all_cases}
    header = (f"{'case':<17}{'wind':>5}{'dir':>6}{'model':>7}  {'max error x y z [cm]':<20}"
              f"{'rms x y z [cm]':<20}{'fs':>4}{'nf':>4}{'|w|':>6}{'tilt':>6}  verdict")
    lines = [header, '-' * len(header)]
    for r in results:
        case = by_case[r['case']]
        verdict = 'ok' if r['passed'] else '; '.join(r['reasons'])
        lines.append(
            f"{r['case']:<17}{case['wind_speed_mps']:5.1f}{case['wind_towards_deg']:6.0f}"
            f"{100.0 * case['model_error']:+6.0f}%  {_cm(r['max_error_m']):<20}"
            f"{_cm(r['rms_error_m']):<20}{r['failsafe_activations']:4d}"
            f"{r['nonfinite_setpoints']:4d}{r['weights_max_abs']:6.2f}{r['tilt_max_deg']:6.1f}"
            f'  {verdict}')
    return '\n'.join(lines)


def summary_text(summary):
    """Return a few lines stating the summary and the verdict against the bounds."""
    worst = summary['worst_max_error_m']
    lines = [
        f"{summary['runs']} runs of {summary['duration_s']:g} s, errors from "
        f"t = {summary['transient_s']:g} s: worst max error x y z [cm] {_cm(worst)} "
        f"({summary['worst_case']}), from the start "
        f"{_cm(summary['worst_max_error_from_start_m'])}",
        f"divergences {summary['divergences']}, non-finite setpoints "
        f"{summary['nonfinite_setpoints']}, failed runs {summary['failed_runs']}, failsafe "
        f"activations {summary['failsafe_activations']}, max |w| "
        f"{summary['weights_max_abs']:.3g}, max tilt {summary['tilt_max_deg']:.1f} deg",
    ]
    for kind, item in summary['per_fault'].items():
        lines.append(f"  {kind:<13} {item['runs']:3d} runs, worst max error [cm] "
                     f"{_cm(item['worst_max_error_m'])}, failsafes "
                     f"{item['failsafe_activations']:4d}, out of bounds {item['out_of_bounds']}")
    bounds = summary['bounds']
    verdict = 'PASSED' if summary['passed'] else (
        f"FAILED ({summary['out_of_bounds']} runs out of bounds)")
    lines.append(f"bounds: max error < {100.0 * bounds['max_error_m']:.0f} cm per axis, "
                 f"telemetry runs < {100.0 * bounds['telemetry_max_error_m']:.0f} cm, no "
                 f'divergence, no non-finite setpoint, no failed run: {verdict}')
    return '\n'.join(lines)


def parse_override(text):
    """Parse ``NODE.PARAM=VALUE`` (VALUE in YAML) into (node, param, value)."""
    import yaml
    name, sep, raw = text.partition('=')
    node, dot, param = name.partition('.')
    if not sep or not dot or not param or node not in ('sim', 'controller', 'trajectory'):
        raise argparse.ArgumentTypeError(
            f'expected sim|controller|trajectory.PARAM=VALUE, got {text!r}')
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise argparse.ArgumentTypeError(f'bad value in {text!r}: {error}') from None
    return node, param, value


def domains_argument(text):
    """Argparse type of ``--domains`` (see :func:`parse_domains`)."""
    try:
        return parse_domains(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def main(argv=None):
    """Run ``python -m quadrnn_ros campaign``; return the exit status."""
    parser = argparse.ArgumentParser(prog='quadrnn_ros campaign',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int_at_least(1), default=DEFAULT_RUNS,
                        help='number of runs (default %(default)s)')
    parser.add_argument('--seed', type=int, default=0, help='campaign seed (default 0)')
    parser.add_argument('--jobs', type=int_at_least(1), default=None,
                        help='worker processes (default: the number of CPUs)')
    parser.add_argument('--duration', type=positive_float, default=DEFAULT_DURATION,
                        help='simulated seconds per run (default %(default)s)')
    parser.add_argument('--json', metavar='FILE', help='write runs and summary as JSON')
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', type=parse_override,
                        action='append', default=[],
                        help='parameter for every run (sim, controller or trajectory node; '
                             'VALUE in YAML), may be repeated')
    parser.add_argument('--log', metavar='FILE',
                        help='file for the node logs of the workers (default: a temporary file)')
    parser.add_argument('--domains', metavar='RANGE', type=domains_argument, default=None,
                        help='ROS domain ids for the workers, e.g. 20-29 or 20,22,30-31 '
                             '(default: ROS_DOMAIN_ID and the ids after it, one per worker)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    overrides = {}
    for node, param, value in args.set:
        overrides.setdefault(node, {})[param] = value
    try:
        result = execute(args.runs, args.seed, args.jobs, args.duration, overrides,
                         progress=not args.quiet, log_path=args.log, domains=args.domains)
    except ValueError as error:
        print(f'quadrnn_ros campaign: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    all_cases = cases(args.runs, args.seed, args.duration, overrides)
    print(table(result['runs'], all_cases))
    print()
    print(summary_text(result['summary']))
    print(f"node logs: {result['summary']['log']}")
    if args.json:
        document = {'runs': [dict(r, **{'conditions': {
            key: case[key] for key in ('wind_speed_mps', 'wind_towards_deg', 'turbulence_mps',
                                       'model_error', 'fault_params')}})
            for r, case in zip(result['runs'], all_cases)], 'summary': result['summary']}
        try:
            with open(args.json, 'w', encoding='utf-8') as stream:
                json.dump(json_safe(document), stream, indent=1, allow_nan=False)
                stream.write('\n')
        except OSError as error:
            print(f'quadrnn_ros campaign: cannot write {args.json}: {error}', file=sys.stderr)
            return 1
    return 0 if result['summary']['passed'] else 1


if __name__ == '__main__':
    sys.exit(main())
