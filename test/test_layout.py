"""The package layout: each room imports only the rooms below it, and only nodes/tools use ROS."""

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / 'quadrnn_ros'

#: room -> the rooms it may import from (besides itself).
ALLOWED = {
    'common': set(),
    'control': {'common'},
    # The emulated autopilot can fly the paper's attitude law (control.backstepping).
    'plant': {'common', 'control'},
    'nodes': {'common', 'control', 'plant'},
    'tools': {'common', 'control', 'plant', 'nodes'},
}
ROS_FREE = ('common', 'control', 'plant')


def _imports(path):
    tree = ast.parse(path.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
            if node.module == 'quadrnn_ros':
                yield from (f'quadrnn_ros.{alias.name}' for alias in node.names)


def _modules(room):
    """Return the room's modules, those of its sub-packages included."""
    return sorted((PACKAGE / room).rglob('*.py'))


def _name(path):
    return path.relative_to(PACKAGE).as_posix()


def test_every_module_sits_in_a_room():
    entry = ('__init__.py', '__main__.py')
    loose = sorted(p.name for p in PACKAGE.glob('*.py') if p.name not in entry)
    assert loose == []
    assert sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != '__pycache__'
                  and not p.name.endswith('.egg-info')) == sorted(ALLOWED)


@pytest.mark.parametrize('room', sorted(ALLOWED))
def test_every_folder_of_modules_is_a_package(room):
    # setup.py's find_packages() installs only folders with an __init__.py: modules in any
    # other folder would be checked here but missing from the installed package.
    folders = {path.parent for path in _modules(room)}
    assert sorted(_name(f) for f in folders if not (f / '__init__.py').is_file()) == []


@pytest.mark.parametrize('room', sorted(ALLOWED))
def test_rooms_import_only_the_rooms_below(room):
    offending = []
    for path in _modules(room):
        for name in _imports(path):
            parts = name.split('.')
            if parts[0] == 'quadrnn_ros' and len(parts) > 1 and parts[1] in ALLOWED:
                if parts[1] != room and parts[1] not in ALLOWED[room]:
                    offending.append(f'{_name(path)} imports {name}')
    assert offending == []


@pytest.mark.parametrize('room', ROS_FREE)
def test_the_numpy_rooms_never_import_ros(room):
    ros = ('rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'rosgraph_msgs',
           'builtin_interfaces', 'rcl_interfaces', 'diagnostic_msgs', 'std_srvs')
    offending = [f'{_name(path)} imports {name}' for path in _modules(room)
                 for name in _imports(path) if name.split('.')[0] in ros]
    assert offending == []
