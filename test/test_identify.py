"""``identify`` on ROS 2 bags that the sim writes, from flights with a known attitude loop.

The flights are flown with the ROS-free plant (:class:`quadrnn_ros.plant.autopilot.Autopilot`,
the realistic preset's noise on: attitude, velocity, IMU specific force), excited by random
steps of roll, pitch, yaw and thrust, and written with ``rosbags.rosbag2.Writer`` on our topic
names (the controller's Joy setpoint, the sim's telemetry stamped on arrival, as dji_sdk does).
No ROS and no real data needed.
"""

import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.plant import autopilot
from quadrnn_ros.plant.autopilot_config import config_from_params
from quadrnn_ros.plant.presets import realistic_params
from quadrnn_ros.tools.identify import identify_file, LogError, main
from quadrnn_ros.tools.identify.analysis import Options
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EPOCH = 1_700_000_000.0
DURATION = 25.0
MASS = 2.355
TELEMETRY_LATENCY = 0.02
FIRST_ORDER = {'attitude_emulation': 'first_order', 'attitude_time_constant': [0.2, 0.2, 0.3],
               'attitude.delay': 0.04, 'telemetry.latency': TELEMETRY_LATENCY}
SECOND_ORDER = {'attitude_emulation': 'second_order',
                'attitude.natural_frequency': [9.0, 9.0, 4.0], 'attitude.damping': [0.8, 0.8, 1.0],
                'attitude.gain': [1.0, 1.0, 1.0],
                'attitude.delay': 0.03, 'telemetry.latency': TELEMETRY_LATENCY}


def _flight(params, seed, ground=False):
    """Fly the sim with random steps; return {topic: [(t, payload)]} on the log's clock."""
    overrides = dict(params, **{'wind.speed': 0.0, 'wind.turbulence': 0.0, 'seed': seed,
                                'physics_rate_hz': 500.0, 'initial_position': [0.0, 0.0, 10.0]})
    if ground:
        overrides.update(start_in_air=False, initial_position=[0.0, 0.0, 0.0])
    config = config_from_params(realistic_params(overrides))
    vehicle = autopilot.Autopilot(config)
    rng = np.random.default_rng(seed)
    hover = config.thrust_map.offset_percent + config.thrust_map.slope * MASS * 9.81
    records = {'command': [], 'attitude': [], 'imu': [], 'velocity': [], 'flight_status': []}
    roll = pitch = thrust_step = 0.0
    yaw0 = yaw = float(vehicle.state.euler[2])
    next_change = {'tilt': 0.0, 'yaw': 1.0, 'thrust': 0.5}
    period = 0.02
    for k in range(int(DURATION / period)):
        t = k * period
        if t >= next_change['tilt']:
            roll, pitch = rng.uniform(-0.2, 0.2, 2)
            next_change['tilt'] = t + rng.uniform(0.3, 1.2)
        if t >= next_change['yaw']:
            yaw = yaw0 + rng.uniform(-0.4, 0.4)
            next_change['yaw'] = t + rng.uniform(1.0, 2.5)
        if t >= next_change['thrust']:
            thrust_step = rng.uniform(-4.0, 4.0)
            next_change['thrust'] = t + rng.uniform(0.3, 1.0)
        state = vehicle.state
        if ground:
            thrust = 12.0
        else:
            thrust = hover + thrust_step + 2.0 * (10.0 - state.position[2]) \
                - 3.0 * state.velocity[2]
        axes = [float(roll), float(pitch), float(min(max(thrust, 11.0), 60.0)), float(yaw),
                float(dji.DEFAULT_FLAG)]
        vehicle.command(axes)
        records['command'].append((t, axes))
        vehicle.step(period)
        for sample in vehicle.pop_telemetry():
            if sample.topic in records:
                records[sample.topic].append((sample.arrival_time, sample.data))
    return records


