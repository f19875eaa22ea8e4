"""The sim node's own settings (its plant, lockstep, pacing, stamps).

:data:`NODE_PARAMETERS` are the settings of the node itself, beside the autopilot's
(:data:`quadrnn_ros.plant.autopilot_params.PARAMETERS`), in the same
:class:`~quadrnn_ros.common.param_schema.Spec` form; :func:`check_node_params` refuses
an invalid combination with a reason; :func:`quadrnn_ros.nodes.spec_descriptor` is the ROS
ParameterDescriptor of any of them.
"""

from quadrnn_ros.common.param_schema import Spec
from quadrnn_ros.plant.presets import DEFAULT_PLANT, PLANTS

#: Settings of the node itself (the autopilot's are in plant.autopilot_params.PARAMETERS).
NODE_PARAMETERS = (
    Spec('plant', DEFAULT_PLANT,
         "the vehicle's defaults: 'realistic' (a real M100 outdoors, "
         'quadrnn_ros/plant/presets.py REALISTIC_M100: the second-order attitude loop '
         'identified on real M100 logs with 70 ms delay, motor lag, rotor and quadratic drag, '
         '30 ms telemetry latency, '
         "sensor noise, a 10 % weak thrust map) or 'ideal' (the paper's attitude law as "
         'the inner loop, perfect sensors, no lag or drag, the exact thrust map); every '
         "setting given explicitly overrides the plant's value", read_only=True),
    Spec('lockstep', True,
         'advance simulated time only once the controller answered the latest '
         'state (deterministic, faster than real time); false: real time', read_only=True),
    Spec('lockstep_period', 0.02,
         'simulated time [s] of one lockstep chunk (the control period)',
         range=(0.001, 1.0), read_only=True),
    Spec('lockstep_timeout', 1.0,
         'wall time [s] to wait for an answer before advancing anyway', range=(0.001, 600.0)),
    Spec('lockstep_idle_pace', 1.0,
         'lockstep: simulated seconds per wall second while no controller answers '
         '(absent or disabled), after the first lockstep_timeout', range=(0.01, 100.0)),
    Spec('autostart', True,
         'start simulating by itself (false: the owner calls start(), as the SIL '
         'runner does once the graph is matched)', read_only=True),
    Spec('wait_for_controller', 10.0,
         'lockstep: wall time [s] to wait at start for a setpoint publisher and '
         'a /clock subscriber (0: start at once)', range=(0.0, 600.0), read_only=True),
    Spec('real_time_factor', 1.0,
         'real-time mode: simulated seconds per wall second', range=(0.01, 100.0)),
    Spec('real_time_step', 0.002,
         'real-time mode: wall period [s] of the stepping timer',
         range=(0.0005, 0.1), read_only=True),
    Spec('stamp_source', 'arrival',
         "header stamps: 'arrival' (as dji_sdk, time of reception) or 'sample' "
         '(time of measurement)'),
)
NODE_SPECS = {spec.name: spec for spec in NODE_PARAMETERS}
STAMP_SOURCES = ('arrival', 'sample')


def check_node_params(values):
    """Raise ValueError with a reason if the node's own settings ``values`` are invalid."""
    if values['plant'] not in PLANTS:
        raise ValueError(f'plant must be one of {list(PLANTS)}, got {values["plant"]!r}')
    if values['stamp_source'] not in STAMP_SOURCES:
        raise ValueError(f'stamp_source must be one of {list(STAMP_SOURCES)}, got '
                         f'{values["stamp_source"]!r}')
