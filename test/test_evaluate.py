"""The ``evaluate`` command on short runs: table, JSON, figures, progress and bad arguments."""

import json
import math
import os
import subprocess
import sys

import pytest

from quadrnn_ros.tools.evaluate import JSON_KEYS, main, selected_controllers

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _check_record(record, scenario, controller, duration):
    for key in JSON_KEYS + ('seed', 'wall_time_s'):
        assert key in record, key
    assert record['scenario'] == scenario
    assert record['controller'] == controller
    assert record['duration_s'] == pytest.approx(duration)
    for key in ('rms_error_m', 'max_error_m', 'steady_rms_error_m'):
        assert len(record[key]) == 3 and all(math.isfinite(v) and v >= 0 for v in record[key])
    assert len(record['u_rms']) == 4 and all(math.isfinite(v) for v in record['u_rms'])
    assert math.isfinite(record['yaw_rms_error_rad'])
    assert record['diverged'] is False
    assert record['wall_time_s'] > 0.0


def _check_pngs(folder, names):
    for name in names:
        path = os.path.join(folder, name)
        assert os.path.isfile(path), path
        with open(path, 'rb') as stream:
            assert stream.read(8) == PNG_MAGIC
        assert os.path.getsize(path) > 10_000       # a drawn figure, not an empty canvas


def test_regulation_all_controllers_writes_json_list_and_figures(tmp_path, capsys):
    out_json = tmp_path / 'reg.json'
    out_dir = tmp_path / 'figures'
    status = main(['regulation', '--controller', 'all', '--duration', '2', '--seed', '3',
                   '--json', str(out_json), '--plot', str(out_dir)])
    assert status == 0
    captured = capsys.readouterr()
    data = json.loads(out_json.read_text())
    assert isinstance(data, list)
    assert [r['controller'] for r in data] == ['rnn', 'classical', 'pid']
    for record in data:
        _check_record(record, 'regulation', record['controller'], 2.0)
        assert record['seed'] == 3
    assert data[0]['weights_max_abs'] > 0.0 and data[2]['weights_max_abs'] == 0.0
    # The table names every controller and every metric; progress went to stderr.
    for word in ('rnn', 'classical', 'pid', 'steady RMS', 'max |weight|', 'diverged',
                 'rnn / pid RMS-error norm'):
        assert word in captured.out
    assert 'regulation pid: 100 %' in captured.err
    _check_pngs(out_dir, ['regulation_states.png', 'regulation_inputs.png',
                          'regulation_weights.png', 'regulation_output_weights.png'])


def test_lemniscate_one_controller_writes_one_object(tmp_path, capsys):
    out_json = tmp_path / 'deep' / 'lem.json'
    out_dir = tmp_path / 'lem'
    status = main(['lemniscate', '--duration', '2', '--json', str(out_json), '--plot',
                   str(out_dir), '--quiet'])
    assert status == 0
    assert capsys.readouterr().err == ''
    record = json.loads(out_json.read_text())
    assert isinstance(record, dict)
    _check_record(record, 'lemniscate', 'rnn', 2.0)
    _check_pngs(out_dir, ['lemniscate_path3d.png', 'lemniscate_euler_errors.png',
                          'lemniscate_inputs.png', 'lemniscate_weights.png',
                          'lemniscate_output_weights.png', 'lemniscate_position_errors.png'])


def test_non_adaptive_runs_draw_no_weight_figure(tmp_path):
    status = main(['regulation', '--controller', 'pid', '--controller', 'classical',
                   '--duration', '1', '--plot', str(tmp_path), '--quiet'])
    assert status == 0
    assert sorted(os.listdir(tmp_path)) == ['regulation_inputs.png', 'regulation_states.png']


def test_controller_selection_order_and_dedupe():
    assert selected_controllers(None) == ['rnn']
    assert selected_controllers(['pid', 'all']) == ['pid', 'rnn', 'classical']
    assert selected_controllers(['classical', 'classical']) == ['classical']


@pytest.mark.parametrize('argv, message', [
    (['hover'], 'invalid choice'),
    (['regulation', '--controller', 'lqr'], 'invalid choice'),
    (['regulation', '--duration', '-1'], 'must be a finite number > 0'),
    (['regulation', '--duration', 'nan'], 'must be a finite number > 0'),
    (['regulation', '--duration', 'long'], 'not a number'),
    (['regulation', '--seed', '-2'], 'must be >= 0'),
    ([], 'the following arguments are required: scenario'),
])
def test_bad_arguments_exit_2_with_a_clear_message(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_unwritable_json_path_fails_cleanly(tmp_path, capsys):
    blocker = tmp_path / 'file'
    blocker.write_text('not a folder')
    status = main(['regulation', '--controller', 'pid', '--duration', '0.5', '--quiet',
                   '--json', str(blocker / 'x.json')])
    assert status == 1
    assert 'cannot write' in capsys.readouterr().err


def test_command_line_through_the_dispatcher(tmp_path):
    out_json = tmp_path / 'pid.json'
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(__file__)))
    done = subprocess.run([sys.executable, '-m', 'quadrnn_ros', 'evaluate', 'lemniscate',
                           '--controller', 'pid', '--duration', '1', '--json', str(out_json)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert 'lemniscate pid: 100 %' in done.stderr
    _check_record(json.loads(out_json.read_text()), 'lemniscate', 'pid', 1.0)
    bad = subprocess.run([sys.executable, '-m', 'quadrnn_ros', 'evaluate', 'regulation',
                          '--duration', '0'], capture_output=True, text=True, timeout=60,
                         env=env)
    assert bad.returncode == 2
    assert '--duration' in bad.stderr