def _write_bag(path, records, with_command=True):
    """Write ``records`` as a ROS 2 bag (MCAP) at ``path`` with our topic names."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    Header, Time = types['std_msgs/msg/Header'], types['builtin_interfaces/msg/Time']
    Quaternion, Vector3 = types['geometry_msgs/msg/Quaternion'], types['geometry_msgs/msg/Vector3']

    def header(t, frame=''):
        ns = int(round((EPOCH + t) * 1e9))
        return Header(stamp=Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9), frame_id=frame), ns

    topics = {'command': (dji.TOPIC_SETPOINT, 'sensor_msgs/msg/Joy'),
              'attitude': (dji.TOPIC_ATTITUDE, 'geometry_msgs/msg/QuaternionStamped'),
              'imu': (dji.TOPIC_IMU, 'sensor_msgs/msg/Imu'),
              'velocity': (dji.TOPIC_VELOCITY, 'geometry_msgs/msg/Vector3Stamped'),
              'flight_status': (dji.TOPIC_FLIGHT_STATUS, 'std_msgs/msg/UInt8')}
    zeros = np.zeros(9)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {name: writer.add_connection(topic, msgtype, typestore=store)
                       for name, (topic, msgtype) in topics.items()
                       if with_command or name != 'command'}
        messages = []
        for name, rows in records.items():
            if name not in connections:
                continue
            msgtype = topics[name][1]
            for t, data in rows:
                h, ns = header(t)
                if name == 'command':
                    msg = types[msgtype](header=h, axes=np.array(data, dtype=np.float32),
                                         buttons=np.zeros(0, dtype=np.int32))
                elif name == 'attitude':
                    msg = types[msgtype](header=h, quaternion=Quaternion(*data['quaternion']))
                elif name == 'imu':
                    msg = types[msgtype](
                        header=h, orientation=Quaternion(*data['quaternion']),
                        orientation_covariance=zeros,
                        angular_velocity=Vector3(*data['angular_velocity']),
                        angular_velocity_covariance=zeros,
                        linear_acceleration=Vector3(*data['linear_acceleration']),
                        linear_acceleration_covariance=zeros)
                elif name == 'velocity':
                    msg = types[msgtype](header=h, vector=Vector3(*data['velocity']))
                else:
                    msg = types[msgtype](data=int(data['status'][0]))
                messages.append((ns, name, store.serialize_cdr(msg, msgtype)))
        for ns, name, raw in sorted(messages, key=lambda m: m[0]):
            writer.write(connections[name], ns, raw)
    return path


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write the test logs: two flights with known attitude loops, the bad logs."""
    folder = tmp_path_factory.mktemp('identify')
    first = _flight(FIRST_ORDER, seed=3)
    out = {'first': _write_bag(folder / 'first', first),
           'second': _write_bag(folder / 'second', _flight(SECOND_ORDER, seed=4)),
           'no_command': _write_bag(folder / 'no_command', first, with_command=False),
           'ground': _write_bag(folder / 'ground', _flight(FIRST_ORDER, seed=5, ground=True))}
    # A truncated copy of the first flight's MCAP file (a recording cut off mid-write).
    truncated = folder / 'truncated'
    truncated.mkdir()
    source = next((folder / 'first').glob('*.mcap'))
    data = source.read_bytes()
    (truncated / source.name).write_bytes(data[:len(data) // 2])
    shutil.copy(folder / 'first' / 'metadata.yaml', truncated / 'metadata.yaml')
    out['truncated'] = truncated
    # The same flight as one self-contained MCAP file, as `sil --record` writes it.
    lone = folder / 'lone.mcap'
    shutil.copy(source, lone)
    out['lone'] = lone
    return out


def _close(value, truth, tolerance, what):
    assert abs(value - truth) <= tolerance * truth, f'{what}: {value:.4g} vs {truth:.4g}'


def test_recovers_a_first_order_loop_and_the_thrust_map(bags):
    result = identify_file(bags['first'], options=Options(mass=MASS))
    delay = FIRST_ORDER['attitude.delay'] + TELEMETRY_LATENCY
    for name in ('roll', 'pitch'):
        fit = result['axes'][name]['first_order']
        _close(fit['params']['time_constant'], 0.2, 0.15, f'{name} time constant')
        _close(fit['params']['delay'], delay, 0.15, f'{name} delay')
        assert fit['fit_percent'] > 80.0
        assert fit['ci95']['time_constant'] < 0.05
    assert result['airborne_source'].startswith('flight status')
    yaw = result['axes']['yaw']
    assert yaw['identified'] and yaw['kind'] == 'angle'
    _close(yaw['first_order']['params']['time_constant'], 0.3, 0.15, 'yaw time constant')
    thrust = result['thrust']
    assert thrust['source'] == 'IMU specific force'
    _close(thrust['slope'], realistic_params()['thrust_map.slope'], 0.10, 'thrust-map slope')


def test_recovers_a_second_order_loop(bags):
    result = identify_file(bags['second'], options=Options(mass=MASS))
    delay = SECOND_ORDER['attitude.delay'] + TELEMETRY_LATENCY
    for name in ('roll', 'pitch'):
        fit = result['axes'][name]['second_order']
        _close(fit['params']['natural_frequency'], 9.0, 0.15, f'{name} natural frequency')
        _close(fit['params']['delay'], delay, 0.15, f'{name} delay')
        _close(fit['params']['gain'], 1.0, 0.05, f'{name} gain')
        assert fit['fit_percent'] > 80.0


def test_the_parameter_file_loads_into_the_sim(bags, tmp_path, capsys):
    out = tmp_path / 'vehicle.yaml'
    status = main([str(bags['lone']), '--out', str(out), '--plot', str(tmp_path),
                   '--telemetry-latency', str(TELEMETRY_LATENCY)])
    assert status == 0
    printed = capsys.readouterr().out
    assert 'first order' in printed and 'thrust map' in printed
    data = yaml.safe_load(out.read_text())
    flat = {}

    def flatten(prefix, node):
        for key, value in node.items():
            if isinstance(value, dict):
                flatten(prefix + key + '.', value)
            else:
                flat[prefix + key] = value
    flatten('', data['sim']['ros__parameters'])
    config = config_from_params(realistic_params(flat))
    assert config.attitude_delay == pytest.approx(FIRST_ORDER['attitude.delay'], rel=0.2)
    assert config.channel('attitude').latency == pytest.approx(TELEMETRY_LATENCY)
    # The controller's thrust map: the block for its vehicle file, in the comments.
    assert set(data) == {'sim'}
    lines = out.read_text().splitlines()
    start = lines.index('# -p vehicle:=THAT_FILE:') + 1
    block = yaml.safe_load('\n'.join(line[4:] for line in lines[start:start + 3]))
    assert block['thrust_map']['slope'] == pytest.approx(
        realistic_params()['thrust_map.slope'], rel=0.1)
    assert (tmp_path / 'lone_identified.png').is_file()


@pytest.mark.parametrize('name, reason', [
    ('no_command', 'no command topic'),
    ('ground', 'no airborne part'),
    ('truncated', 'truncated'),
])
def test_bad_logs_give_a_reason(bags, name, reason, capsys):
    with pytest.raises(LogError, match=reason):
        identify_file(bags[name])
    assert main([str(bags[name])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and reason in err and 'Traceback' not in err


def test_the_command_line_refuses_a_bad_log(bags):
    done = subprocess.run([sys.executable, '-m', 'quadrnn_ros', 'identify',
                           str(bags['truncated'])], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'truncated' in lines[0], done.stderr


def test_too_little_excitation(tmp_path):
    records = _flight(FIRST_ORDER, seed=6)
    for i, (t, axes) in enumerate(records['command']):
        records['command'][i] = (t, [0.0, 0.0] + axes[2:])
    path = _write_bag(tmp_path / 'still', records)
    with pytest.raises(LogError, match='too little excitation'):
        identify_file(path)


def _fast_replay(monkeypatch):
    """Replay at 200 Hz physics (the sim's emulations are exact per tick at any rate)."""
    from quadrnn_ros.tools.identify import replay
    monkeypatch.setattr(replay, 'REPLAY_OVERRIDES',
                        dict(replay.REPLAY_OVERRIDES, physics_rate_hz=200.0))
    return replay


def test_sim_models_replay_into_the_log(bags, monkeypatch):
    replay = _fast_replay(monkeypatch)
    result = identify_file(bags['second'], options=Options(mass=MASS))
    truth = dict(SECOND_ORDER)
    fitted = replay.replay(result['_log'], result['_grid'], truth)
    assert fitted['roll'] > 85.0 and fitted['pitch'] > 85.0
    lag = replay.lag_estimate(result['_log'], result['_grid'])
    assert lag['used'] and 0.1 < lag['lag'] < 0.5 and not math.isnan(lag['gain'])


def test_the_validation_section_renders_and_bench_keeps_it(bags, monkeypatch, tmp_path):
    from quadrnn_ros.tools import report
    from quadrnn_ros.tools.bench import runner
    from quadrnn_ros.tools.identify import validate
    replay = _fast_replay(monkeypatch)
    monkeypatch.setattr(replay, 'SIM_MODELS', {'first order': {
        'attitude_emulation': 'first_order'}})
    summary, data = validate.validate_log(str(bags['first']), str(tmp_path), lambda m: None)
    figures = validate.draw(summary, data, str(tmp_path), str(tmp_path))
    assert all((tmp_path / f['link']).is_file() for f in figures)
    section = {'what': 'test', 'logs': [summary], 'failures': [], 'figures': figures,
               'acceptance': validate.acceptance([summary]),
               'tables': validate.tables({'logs': [summary]})}
    text = '\n'.join(validate.section_lines(section))
    first = summary['axes']['roll']['first_order']['params']['time_constant']
    assert validate.TITLE in text and report.fmt(first) in text
    # The fit held to the data notes' short delay is read beside the free one.
    short = summary['short_delay']['roll']
    assert short['time_constant'] > 0.0 and 0.0 < short['fit_percent'] <= 100.0
    assert 'searched only up to 60 ms' in text
    assert [row['model'] for row in section['tables']['sim']] == [
        'first order', 'identified from this log (through the sim)']
    with open(os.path.join(REPO, 'docs', 'results.json'), encoding='utf-8') as stream:
        bench_run = json.load(stream)
    bench_run.pop(validate.SECTION, None)
    assert 'not measured: run `make validate' in report.render(bench_run)
    kept = runner.keep_validated(bench_run, {validate.SECTION: section})
    assert kept[validate.SECTION] is section
    assert text in report.render(kept)
    assert runner.keep_validated(bench_run, None) is bench_run
