"""The ``machine`` section: the CPU, the versions, the date and the git commit of a run.

The commit is ``$QUADRNN_COMMIT`` when set (a build without git metadata, e.g. a colcon
workspace made from an archive), else ``git rev-parse HEAD`` of the package's folder, else
``'unknown'``.
"""

import datetime
import importlib.metadata
import os
import platform
import subprocess

import numpy as np

from quadrnn_ros.tools.bench.common import PACKAGE_DIR


def _git(*args):
    try:
        done = subprocess.run(['git', *args], cwd=PACKAGE_DIR, capture_output=True, text=True,
                              timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.rstrip('\n')  # keep the leading blanks of `git status --porcelain`


#: Environment variable naming the commit of a copy that is not a git checkout.
COMMIT_VARIABLE = 'QUADRNN_COMMIT'


def commit():
    """Return the commit of the code that runs: $QUADRNN_COMMIT, git's HEAD or 'unknown'."""
    given = os.environ.get(COMMIT_VARIABLE, '').strip()
    return given or _git('rev-parse', 'HEAD') or 'unknown'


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
        'commit': commit(),
        'load_average_1min_at_start': os.getloadavg()[0],
        'commit_dirty': bool(dirty),
        'dirty_files': dirty,
    }
