"""``python -m quadrnn_ros preflight``: GO or NO-GO before take-off, with every reason.

A ROS 2 client of the dji_sdk-named topics (the sim's, or the bridge's republication of the
real M100's): for ``--duration`` s (10 by default) it measures the telemetry link on
``/dji_sdk/attitude`` (largest gap between messages; the 99th-percentile age of the stamps,
on the sim's /clock when it publishes one), reads GPS health,
the RC mode switch, the flight status, control authority (``authority`` or ``authority_held``
in /diagnostics), the battery if published (``/dji_sdk/battery_state``), the controller's
parameters in force (geofence, thrust map, the safety switches) and compares the thrust the
controller's map commands at hover with the airframe's (the sim's map, or ``--hover-percent``,
the throttle a previous flight hovered at). Prints one line per check and GO or NO-GO; exit
status 0 only on GO (1 on NO-GO, 2 on bad arguments).
"""

import argparse
import math
import sys
import time

import numpy as np

from quadrnn_ros.common import dji

#: Checks and their bounds (ours, for a first flight).
MAX_GAP_S = 0.1             # the controller's 0.1 s state_timeout on the drone
MAX_AGE_S = 0.1             # a message older than the state_timeout is of no use
#: An age beyond this [s] means the stamps are on another clock (not measured).
OTHER_CLOCK_S = 100.0
#: Longest wait [s] for the telemetry's publisher before the measuring window starts.
DISCOVERY_S = 5.0
MIN_GPS_HEALTH = 4          # set_local_pos_ref needs > 3
MAX_THRUST_MAP_ERROR = 0.1  # relative error of the hover throttle
MIN_BATTERY_PERCENT = 60.0


def evaluate(obs, max_gap=MAX_GAP_S, max_age=MAX_AGE_S):
    """Return [(ok, line)] of every check on the observations dict (ROS-free)."""
    checks = []
    gaps = np.diff(np.asarray(obs.get('arrivals', []), dtype=float))
    if len(gaps) < 10:
        checks.append((False, f'link: {len(gaps) + 1} attitude messages, no telemetry'))
    else:
        p99, worst = float(np.percentile(gaps, 99)), float(gaps.max())
        checks.append((worst <= max_gap, f'link: {len(gaps) + 1} messages, gap p99 '
                       f'{p99 * 1e3:.0f} ms, max {worst * 1e3:.0f} ms (max {max_gap * 1e3:.0f})'))
    ages = np.asarray(obs.get('ages', []), dtype=float)
    if len(ages) >= 10:
        p99 = float(np.percentile(ages, 99))
        checks.append((p99 <= max_age, f'link: telemetry age median {np.median(ages) * 1e3:.0f}'
                       f' ms, p99 {p99 * 1e3:.0f} ms (max {max_age * 1e3:.0f})'))
    else:
        checks.append((True, 'link: telemetry age not measured (stamps on another clock)'))
    gps = obs.get('gps_health')
    checks.append((gps is not None and gps >= MIN_GPS_HEALTH,
                   f'GPS health {gps} (needs >= {MIN_GPS_HEALTH})'))
    mode = obs.get('rc_mode', 'unknown')
    checks.append((mode == 'F', f'RC mode {mode} (needs F for API control)'))
    status = obs.get('flight_status')
    checks.append((status == dji.STATUS_ON_GROUND,
                   f'flight status {status} ({dji.FLIGHT_STATUS_NAMES.get(status, "unknown")},'
                   ' needs on ground)'))
    authority = obs.get('authority')
    checks.append((authority == 'True', f'control authority {authority} (obtain it first)'))
    battery = obs.get('battery_percent')
    if battery is None:
        checks.append((True, 'battery: not published (check it on the DJI GO app)'))
    else:
        checks.append((battery >= MIN_BATTERY_PERCENT,
                       f'battery {battery:.0f} % (needs >= {MIN_BATTERY_PERCENT:.0f})'))
    checks += _parameter_checks(obs)
    return checks


