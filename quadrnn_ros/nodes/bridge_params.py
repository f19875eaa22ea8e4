"""The bridge node's parameters: the table, the --help text of its services and the checks.

ROS-free. :data:`PARAMETERS` is the one table of the bridge node's ROS parameters (name ->
default, description, range, read-only), with a ``throttle_rate.<key>`` and a
``queue_length.<key>`` per dji_sdk telemetry topic; :func:`check_values` refuses a set of
values that does not make a valid bridge, with the reason.
"""

from quadrnn_ros.common import rosbridge


STAMP_SOURCES = ('manifold', 'arrival')

SERVICES_HELP = """

services: /bridge/obtain_authority (SetBool), /bridge/set_local_pos_ref, /bridge/takeoff,
  /bridge/land, /bridge/go_home (Trigger), also as /dji_sdk/sdk_control_authority,
  /dji_sdk/set_local_pos_ref, /dji_sdk/drone_task_control/{takeoff,land,go_home} (the sim's
  names). Topics and timing: docs/deployment.md."""

# name -> (default, description, (min, max) or None, read_only)
PARAMETERS = {
    'host': ('127.0.0.1', 'rosbridge_server host (the Manifold) name or address', None, True),
    'port': (9090, 'rosbridge_server websocket port', (1, 65535), True),
    'setpoint_timeout': (0.15, 'seconds without a valid setpoint from the controller, while '
                         'authority is held, before the bridge sends the brake setpoint',
                         (0.02, 2.0), True),
    'brake_rate': (50.0, 'rate [Hz] of the watchdog check and of its brake setpoints',
                   (5.0, 50.0), True),
    'service_timeout': (5.0, 'seconds to wait for a dji_sdk service answer', (0.1, 60.0), True),
    'time_sync_period': (1.0, 'seconds between /rosapi/get_time clock samples', (0.05, 60.0),
                         True),
    'time_sync_window': (8, 'clock samples kept; the one with the shortest round trip is used',
                         (1, 256), True),
    'stamp_source': ('manifold', "telemetry stamps: 'manifold' (the ROS 1 stamp moved into "
                     "this machine's clock by the estimated offset) or 'arrival' (the time the "
                     'bridge received it)', None, True),
    'link_timeout': (0.5, 'seconds without telemetry from rosbridge before the link counts '
                     'as down and is dropped and reconnected', (0.05, 30.0), True),
    'reconnect_initial_delay': (0.1, 'first reconnection delay [s] (doubles per attempt)',
                                (0.01, 10.0), True),
    'reconnect_max_delay': (0.5, 'longest reconnection delay [s]', (0.05, 600.0), True),
    'max_message_bytes': (1_000_000, 'largest rosbridge message accepted [bytes]',
                          (1024, 100_000_000), True),
    'diagnostics_period': (1.0, '/diagnostics period [s]', (0.1, 60.0), True),
    'log_period': (5.0, 'each kind of dropped message is logged at most once per this [s]',
                   (0.1, 3600.0), True),
}
for _entry in rosbridge.TELEMETRY:
    PARAMETERS['throttle_rate.' + _entry.key] = (
        0, f'rosbridge throttle_rate of {_entry.topic} [ms between messages], 0 = every one',
        (0, 10000), True)
    PARAMETERS['queue_length.' + _entry.key] = (
        0, f'rosbridge queue_length of {_entry.topic} (messages kept while throttled)',
        (0, 1000), True)


def check_values(values):
    """Raise ValueError with a reason if the parameter values do not make a valid bridge."""
    if not isinstance(values['host'], str) or not values['host'].strip():
        raise ValueError('host must be a non-empty host name or address')
    if values['stamp_source'] not in STAMP_SOURCES:
        raise ValueError(f'stamp_source must be one of {list(STAMP_SOURCES)}, got '
                         f"{values['stamp_source']!r}")
    if values['reconnect_max_delay'] < values['reconnect_initial_delay']:
        raise ValueError('reconnect_max_delay must be >= reconnect_initial_delay')
    for entry in rosbridge.TELEMETRY:
        if values['throttle_rate.' + entry.key] * 1e-3 >= values['link_timeout']:
            raise ValueError(f"throttle_rate.{entry.key} ({values['throttle_rate.' + entry.key]}"
                             f" ms) must be shorter than link_timeout ({values['link_timeout']}"
                             ' s): the link is up only while telemetry arrives')
    for name, (_, _, value_range, _) in PARAMETERS.items():
        if value_range is not None and not value_range[0] <= values[name] <= value_range[1]:
            raise ValueError(f'{name} must be in [{value_range[0]}, {value_range[1]}], got '
                             f'{values[name]}')
