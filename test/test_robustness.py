"""Tests of the robustness matrix: the ROS-free loop, the limit-cycle detector, the summary."""

import json
import math
import pathlib

import numpy as np
import pytest
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.trajectory import Lemniscate
from quadrnn_ros.control.backstepping import PositionBackstepping, PositionGains
from quadrnn_ros.control.contract import Limits
from quadrnn_ros.plant import presets
from quadrnn_ros.tools import flight, robustness
from quadrnn_ros.tools.bench import matrix as bench_matrix
from quadrnn_ros.tools.cli import json_safe
from quadrnn_ros.tools.metrics import limit_cycle

RATE = 50.0


def _ticks(duration=30.0):
    return np.arange(1, int(duration * RATE) + 1) / RATE


def _lemniscate_tilt(time, period=20.0):
    """Small-angle tilt (roll, pitch) [rad] that flying the lemniscate at yaw 0 needs."""
    path = Lemniscate(period=period, start_time=2.0, ramp_time=5.0)
    accel = np.array([path.sample(t).acceleration for t in time])
    return np.column_stack([-accel[:, 1] / 9.81, accel[:, 0] / 9.81])


# -- the loop against the lockstep SIL ---------------------------------------------------------
def test_loop_flies_like_the_lockstep_sil():
    """Same case, same seed: the per-tick errors of the loop and of the SIL agree to 1 mm.

    Both fly the same supervisor on the same autopilot with the same telemetry (latency, noise,
    wind), and the loop rounds times and stamps to whole nanoseconds as the messages do, so
    with the same inputs they compute the same floats (runs agree bit for bit over the first
    ticks). What differs is when a message reaches the controller in the SIL's executor: the
    trajectory node's reference of a tick may come after the controller's tick (which then
    extrapolates the previous one over 20 ms without its jerk), and the executor's order of
    callbacks can change from run to run. Each such event moves the command by micro-units; the
    closed loop carries them along as millimetre-size differences over these 6 s (the largest
    seen: 0.2 mm with the paper's rates, 1.8 mm with the error-trained observer at its slow
    rates). The residual-trained observer learns from every IMU sample at 6 1/s, so which of
    the two 100 Hz samples is the latest at a tick, which the executor's order decides, moves
    its weights each tick: 7 and 16 mm in two runs. 3 cm is about twice that, and less than
    the errors themselves.
    """
    from quadrnn_ros.tools import sil
    config = {'sim': {'telemetry.latency': 0.03, 'local_position.noise': 0.02,
                      'wind.speed': 5.0}}
    ros = sil.fly(config, duration=6.0, seed=3)   # the SIL's default plant: the realistic one
    loop = flight.fly(sim=presets.realistic_params(config['sim']), duration=6.0, seed=3,
                      controller_file='controller.yaml')
    sil_error = dict(zip(np.round(ros.time, 6), ros.position - ros.ref_position))
    loop_error = dict(zip(np.round(loop.time, 6), loop.position - loop.ref_position))
    common = sorted(set(sil_error) & set(loop_error))
    assert len(common) >= 295 and common[-1] == pytest.approx(6.0)
    difference = np.array([sil_error[k] - loop_error[k] for k in common])
    assert np.abs(difference).max() < 3e-2
    # The case is not trivial: the errors are centimetres (z: 10 cm at engagement).
    assert np.abs(np.array([loop_error[k] for k in common])).max() > 0.05


