"""The controller's defaults live once: the node's parameter table is the real-drone file."""

import pathlib

import pytest
from quadrnn_ros.nodes import controller_node
from quadrnn_ros.tools.flight import flatten
import yaml

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config'


def _parameters(name):
    data = yaml.safe_load((CONFIG / name).read_text(encoding='utf-8'))
    return flatten(data['controller']['ros__parameters'])


def test_the_real_drone_file_is_the_node_defaults():
    values = _parameters('controller_m100.yaml')
    differing = {name: (controller_node.PARAMETERS[name][0], value)
                 for name, value in values.items()
                 if controller_node.PARAMETERS[name][0] != value}
    assert differing == {}


@pytest.mark.parametrize('name', ['controller.yaml', 'controller_m100.yaml'])
def test_every_controller_file_names_known_parameters_of_the_right_type(name):
    for key, value in _parameters(name).items():
        assert key in controller_node.PARAMETERS, key
        default = controller_node.PARAMETERS[key][0]
        assert isinstance(value, type(default)) or (
            isinstance(default, float) and isinstance(value, int)), key


def test_the_sil_file_flies_the_validated_design_and_differs_only_where_it_says():
    # One design for the SIL, the drone and the robustness matrix: only the nominal model
    # (20 % light in the SIL studies) and the auto-enable differ.
    sil, drone = _parameters('controller.yaml'), _parameters('controller_m100.yaml')
    assert set(sil) == set(drone)
    assert {key for key in sil if sil[key] != drone[key]} == {'model_error', 'auto_enable'}


def test_the_realistic_plant_file_is_the_preset_and_the_sil_default():
    from quadrnn_ros.plant.presets import REALISTIC_M100
    from quadrnn_ros.tools import sil
    data = yaml.safe_load((CONFIG / 'sil_realistic.yaml').read_text(encoding='utf-8'))
    assert set(data) == {'sim'}
    assert flatten(data['sim']['ros__parameters']) == REALISTIC_M100
    assert sil.DEFAULT_PLANT == 'realistic'
    assert [pathlib.Path(p).name for p in sil._package_params_files('sim')] == [
        'sim.yaml', 'sil_realistic.yaml']
    assert [pathlib.Path(p).name for p in sil._package_params_files('sim', 'ideal')] == [
        'sim.yaml']
    assert [pathlib.Path(p).name for p in sil._package_params_files('controller')] == [
        'controller.yaml']
    with pytest.raises(ValueError, match='plant must be one of'):
        sil._package_params_files('sim', 'kind')


def test_the_controller_parameter_table_in_the_docs_matches_the_node():
    """docs/interfaces.md lists every controller parameter with the node's default."""
    import re
    text = (CONFIG.parent / 'docs' / 'interfaces.md').read_text(encoding='utf-8')
    start = text.index('| name | default | range | read-only | description |')
    rows = {}
    for line in text[start:text.index('\n\n', start)].split('\n')[2:]:
        match = re.match(r'\| `([^`]+)` \| `([^`]*)`', line)
        rows[match.group(1)] = match.group(2)
    assert set(rows) == set(controller_node.PARAMETERS)
    for name, (default, *_) in controller_node.PARAMETERS.items():
        documented = rows[name].split(' (')[0]   # '34 (0x22)' -> '34'
        assert documented == str(default), name
