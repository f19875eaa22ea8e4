"""The test infrastructure's own guarantee: a failed test leaves no DDS entities behind."""

import os
import time

import pytest
from ros_helpers import release_context, spin_until
from std_msgs.msg import Empty

pytestmark = pytest.mark.ros


def _publishers(executor, probe, topic, expected, timeout=5.0):
    spin_until(executor, lambda: probe.count_publishers(topic) == expected, timeout)
    return probe.count_publishers(topic)


def test_release_context_frees_the_participant_of_nodes_still_referenced():
    """As after a failed test: its node and executor are still referenced, yet disappear."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    topic = f'/release_probe_{os.getpid()}'
    leaky_context, probe_context = Context(), Context()
    rclpy.init(context=leaky_context)
    rclpy.init(context=probe_context)
    try:
        leaky = rclpy.create_node('leaky', context=leaky_context)
        leaky.create_publisher(Empty, topic, 10)
        leaky_executor = SingleThreadedExecutor(context=leaky_context)
        leaky_executor.add_node(leaky)
        leaky_executor.spin_once(timeout_sec=0.01)
        probe = rclpy.create_node('probe', context=probe_context)
        executor = SingleThreadedExecutor(context=probe_context)
        executor.add_node(probe)
        assert _publishers(executor, probe, topic, 1) == 1   # discovery works here
        kept = (leaky, leaky_executor)  # what a failed test's frame keeps
        release_context(leaky_context)
        started = time.monotonic()
        assert _publishers(executor, probe, topic, 0) == 0
        # Gone at once (the participant says goodbye), not after a discovery lease expires.
        assert time.monotonic() - started < 3.0
        assert kept
        executor.shutdown()
        probe.destroy_node()
    finally:
        release_context(probe_context)
        release_context(leaky_context)