def _parameter_checks(obs):
    params = obs.get('controller')
    if not params:
        return [(False, 'controller parameters: /controller not answering')]
    checks = [(params.get('allow_unvalidated_gains') is False,
               f"allow_unvalidated_gains {params.get('allow_unvalidated_gains')} (needs false)"),
              (params.get('geofence.enabled') is True,
               'geofence: ceiling {} m, floor {} m, radius {} m, enabled {}'.format(
                   params.get('geofence.ceiling'), params.get('geofence.floor'),
                   params.get('geofence.radius'), params.get('geofence.enabled')))]
    ours = _vehicle_thrust_map(params.get('vehicle'))
    hover_n = obs.get('hover_newtons')
    reference = obs.get('hover_percent')
    if isinstance(ours, str):
        checks.append((False, ours))
    elif hover_n is None or reference is None:
        checks.append((False, 'thrust map: no hover throttle to compare with (--hover-percent)'))
    else:
        commanded = ours.to_percent(hover_n)
        error = abs(commanded - reference) / reference
        checks.append((error <= MAX_THRUST_MAP_ERROR,
                       f'thrust map: hover {commanded:.1f} % by ours, {reference:.1f} % by the '
                       f'airframe ({error * 100:.0f} % apart, max '
                       f'{MAX_THRUST_MAP_ERROR * 100:.0f} %)'))
    checks.append((True, 'in force: ' + ', '.join(
        f'{k}={params[k]}' for k in ('measurement_delay', 'state_timeout', 'tilt_max_deg',
                                     'expert.require_in_air', 'auto_enable') if k in params)))
    return checks


def _vehicle_thrust_map(vehicle):
    """Return the thrust map of the controller's ``vehicle`` file, or why there is none."""
    from quadrnn_ros.common.params import load_vehicle
    try:
        return load_vehicle(vehicle).thrust_map
    except (TypeError, ValueError) as error:
        return f'thrust map: cannot read vehicle {vehicle!r}: {error}'


def _collect(node, executor, duration, hover_percent):
    """Spin ``duration`` s of wall time collecting the observations (see :func:`evaluate`)."""
    obs = {'arrivals': [], 'ages': [], 'hover_percent': hover_percent}
    _subscribe(node, obs)
    # The window starts once the telemetry's publisher is discovered (seconds across processes
    # on a loaded machine); without one it runs anyway and the link check says so.
    _spin_until(executor, lambda: node.count_publishers(dji.TOPIC_ATTITUDE) > 0, DISCOVERY_S)
    _measure_link(node, executor, obs, duration)
    obs['controller'] = _parameters(node, executor, 'controller', CONTROLLER_NAMES)
    sim = _parameters(node, executor, 'sim', SIM_NAMES, wait=1.0)
    hover = _hover_newtons(obs['controller'])
    if sim:
        airframe = dji.ThrustMap(offset_percent=sim['thrust_map.offset_percent'],
                                 slope=sim['thrust_map.slope'], min_percent=0.0)
        obs['hover_newtons'] = hover
        obs['hover_percent'] = airframe.to_percent(hover)
    elif hover_percent is not None:
        obs['hover_newtons'] = hover
    return obs


def _hover_newtons(controller):
    """Return the hover thrust m g [N] of the controller's vehicle file (the M100's if unread)."""
    from quadrnn_ros.common.params import load_vehicle
    name = (controller or {}).get('vehicle') or DEFAULT_VEHICLE
    try:
        return load_vehicle(name).hover_thrust
    except (TypeError, ValueError):
        return load_vehicle(DEFAULT_VEHICLE).hover_thrust