def test_the_loop_records_the_position_sensor_error_of_each_tick():
    # Noise off on a moving vehicle: measured minus true is zero at the sample's own instant
    # (a sample paired with another tick's truth would be off by the speed x 20 ms: up to 1 cm
    # in these 8 s of ramping up the lemniscate).
    sim = {'attitude_emulation': 'first_order', 'wind.turbulence': 0.0,
           'physics_rate_hz': 500.0, 'telemetry.latency': 0.03}
    clean = flight.fly(sim=sim, duration=8.0, seed=1)
    noted = np.isfinite(clean.position_noise).all(axis=1)
    assert noted.mean() > 0.95  # one local_position sample per 50 Hz tick
    assert np.abs(clean.position_noise[noted]).max() < 1e-9
    assert np.abs(np.diff(clean.position[noted], axis=0)).max() > 0.005  # it moved
    # Noise on: the recorded error is the sensor's, of the configured size.
    noisy = flight.fly(sim=dict(sim, **{'local_position.noise': 0.05,
                                        'local_position.noise_correlation_time': 0.0}),
                       duration=8.0, seed=1)
    error = noisy.position_noise[np.isfinite(noisy.position_noise).all(axis=1)]
    assert np.std(error, axis=0) == pytest.approx([0.05] * 3, rel=0.15)
    metrics = robustness.flight_metrics(noisy)
    assert np.all(np.array(metrics['position_noise_max_m']) > 0.1)


# -- limit-cycle detector ----------------------------------------------------------------------
def test_limit_cycle_detects_a_sustained_tilt_oscillation():
    time = _ticks()
    rng = np.random.default_rng(0)
    tilt = _lemniscate_tilt(time) + rng.normal(0.0, math.radians(0.3), (len(time), 2))
    tilt[:, 0] += math.radians(2.0) * np.sin(2.0 * math.pi * 1.3 * time)
    found = limit_cycle(time, tilt, start=5.0)
    assert found['detected']
    assert found['frequency_hz'] == pytest.approx(1.3, abs=0.1)
    assert found['amplitude_deg'] == pytest.approx(2.0, rel=0.15)


def test_limit_cycle_ignores_the_lemniscate_noise_and_a_decaying_transient():
    time = _ticks()
    clean = _lemniscate_tilt(time, period=10.0)
    assert math.degrees(np.abs(clean).max()) > 5.0     # a real tilt, well above the threshold
    assert not limit_cycle(time, clean, start=5.0)['detected']
    rng = np.random.default_rng(1)
    noisy = clean + rng.normal(0.0, math.radians(1.5), clean.shape)
    assert not limit_cycle(time, noisy, start=5.0)['detected']
    ringing = clean.copy()
    ringing[:, 1] += math.radians(5.0) * np.exp(-(time - 5.0) / 2.0) * np.sin(
        2.0 * math.pi * 1.0 * time)
    assert not limit_cycle(time, ringing, start=5.0)['detected']


def test_limit_cycle_not_found_on_a_clean_flight():
    record = flight.fly(sim={'physics_rate_hz': 500.0, 'wind.turbulence': 0.0}, duration=20.0)
    assert np.abs(record.tilt_command).max() > math.radians(3.0)   # it flew the lemniscate
    found = limit_cycle(record.time, record.tilt_command, start=5.0)
    assert not found['detected'] and found['amplitude_deg'] < 0.2


# -- the matrix: JSON layout and summary logic -------------------------------------------------
def _tiny_plant(settings):
    return {'attitude_emulation': 'first_order', 'wind.speed': settings['wind'],
            'wind.turbulence': 0.0, 'physics_rate_hz': 500.0}


