"""``python -m quadrnn_ros preflight`` against the sim and the controller, as processes apart.

The sim (real time, on the ground) and the controller run in this process, spun in a thread;
preflight runs as its own process, a ROS 2 client of the dji_sdk-named topics like on the
drone. Each NO-GO reason is made by the sim's or the controller's parameters.
"""

import os
import pathlib
import subprocess
import sys
import threading

import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.nodes.controller_node import ControllerNode
from quadrnn_ros.nodes.sim_node import SimNode
from quadrnn_ros.tools import preflight
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import call_service
from std_srvs.srv import SetBool

# serial: the link is measured over a few seconds of wall time (make test runs these alone).
pytestmark = [pytest.mark.ros, pytest.mark.serial]
DURATION = '3.0'   # s: discovery across processes takes up to a second on a loaded machine
#: The M100 with a thrust map 20 % steeper than the airframe's (slope 0.7389 x 1.2).
STEEP_VEHICLE = str(pathlib.Path(__file__).parent / 'data' / 'vehicle_m100_steep_thrust_map.yaml')


@pytest.fixture
def ground(ros_context):
    """Yield a factory: (sim overrides, controller overrides, authority) -> run preflight."""
    made = []

    def run(sim=(), controller=(), authority=True):
        sim_node = SimNode(context=ros_context, parameter_overrides=[
            Parameter('plant', value='ideal'), Parameter('lockstep', value=False),
            Parameter('start_in_air', value=False),
            Parameter('initial_position', value=[0.0, 0.0, 0.0]),
            Parameter('wait_for_controller', value=0.0)] + list(sim))
        controller_node = ControllerNode(context=ros_context,
                                         parameter_overrides=list(controller))
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(sim_node)
        executor.add_node(controller_node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        made.append((executor, thread, sim_node, controller_node))
        if authority:
            assert call_service(controller_node, SetBool, dji.SERVICE_AUTHORITY,
                                SetBool.Request(data=True)).success
        # The gap check is loosened for this shared machine; the age check is the default.
        done = subprocess.run([sys.executable, '-m', 'quadrnn_ros', 'preflight', '--duration',
                               DURATION, '--max-gap', '0.5'], capture_output=True,
                              text=True, timeout=60, env=dict(os.environ))
        return done.returncode, done.stdout + done.stderr

    yield run
    for executor, thread, sim_node, controller_node in made:
        executor.shutdown()
        thread.join(timeout=5.0)
        sim_node.destroy_node()
        controller_node.destroy_node()


def test_go_on_the_ground_with_everything_in_order(ground):
    status, out = ground()
    assert status == 0, out
    assert out.strip().splitlines()[-1] == 'GO'
    assert 'geofence: ceiling 10.0 m, floor 1.0 m, radius 15.0 m' in out


@pytest.mark.parametrize('sim, controller, authority, reason', [
    ([Parameter('telemetry.latency', value=0.3), Parameter('stamp_source', value='sample')],
     [], True, 'link: telemetry age'),
    ([Parameter('gps.health', value=3)], [], True, 'GPS health 3'),
    ([Parameter('rc.mode', value='P')], [], False, 'RC mode P'),
    ([], [], False, 'control authority False'),
    ([], [Parameter('vehicle', value=STEEP_VEHICLE)], True, 'thrust map: hover'),
])
def test_no_go_with_the_reason(ground, sim, controller, authority, reason):
    status, out = ground(sim, controller, authority)
    assert status == 1, out
    last = out.strip().splitlines()[-1]
    assert last.startswith('NO-GO') and reason in last, out


def test_the_checks_of_a_slow_link_and_missing_parts():
    checks = preflight.evaluate({'arrivals': [0.01 * k for k in range(50)] + [1.0]})
    failed = [line for ok, line in checks if not ok]
    assert any(line.startswith('link:') and 'max 510 ms' in line for line in failed)
    assert any('GPS health None' in line for line in failed)
    assert any('/controller not answering' in line for line in failed)


def test_the_hover_thrust_is_the_controller_vehicle_files():
    from quadrnn_ros.common.params import load_vehicle
    m100, literature = (load_vehicle(name).hover_thrust for name in ('m100', 'literature'))
    assert m100 != pytest.approx(literature)
    assert preflight._hover_newtons({'vehicle': 'literature'}) == pytest.approx(literature)
    assert preflight._hover_newtons({'vehicle': '/no/such/vehicle.yaml'}) == pytest.approx(m100)
    assert preflight._hover_newtons(None) == pytest.approx(m100)