def _subscribe(node, obs):
    """Subscribe ``node`` to the telemetry the checks read, each callback filling ``obs``."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import QuaternionStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import BatteryState, Joy
    from std_msgs.msg import UInt8

    def keep(key, convert):
        return lambda msg: obs.__setitem__(key, convert(msg))

    def diagnostics(msg):
        for status in msg.status:
            for item in status.values:
                if item.key in ('authority', 'authority_held'):
                    obs['authority'] = item.value

    def attitude(msg):
        obs['arrivals'].append(time.monotonic())
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        age = node.get_clock().now().nanoseconds * 1e-9 - stamp
        if abs(age) < OTHER_CLOCK_S:
            obs['ages'].append(age)

    node.create_subscription(QuaternionStamped, dji.TOPIC_ATTITUDE, attitude,
                             qos_profile_sensor_data)
    node.create_subscription(UInt8, dji.TOPIC_GPS_HEALTH, keep('gps_health', lambda m: m.data),
                             10)
    node.create_subscription(UInt8, dji.TOPIC_FLIGHT_STATUS,
                             keep('flight_status', lambda m: m.data), 10)
    node.create_subscription(Joy, dji.TOPIC_RC, keep('rc_mode', lambda m: dji.rc_mode_name(
        m.axes[dji.RC_AXIS_MODE]) if len(m.axes) > dji.RC_AXIS_MODE else 'unknown'), 10)
    node.create_subscription(BatteryState, '/dji_sdk/battery_state',
                             keep('battery_percent', lambda m: 100.0 * m.percentage), 10)
    node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics, 10)


def _measure_link(node, executor, obs, duration):
    """Spin ``duration`` s of wall time; on the sim's /clock as soon as one is discovered.

    The sim stamps on its own clock, so the ages taken on the wall clock before the switch
    are dropped. Discovery may take seconds.
    """
    from rclpy.parameter import Parameter
    end = time.monotonic() + duration
    on_sim_time = False
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        if not on_sim_time and node.count_publishers('/clock') > 0:
            node.set_parameters([Parameter('use_sim_time', value=True)])
            on_sim_time = True
            obs['ages'].clear()


def _spin_until(executor, condition, timeout):
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` [s] passed; return it."""
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return condition()


#: The vehicle file whose hover thrust the checks use when the controller's is not readable.
DEFAULT_VEHICLE = 'm100'
CONTROLLER_NAMES = ['allow_unvalidated_gains', 'geofence.enabled', 'geofence.ceiling',
                    'geofence.floor', 'geofence.radius', 'vehicle', 'measurement_delay',
                    'state_timeout', 'tilt_max_deg', 'expert.require_in_air', 'auto_enable']
SIM_NAMES = ['thrust_map.offset_percent', 'thrust_map.slope']


def _parameters(node, executor, name, names, wait=3.0):
    """Return {name: value} of a node's parameters (None when it does not answer)."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(node, name)
    if not _spin_until(executor, client.services_are_ready, wait):
        return None
    future = client.get_parameters(names)
    if not _spin_until(executor, future.done, wait) or future.result() is None:
        return None
    return {key: parameter_value_to_python(value)
            for key, value in zip(names, future.result().values)}


def main(argv=None):
    """Run the checks; print them and GO or NO-GO; return 0 only on GO."""
    parser = argparse.ArgumentParser(prog='python -m quadrnn_ros preflight', description=(
        'GO / NO-GO before take-off: link, GPS, RC mode, flight status, authority, battery, '
        'thrust map, geofence and the parameters in force.'))
    parser.add_argument('--duration', type=float, default=10.0,
                        help='seconds to measure the link (default 10)')
    parser.add_argument('--max-gap', type=float, default=MAX_GAP_S,
                        help='largest gap [s] between attitude messages (default 0.1)')
    parser.add_argument('--max-age', type=float, default=MAX_AGE_S,
                        help='largest 99th-percentile telemetry age [s] (default 0.1)')
    parser.add_argument('--hover-percent', type=float, default=None,
                        help='throttle [%%] the airframe hovered at (without a sim)')
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0.0):
        parser.error('--duration must be > 0 s')
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from quadrnn_ros.nodes import use_local_ros
    use_local_ros()
    context = Context()
    rclpy.init(context=context, args=[])
    try:
        node = rclpy.create_node('preflight', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        obs = _collect(node, executor, args.duration, args.hover_percent)
        executor.shutdown()
        node.destroy_node()
    finally:
        context.try_shutdown()
    checks = evaluate(obs, args.max_gap, args.max_age)
    for ok, line in checks:
        print(('  ok     ' if ok else '  NO-GO  ') + line)
    go = all(ok for ok, _ in checks)
    print('GO' if go else 'NO-GO: ' + '; '.join(line for ok, line in checks if not ok))
    return 0 if go else 1


if __name__ == '__main__':
    sys.exit(main())