def test_tiny_matrix_layout_and_summary():
    cells = [{'grid': 'B', 'trajectory': 'lemniscate_20s', 'wind': 0.0},
             {'grid': 'B', 'trajectory': 'circle_8s', 'wind': 2.85}]
    result = robustness.execute(cells, ['classical', 'pid'], jobs=1, duration=8.0,
                                sim_overrides=_tiny_plant)
    text = json.dumps(json_safe(result))
    data = json.loads(text)
    assert set(data) == {'cells', 'wall_s', 'summary', 'design'} and len(data['cells']) == 2
    # Every parameter each entry flew, from the real-drone file with the matrix's changes.
    assert set(data['design']) == {'classical', 'pid'}
    assert data['design']['pid']['controller'] == 'pid'
    assert data['design']['classical']['model_error'] == robustness.MODEL_ERROR
    assert data['design']['classical']['k1'] == robustness.designs(['rnn'])['rnn']['k1']
    for cell, settings in zip(data['cells'], cells):
        assert cell['settings'] == settings
        assert set(cell['controllers']) == {'classical', 'pid'}
        for metrics in cell['controllers'].values():
            assert len(metrics['max_error_m']) == 3 and len(metrics['rms_error_m']) == 3
            assert all(r <= m for r, m in zip(metrics['rms_error_m'], metrics['max_error_m']))
            assert isinstance(metrics['diverged'], bool)
            assert isinstance(metrics['limit_cycle'], bool)
            assert 0.0 <= metrics['saturated_fraction'] <= 1.0
            assert metrics['weights_max_abs'] == 0.0
            assert metrics['flown_s'] == pytest.approx(8.0)
    # The classical law sags under the 20 % mass error; pid integrates it away.
    z_classical = [c['controllers']['classical']['max_error_m'][2] for c in data['cells']]
    z_pid = [c['controllers']['pid']['max_error_m'][2] for c in data['cells']]
    assert min(z_classical) > 0.2 and max(z_pid) < min(z_classical)
    summary = data['summary']
    assert summary['flights'] == 4
    for name in ('classical', 'pid'):
        entry = summary['controllers'][name]
        assert entry['cells'] == 2 and entry['diverged'] == len(entry['diverged_cells'])
        worst = max(max(c['controllers'][name]['max_error_m']) for c in data['cells'])
        assert entry['worst_max_error_m'] == pytest.approx(worst)
    # rnn was not flown: no acceptance verdict on any cell.
    assert summary['acceptance']['failing_cells'] == []


def _result(max_error, diverged=False, cycle=False, saturated=0.0):
    return {'max_error_m': list(max_error), 'diverged': diverged, 'limit_cycle': cycle,
            'saturated_fraction': saturated}


def test_acceptance_conditions():
    cells = [
        # 0: within half of classical and within 1 cm of pid: passes.
        {'controllers': {'rnn': _result([0.02, 0.02, 0.02]),
                         'classical': _result([0.1, 0.1, 0.1]),
                         'pid': _result([0.015, 0.015, 0.015])}},
        # 1: more than half of classical on y (classical not saturated), 2 cm above pid.
        {'controllers': {'rnn': _result([0.02, 0.06, 0.02]),
                         'classical': _result([0.1, 0.1, 0.1]),
                         'pid': _result([0.04, 0.04, 0.04])}},
        # 2: classical saturates, so its ratio does not count; pid is beaten.
        {'controllers': {'rnn': _result([0.3, 0.3, 0.3]),
                         'classical': _result([0.2, 0.2, 0.2], saturated=0.1),
                         'pid': _result([0.5, 0.5, 0.5])}},
        # 3: a limit cycle fails even with small errors.
        {'controllers': {'rnn': _result([0.01] * 3, cycle=True),
                         'classical': _result([0.1] * 3), 'pid': _result([0.1] * 3)}},
        # 4: everyone diverges: failing, but excludable.
        {'controllers': {'rnn': _result([3.0] * 3, diverged=True),
                         'classical': _result([3.0] * 3, diverged=True),
                         'pid': _result([3.0] * 3, diverged=True)}},
    ]
    check = robustness.acceptance(cells)
    failing = {entry['cell']: entry for entry in check['failing_cells']}
    assert sorted(failing) == [1, 3, 4]
    assert len(failing[1]['reasons']) == 2
    assert failing[3]['reasons'] == ['limit_cycle']
    assert failing[4]['excludable'] and check['excludable_cells'] == [4]
    assert not check['passed']
    assert robustness.acceptance(cells[:1] + cells[2:3] + cells[4:])['passed']


