"""The trajectory node through its real topics (real rclpy, simulated time from a test /clock)."""

import math

from nav_msgs.msg import Path
import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.trajectory import Lemniscate
from quadrnn_ros.nodes import conversions
from quadrnn_ros.nodes.trajectory_node import TrajectoryNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

SHAPE = {'amplitude': 1.5, 'period': 8.0, 'altitude': 3.0, 'centre': [1.0, -2.0], 'yaw': 0.3,
         'start_time': 0.5, 'ramp_time': 1.0}
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def rig(ros_context):
    """Yield (executor, trajectory node, test node, received references, clock publisher)."""
    overrides = [Parameter('use_sim_time', value=True)]
    overrides += [Parameter(name, value=value) for name, value in SHAPE.items()]
    node = TrajectoryNode(context=ros_context, parameter_overrides=overrides)
    tester = Node('tester', context=ros_context)
    received = []
    tester.create_subscription(MultiDOFJointTrajectory, dji.TOPIC_REFERENCE, received.append,
                               QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    clock = tester.create_publisher(Clock, '/clock', 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(tester)
    yield executor, node, tester, received, clock
    executor.shutdown()
    node.destroy_node()
    tester.destroy_node()


def publish_clock(clock, nanoseconds):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(int(nanoseconds), 1_000_000_000)
    clock.publish(msg)


def test_points_match_the_core_lemniscate_at_their_stamps(rig):
    executor, node, tester, received, clock = rig
    assert spin_until(executor, lambda: tester.count_subscribers('/clock') >= 1
                      and tester.count_publishers(dji.TOPIC_REFERENCE) >= 1)
    lemniscate = Lemniscate(**SHAPE)
    # 3 s of simulated time in 10 ms steps: through the start, the ramp and full speed.
    step_ns = 10_000_000
    for k in range(1, 301):
        publish_clock(clock, k * step_ns)
        assert spin_until(executor, lambda: node.get_clock().now().nanoseconds >= k * step_ns,
                          10.0), 'the node did not see /clock'
        for _ in range(3):
            executor.spin_once(timeout_sec=0.0)
    assert spin_until(executor, lambda: len(received) >= 140)
    stamps = []
    for msg in received:
        reference, stamp = conversions.msg_to_reference(msg)
        expected = lemniscate.sample(stamp)
        np.testing.assert_allclose(reference.position, expected.position, atol=1e-9)
        np.testing.assert_allclose(reference.velocity, expected.velocity, atol=1e-9)
        np.testing.assert_allclose(reference.acceleration, expected.acceleration, atol=1e-9)
        assert reference.yaw == pytest.approx(0.3)
        assert msg.header.frame_id == 'world' and len(msg.points) == 1
        stamps.append(stamp)
    # 50 Hz on the simulated clock, and the points really move along the figure.
    np.testing.assert_allclose(np.diff(stamps), 0.02, atol=1e-6)
    positions = np.array([conversions.msg_to_reference(m)[0].position for m in received])
    assert np.ptp(positions[:, 0]) > 0.5


def test_path_is_latched_and_republished_on_change(rig):
    executor, node, tester, _, _ = rig
    paths = []
    # A subscriber created after the node published the path still gets it (transient_local).
    tester.create_subscription(Path, dji.TOPIC_PATH, paths.append, LATCHED)
    assert spin_until(executor, lambda: len(paths) >= 1)
    path = paths[-1]
    assert path.header.frame_id == 'world' and len(path.poses) == 200
    points = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                       for p in path.poses])
    np.testing.assert_allclose(points, Lemniscate(**SHAPE).path(200), atol=1e-12)
    # A valid change republishes it; invalid ones are refused with a reason.
    assert node.set_parameters([Parameter('amplitude', value=3.0)])[0].successful
    assert spin_until(executor, lambda: len(paths) >= 2)
    assert max(p.pose.position.x for p in paths[-1].poses) == pytest.approx(1.0 + 3.0, abs=1e-3)
    result, = node.set_parameters([Parameter('shape', value='spiral')])
    assert not result.successful and 'shape' in result.reason
    result, = node.set_parameters([Parameter('centre', value=[1.0, 2.0, 3.0])])
    assert not result.successful and 'centre' in result.reason
    result, = node.set_parameters([Parameter('period', value=0.1)])
    assert not result.successful and 'out of range' in result.reason
    result, = node.set_parameters([Parameter('rate', value=100.0)])
    assert not result.successful and 'read-only' in result.reason
    # Hover: a one-pose path at the hover point.
    assert node.set_parameters([Parameter('position', value=[1.0, 2.0, 3.0]),
                                Parameter('shape', value='hover')])[-1].successful
    assert spin_until(executor, lambda: len(paths[-1].poses) == 1)
    pose = paths[-1].poses[0].pose
    assert (pose.position.x, pose.position.y, pose.position.z) == (1.0, 2.0, 3.0)
    assert 2.0 * math.atan2(pose.orientation.z, pose.orientation.w) == pytest.approx(0.3)


def test_a_path_below_min_altitude_is_refused_and_the_flown_one_kept(rig):
    executor, node, tester, received, clock = rig
    # The documented range of altitude reaches -100 m; the envelope refuses anything whose
    # lowest point is below min_altitude (0.5 m) above the ground.
    result, = node.set_parameters([Parameter('altitude', value=-100.0)])
    assert not result.successful and 'below min_altitude 0.5 m' in result.reason
    result, = node.set_parameters([Parameter('altitude', value=0.4)])
    assert not result.successful and 'min_altitude' in result.reason
    assert node.set_parameters([Parameter('altitude', value=0.5)])[0].successful
    result, = node.set_parameters([Parameter('min_altitude', value=1.0)])
    assert not result.successful and 'down to 0.5 m' in result.reason
    # The hover point too, including a shape change that would land it.
    assert node.set_parameters([Parameter('position', value=[0.0, 0.0, 0.2])])[0].successful
    result, = node.set_parameters([Parameter('shape', value='hover')])
    assert not result.successful and 'min_altitude' in result.reason
    # The clock of the stamps cannot change under a flying controller.
    result, = node.set_parameters([Parameter('use_sim_time', value=False)])
    assert not result.successful and 'use_sim_time' in result.reason
    # The node keeps publishing the accepted path (altitude 0.5 m).
    publish_clock(clock, 2_000_000_000)
    count = len(received)
    assert spin_until(executor, lambda: len(received) > count)
    assert received[-1].points[0].transforms[0].translation.z == pytest.approx(0.5)


def test_a_node_started_below_min_altitude_refuses_to_start(ros_context):
    with pytest.raises(ValueError, match='min_altitude'):
        TrajectoryNode(context=ros_context, parameter_overrides=[
            Parameter('altitude', value=-100.0)])
