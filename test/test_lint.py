"""The ament lint checks a Jazzy package carries: flake8 and pep257, run through pytest.

On a ROS 2 machine ``colcon test`` runs these with ament_flake8 and ament_pep257 (the
package.xml test dependencies) when they are installed; in the venv the same checks run with
the pinned flake8 (ament_flake8's settings are in setup.cfg) and pydocstyle.
"""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PATHS = ['setup.py', 'quadrnn_ros', 'launch', 'test']
# The pep257 convention with missing docstrings tolerated, as in ament_python's package template.
PEP257_ADD_IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107'


def _ament(module):
    try:
        return __import__(f'{module}.main', fromlist=['main_with_errors'])
    except ImportError:
        return None


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    ament = _ament('ament_flake8')
    if ament is not None:
        rc, errors = ament.main_with_errors(argv=[str(ROOT / p) for p in PATHS])
        assert rc == 0, f'{len(errors)} flake8 error(s):\n' + '\n'.join(errors)
        return
    result = subprocess.run([sys.executable, '-m', 'flake8', *PATHS], cwd=ROOT,
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    ament = _ament('ament_pep257')
    if ament is not None:
        argv = ['--add-ignore', PEP257_ADD_IGNORE, *(str(ROOT / p) for p in PATHS)]
        assert ament.main(argv=argv) == 0
        return
    result = subprocess.run([sys.executable, '-m', 'pydocstyle', '--convention=pep257',
                             f'--add-ignore={PEP257_ADD_IGNORE}', *PATHS], cwd=ROOT,
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