def test_acceptance_with_the_sensor_error_as_a_floor():
    def cell(rnn, classical, pid, noise):
        mine = dict(_result(rnn), position_noise_max_m=list(noise))
        return {'controllers': {'rnn': mine, 'classical': _result(classical),
                                'pid': _result(pid)}}

    cells = [
        # 0: above half of classical and pid + 1 cm on y, but within the sensor's own error.
        cell([0.02, 0.06, 0.02], [0.1] * 3, [0.04] * 3, [0.07] * 3),
        # 1: the same errors with a finer sensor: fails both bars, as strictly.
        cell([0.02, 0.06, 0.02], [0.1] * 3, [0.04] * 3, [0.03] * 3),
        # 2: no sensor figure (an older matrix): read strictly.
        {'controllers': {'rnn': _result([0.02, 0.06, 0.02]), 'classical': _result([0.1] * 3),
                         'pid': _result([0.04] * 3)}},
        # 3: within the floor, but a limit cycle still fails.
        {'controllers': {'rnn': dict(_result([0.01] * 3, cycle=True),
                                     position_noise_max_m=[0.07] * 3),
                         'classical': _result([0.1] * 3), 'pid': _result([0.1] * 3)}},
    ]
    strict = robustness.acceptance(cells)
    floor = robustness.acceptance(cells, noise_floor=True)
    assert [f['cell'] for f in strict['failing_cells']] == [0, 1, 2, 3]
    assert not strict['noise_floor'] and floor['noise_floor']
    failing = {f['cell']: f['reasons'] for f in floor['failing_cells']}
    assert sorted(failing) == [1, 2, 3] and len(failing[1]) == 2
    assert failing[3] == ['limit_cycle']
    summary = robustness.summarise(cells)
    assert summary['acceptance'] == strict and summary['acceptance_noise_floor'] == floor


def test_controller_table_builds_every_variant():
    from quadrnn_ros.nodes.controller_params import build_supervisor_config
    tasks, index = robustness.flight_tasks(
        [{'grid': 'B', 'trajectory': 'lemniscate_20s', 'wind': 0.0}],
        list(robustness.CONTROLLERS), sim_overrides=_tiny_plant)
    configs = {name: build_supervisor_config(flight.controller_values(
        tasks[index[(0, name)]]['controller'], robustness.BASE_FILE))
        for name in robustness.CONTROLLERS}
    assert configs['classical_integral'].gains.ki == (robustness.CLASSICAL_KI,) * 3
    # delta_only: the default's structure with its network frozen at zero.
    assert configs['delta_only'].rnn.eta_v == 0.0 and configs['delta_only'].rnn.eta_delta > 0
    assert configs['delta_only'].rnn.zero_output_init
    assert configs['delta_only'].observer_training == 'residual'
    assert configs['rnn_only'].rnn.eta_delta == 0.0 and configs['rnn_only'].rnn.eta_v > 0
    # The default learns from the residual with integral action on x, y; the paper-structured
    # observer (the previous default and the paper's rates) from e2 without either.
    assert configs['rnn'].observer_training == 'residual'
    assert configs['rnn'].gains.ki == (1.0, 1.0, 0.0)
    for name in ('rnn_error', 'rnn_delta'):
        assert configs[name].observer_training == 'error'
        assert configs[name].gains.ki == (0.0, 0.0, 0.0)
    assert configs['rnn_error'].rnn.eta_v == 0.3
    for name in ('classical', 'classical_thrust_estimate'):
        assert configs[name].gains.ki == (0.0, 0.0, 0.0)
    assert configs['pid'].controller == 'pid'
    # Classical is the paper's law; the shipped supervisor's thrust estimate is a row apart.
    assert configs['classical'].thrust_estimate_time_constant == 0.0
    assert configs['no_thrust_estimate'].thrust_estimate_time_constant == 0.0
    assert configs['classical_thrust_estimate'].controller == 'classical'
    assert configs['classical_thrust_estimate'].thrust_estimate_time_constant > 0.0
    assert configs['rnn'].thrust_estimate_time_constant > 0.0
    # The paper's rates as first shipped differ from the default; identical sets fly once.
    assert configs['rnn_delta'].rnn.eta_v == 5.0 and configs['rnn'].rnn.eta_v == 6.0
    assert index[(0, 'rnn')] != index[(0, 'rnn_delta')] and len(tasks) == 12
    # The attitude-lag schedule is on in the default, off in the paper's rates.
    assert configs['rnn'].adaptation_lag_reference > 0.0
    assert configs['rnn_delta'].adaptation_lag_reference == 0.0
    # The phase lead on the feedback is in the default (x, y), not in the paper's laws.
    assert configs['rnn'].gains.lead_time == (0.4, 0.4, 0.0)
    for name in ('classical', 'no_lead', 'rnn_delta'):
        assert configs[name].gains.lead_time == (0.0, 0.0, 0.0)
    assert configs['classical_thrust_estimate'].gains.lead_time == configs['rnn'].gains.lead_time
    # The lead on the reference jerk is in the default, not in the paper's laws nor in its own
    # ablation row; the ablations of the phase lead keep it.
    assert configs['rnn'].reference_lead_rate > 0.0
    for name in ('classical', 'rnn_delta', 'no_reference_lead'):
        assert configs[name].reference_lead_rate == 0.0
    assert configs['no_lead'].reference_lead_rate == configs['rnn'].reference_lead_rate
    assert len(robustness.grid_a()) == 75 and len(robustness.grid_b()) == 12
    eth = [cell for cell in robustness.grid_a() if cell['natural_frequency'] == 7.07]
    assert [cell['wind'] for cell in eth] == list(robustness.WINDS)
    assert all(cell['delay'] == 0.04 and cell['rotor_drag'] for cell in eth)
    worst = {'natural_frequency': 5.0, 'delay': 0.04, 'motor_time_constant': 0.05,
             'rotor_drag': True, 'wind': 5.0}
    assert any(worst.items() <= cell.items() for cell in robustness.quick_cells())


