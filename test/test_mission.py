"""Mission commands: the core (start, hold, resume, stop) and the trajectory node's services."""

from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.mission import FLYING, HELD, IDLE, JOINING, Mission, STOPPED
from quadrnn_ros.common.trajectory import Lemniscate
from quadrnn_ros.nodes import conversions
from quadrnn_ros.nodes.trajectory_node import TrajectoryNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

PATH = Lemniscate(amplitude=2.0, period=20.0, altitude=2.0, start_time=2.0, ramp_time=5.0)
DT = 0.02


def fly(mission, t0, t1):
    """Return (times, references) of mission.sample every DT from t0 to t1."""
    times = np.arange(t0, t1, DT)
    return times, [mission.sample(t) for t in times]


def test_nothing_moves_until_start_then_the_join_is_smooth_and_at_the_ramp_speed():
    mission = Mission(PATH, join_speed=0.5, path_start=PATH.start_time)
    assert mission.sample(0.0) is None and mission.state == IDLE
    vehicle = np.array([1.0, -0.5, 1.2])   # DJI's take-off ends near 1.2 m
    accepted, reason = mission.start(10.0, vehicle)
    assert accepted and 'joining' in reason and mission.state == JOINING
    times, refs = fly(mission, 10.0, 40.0)
    positions = np.array([r.position for r in refs])
    speeds = np.linalg.norm([r.velocity for r in refs], axis=1)
    np.testing.assert_allclose(positions[0], vehicle, atol=1e-12)
    assert speeds[0] == pytest.approx(0.0, abs=1e-12)
    join = times < 10.0 + 1.875 * np.linalg.norm(PATH.sample(2.0).position - vehicle) / 0.5
    assert speeds[join].max() <= 0.5 + 1e-9 and speeds[join].max() > 0.49
    # Continuous: no step in position (beyond the speed) or velocity between ticks.
    assert np.linalg.norm(np.diff(positions[join], axis=0), axis=1).max() <= 0.5 * DT + 1e-9
    velocities = np.array([r.velocity for r in refs])
    assert np.linalg.norm(np.diff(velocities, axis=0), axis=1).max() < 0.02
    assert mission.state == FLYING
    # Once joined it is the path, started from its start point.
    t = times[-1]
    np.testing.assert_allclose(refs[-1].position,
                               PATH.sample(mission.path_time(t)).position, atol=1e-12)


def test_hold_freezes_at_the_vehicle_resume_rejoins_and_stop_rewinds():
    mission = Mission(PATH, join_speed=0.5, resume_ramp=5.0, path_start=PATH.start_time)
    mission.start(0.0, PATH.sample(PATH.start_time).position)   # already at the start point
    fly(mission, 0.0, 12.0)
    tau = mission.path_time(12.0)
    vehicle = PATH.sample(tau).position + np.array([0.05, 0.0, 0.0])
    accepted, _ = mission.hold(12.0, vehicle)
    assert accepted and mission.state == HELD
    for t in (12.0, 15.0, 100.0):
        ref = mission.sample(t)
        np.testing.assert_allclose(ref.position, vehicle)
        assert not ref.velocity.any()
    assert not mission.start(20.0, vehicle)[0]          # held: resume or stop, not start
    assert mission.resume(20.0, vehicle)[0]
    times, refs = fly(mission, 20.0, 35.0)
    velocities = np.array([r.velocity for r in refs])
    assert np.linalg.norm(np.diff(velocities, axis=0), axis=1).max() < 0.02  # no step
    # The path continues from where hold left it, not from where the clock would be.
    assert mission.path_time(35.0) < tau + 15.0 - 1.0
    assert mission.stop(35.0, refs[-1].position)[0] and mission.state == STOPPED
    np.testing.assert_allclose(mission.sample(50.0).position, refs[-1].position)
    assert mission.start(50.0, refs[-1].position)[0]
    fly(mission, 50.0, 70.0)
    assert mission.path_time(70.0) < PATH.start_time + 20.0


def test_commands_out_of_turn_are_refused_with_a_reason():
    mission = Mission(PATH, path_start=PATH.start_time)
    for command in ('hold', 'resume', 'stop'):
        accepted, reason = getattr(mission, command)(0.0, np.zeros(3))
        assert not accepted and 'idle' in reason
    with pytest.raises(ValueError, match='join_speed'):
        Mission(PATH, join_speed=0.0)


# -- the node, through its real services ------------------------------------------------------
@pytest.fixture
def rig(ros_context):
    """Yield (executor, node, tester, received references, publish(t, position))."""
    node = TrajectoryNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('wait_for_start', value=True),
        Parameter('start_time', value=2.0)])
    tester = Node('tester', context=ros_context)
    received = []
    tester.create_subscription(MultiDOFJointTrajectory, dji.TOPIC_REFERENCE, received.append,
                               QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    clock = tester.create_publisher(Clock, '/clock', 10)
    position = tester.create_publisher(PointStamped, dji.TOPIC_LOCAL_POSITION, 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(tester)
    assert spin_until(executor, lambda: tester.count_subscribers('/clock') >= 1
                      and tester.count_subscribers(dji.TOPIC_LOCAL_POSITION) >= 1)

    def advance(t, vehicle):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
        clock.publish(msg)
        assert spin_until(executor, lambda: node.get_clock().now().nanoseconds
                          >= int(round(t * 1e9)) - 1, 10.0)
        point = PointStamped()
        point.point.x, point.point.y, point.point.z = (float(v) for v in vehicle)
        position.publish(point)
        for _ in range(3):
            executor.spin_once(timeout_sec=0.0)

    yield executor, node, tester, received, advance
    executor.shutdown()
    node.destroy_node()
    tester.destroy_node()


def trigger(executor, tester, name):
    client = tester.create_client(Trigger, name)
    assert spin_until(executor, client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done)
    tester.destroy_client(client)
    return future.result()


def test_the_node_publishes_nothing_until_start_and_obeys_hold_and_stop(rig):
    executor, node, tester, received, advance = rig
    vehicle = np.array([0.5, 0.5, 1.2])
    refused = trigger(executor, tester, '/trajectory/start')
    assert not refused.success and 'no vehicle position' in refused.message
    for k in range(1, 101):
        advance(k * DT, vehicle)
    assert received == []                                    # 2 s: nothing moved
    started = trigger(executor, tester, '/trajectory/start')
    assert started.success, started.message
    t = 2.0
    for _ in range(150):
        t += DT
        advance(t, vehicle)
    assert spin_until(executor, lambda: len(received) >= 100)
    first, _ = conversions.msg_to_reference(received[0])
    np.testing.assert_allclose(first.position, vehicle, atol=0.02)
    moved, _ = conversions.msg_to_reference(received[-1])
    assert 0.3 < np.linalg.norm(moved.position - vehicle) < 0.5 * 3.0 + 0.02
    again = trigger(executor, tester, '/trajectory/start')
    assert not again.success and 'already' in again.message
    here = moved.position + np.array([0.02, 0.0, 0.0])
    advance(t + DT, here)
    held = trigger(executor, tester, '/trajectory/hold')
    assert held.success and node.mission.state == HELD
    count = len(received)
    for _ in range(20):
        t += DT
        advance(t, here)
    assert spin_until(executor, lambda: len(received) >= count + 15)
    for msg in received[count + 2:]:
        reference, _ = conversions.msg_to_reference(msg)
        np.testing.assert_allclose(reference.position, here, atol=1e-9)
        assert not reference.velocity.any()
    assert trigger(executor, tester, '/trajectory/resume').success
    assert trigger(executor, tester, '/trajectory/stop').success
    assert node.mission.state == STOPPED