def test_plant_parameters_apply_the_cell_on_the_preset():
    from quadrnn_ros.plant import presets
    cell = {'grid': 'A', 'trajectory': 'lemniscate_20s', 'natural_frequency': 5.0,
            'delay': 0.04, 'motor_time_constant': 0.0, 'rotor_drag': False, 'wind': 5.0}
    params = robustness.plant_parameters(cell)
    assert params['attitude.natural_frequency'][:2] == [5.0, 5.0]
    assert params['attitude.delay'] == 0.04 and params['motor.time_constant'] == 0.0
    assert params['drag.rotor_coefficient'] == 0.0 and params['wind.speed'] == 5.0
    assert params['telemetry.latency'] == presets.REALISTIC_M100['telemetry.latency']
    on = robustness.plant_parameters({**cell, 'rotor_drag': True})
    assert on['drag.rotor_coefficient'] == presets.REALISTIC_M100['drag.rotor_coefficient'] > 0


def test_exact_position_turns_only_the_gnss_error_off():
    cell = robustness.grid_a()[0]
    noisy = robustness.plant_parameters(cell)
    exact = robustness.plant_parameters(cell, exact_position=True)
    assert noisy['local_position.noise'] > 0.0 and exact['local_position.noise'] == 0.0
    assert {k: v for k, v in exact.items() if k != 'local_position.noise'} == \
        {k: v for k, v in noisy.items() if k != 'local_position.noise'}
    # Flown: the recorded sensor error is zero without it and centimetres with it, and the
    # table says how the matrix was flown.
    runs = {flag: robustness.execute([cell], ['rnn'], duration=8.0, exact_position=flag)
            for flag in (False, True)}
    sensor = {flag: run['cells'][0]['controllers']['rnn']['position_noise_max_m']
              for flag, run in runs.items()}
    assert max(sensor[True]) < 1e-9 < 0.01 < min(sensor[False])
    assert runs[True]['summary']['exact_position'] is True
    assert runs[False]['summary']['exact_position'] is False
    assert 'GNSS position error off' in robustness.table(runs[True])
    assert 'GNSS position error off' not in robustness.table(runs[False])


def test_committed_exact_position_matrix_is_todays():
    # docs/robustness.md quotes this file: it must hold today's cells, flown with today's
    # parameters of its controllers, without the GNSS error.
    root = pathlib.Path(__file__).resolve().parent.parent
    with open(root / 'docs' / 'robustness_exact_position.json', encoding='utf-8') as stream:
        committed = json.load(stream)
    assert bench_matrix._matrix_is_current(committed, robustness,
                                           ['rnn', 'classical_integral', 'pid'])
    assert committed['summary']['exact_position'] is True
    assert all(max(c['controllers']['rnn']['position_noise_max_m']) == 0.0
               for c in committed['cells'])


def test_cli_refuses_an_unknown_controller(capsys):
    with pytest.raises(SystemExit) as stop:
        robustness.main(['--controllers', 'rnn,lqr'])
    assert stop.value.code == 2 and 'lqr' in capsys.readouterr().err


def test_sim_settings_apply_in_every_cell_and_are_recorded(capsys):
    cell = robustness.grid_a()[5]
    quiet = robustness.plant_parameters(cell, sim_set={'imu.accel_noise': 0.0})
    assert quiet['imu.accel_noise'] == 0.0
    assert robustness.plant_parameters(cell)['imu.accel_noise'] > 0.0
    run = robustness.execute([cell], ['classical_integral'], duration=2.0,
                             sim_set={'imu.accel_noise': 0.0})
    assert run['summary']['sim_set'] == {'imu.accel_noise': 0.0}
    assert 'imu.accel_noise = 0.0 (--sim)' in robustness.table(run)
    for bad, reason in (['--sim', 'imu.accel_noise'], 'NAME=VALUE'), \
            (['--sim', 'imu.no_such=1'], 'imu.no_such'), \
            (['--sim', 'imu.accel_noise=-1'], 'imu.accel_noise'):
        with pytest.raises(SystemExit) as stop:
            robustness.main(bad)
        assert stop.value.code == 2 and reason in capsys.readouterr().err, bad


def test_the_true_force_probe_is_what_the_plant_adds_beyond_thrust_and_gravity():
    from quadrnn_ros.common.rotations import thrust_direction
    from quadrnn_ros.plant.autopilot import Autopilot
    from quadrnn_ros.plant.autopilot_config import config_from_params
    from quadrnn_ros.tools.flight import true_force_reference
    vehicle = Autopilot(config_from_params(presets.realistic_params(
        {'wind.speed': 5.0, 'wind.turbulence': 0.0, 'physics_rate_hz': 500.0})))
    vehicle.step_ticks(50)
    external = vehicle.external_acceleration()
    x, u = vehicle.state, vehicle.applied_inputs
    accel = vehicle.model.derivative(x.to_vector(), u, 0.0, vehicle.wind_velocity,
                                     speed_sum=vehicle._speed_sum)[3:6]
    thrust = u[0] / vehicle.model.mass * np.asarray(thrust_direction(*x.euler))
    gravity = [0.0, 0.0, vehicle.plant.gravity]
    np.testing.assert_allclose(accel, thrust + external - gravity, atol=1e-6)
    # In 5 m/s towards south-west the hovering vehicle is pushed that way.
    assert external[0] < -0.05 and external[1] < -0.05
    # Fed forward: the reference's acceleration less what the law's model does not explain.
    nominal = load_vehicle('m100')
    sent = true_force_reference(Lemniscate().sample(0.0), vehicle, nominal)
    modelled = -np.asarray(nominal.damping_translational) * x.velocity / nominal.mass
    np.testing.assert_allclose(sent.acceleration[:2], Lemniscate().sample(0.0).acceleration[:2]
                               - (external - modelled)[:2], atol=1e-12)
    assert robustness.designs(['true_force'])['true_force']['probe'] == 'true_force'
    run = robustness.execute([robustness.grid_a()[4]], ['classical_integral', 'true_force'],
                             duration=6.0, exact_position=True)
    flown = run['cells'][0]['controllers']
    assert flown['true_force']['max_error_m'] != flown['classical_integral']['max_error_m']


# -- the integral option of the classical law --------------------------------------------------
def _hover_sag(ki, thrust_estimate=0.0):
    record = flight.fly(sim={'attitude_emulation': 'first_order', 'wind.speed': 0.0,
                             'wind.turbulence': 0.0, 'physics_rate_hz': 500.0},
                        controller={'controller': 'classical', 'ki': [ki] * 3,
                                    'model_error': -0.2,
                                    'expert.thrust_estimate_time_constant': thrust_estimate},
                        trajectory={'shape': 'hover'}, duration=14.0)
    late = record.time >= 10.0
    return float(np.mean((record.position - record.ref_position)[late, 2]))


def test_classical_integral_removes_the_mass_error_sag():
    """Classical at hover with the nominal mass 20 % low: e_z = -(m / m_n - 1) g / (K1 K2 + 1).

    With K1 = 2, K2 = 3 /s that is -0.25 * 9.81 / 7 = -35 cm; the integral (Ki = 1 /s^2) drives
    it to zero, and so does the supervisor's thrust estimate from the IMU without any integral.
    """
    expected = -(1.0 / 0.8 - 1.0) * 9.81 / (2.0 * 3.0 + 1.0)
    assert _hover_sag(0.0) == pytest.approx(expected, rel=0.05)
    assert abs(_hover_sag(1.0)) < 0.01
    assert abs(_hover_sag(0.0, thrust_estimate=0.2)) < 0.01


def test_integral_clamp_and_freeze_under_saturation():
    nominal = load_vehicle('m100')
    law = PositionBackstepping(nominal, PositionGains(k1=2.0, k2=3.0, ki=1.0,
                                                      integral_limit=0.5),
                               Limits.for_vehicle(nominal))
    zero = np.zeros(3)
    for _ in range(200):   # 4 s at 1 m error: Ki * integral would reach 4 m/s
        cmd = law.update(0.02, np.array([0.0, 0.0, 1.0]), zero, np.array([0.0, 0.0, 0.8]),
                         zero, zero, 0.0)
        assert not cmd.saturated
    assert law.integral[2] == pytest.approx(0.5) and law.integral[0] == 0.0
    law.reset()
    assert np.all(law.integral == 0.0)
    before = law.integral.copy()
    cmd = law.update(0.02, np.array([20.0, 0.0, 2.0]), zero, np.array([0.0, 0.0, 2.0]), zero,
                     zero, 0.0)
    assert cmd.saturated and np.all(law.integral == before)
    with pytest.raises(ValueError, match='ki'):
        PositionGains(ki=-1.0)
    with pytest.raises(ValueError, match='integral_limit'):
        PositionGains(integral_limit=0.0)


# -- the default controller on the quick subset ---------------------------------------------------
@pytest.mark.slow
def test_quick_matrix_default_never_diverges_or_limit_cycles_and_beats_classical_in_wind():
    """The shipped real-drone design on the quick subset (the worst corners included).

    Stability: no divergence, no limit cycle in any cell. Quality where the evidence supports a
    claim: in every cell with wind, the default's largest per-axis max error is at most half of
    classical's with the same gains; and read against the position sensor's own error, it is
    nowhere worse than pid's + 1 cm on any axis (measured on the full matrix: the closest cell
    of this subset, 5 rad/s with 40 ms of delay in 2.85 m/s, 7.8 cm on y against pid's 7.3).
    (The full acceptance check is reported, not asserted: docs/results.md lists the cells where
    its 0.5 x classical bar fails without wind, and why.)
    """
    cells = robustness.quick_cells()
    result = robustness.execute(cells, ['rnn', 'classical', 'pid'], jobs=2)
    for cell in result['cells']:
        mine, classical = cell['controllers']['rnn'], cell['controllers']['classical']
        label = robustness._label(cell['settings'])
        assert not mine['diverged'] and not mine['limit_cycle'], label
        assert mine['weights_max_abs'] < robustness_weight_bound(), label
        if cell['settings']['wind'] > 0.0:
            assert max(mine['max_error_m']) <= 0.5 * max(classical['max_error_m']), label
    verdict = robustness.acceptance(result['cells'], noise_floor=True)
    pid_failures = [f for f in verdict['failing_cells']
                    if any('pid' in reason for reason in f['reasons'])]
    assert not pid_failures, pid_failures


def robustness_weight_bound():
    from quadrnn_ros.tools.flight import controller_values
    return controller_values({}, robustness.BASE_FILE)['expert.rnn.weight_bound']
