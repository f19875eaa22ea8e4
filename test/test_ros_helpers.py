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


def test_own_domains_follow_ros_domain_id_and_stay_in_0_to_101():
    from ros_helpers import DOMAIN_BLOCK, own_domain

    assert [own_domain(k, {'ROS_DOMAIN_ID': '40'}) for k in range(1, DOMAIN_BLOCK)] == list(
        range(41, 50))
    # Near the top the block wraps inside 0-101, never onto the suite's own id.
    wrapped = [own_domain(k, {'ROS_DOMAIN_ID': '97'}) for k in range(1, DOMAIN_BLOCK)]
    assert wrapped == [98, 99, 100, 101, 0, 1, 2, 3, 4]
    # Two suites 10 apart share none.
    first, second = ({base} | {own_domain(k, {'ROS_DOMAIN_ID': str(base)})
                               for k in range(1, DOMAIN_BLOCK)} for base in (20, 30))
    assert len(first) == len(second) == DOMAIN_BLOCK and not first & second
    for index, base in ((0, '40'), (DOMAIN_BLOCK, '40'), (1, '215'), (1, '-1')):
        with pytest.raises(ValueError):
            own_domain(index, {'ROS_DOMAIN_ID': base})


def test_no_test_sets_a_fixed_ros_domain():
    """Every domain a test uses comes from ROS_DOMAIN_ID (own_domain), none is written in."""
    import re
    from pathlib import Path

    pattern = re.compile(r"(ROS_DOMAIN_ID\s*=\s*['\"]?\d|domain_id\s*=\s*\d"
                         r'|domains?\s*=\s*\(?\d)', re.I)
    hits = []
    for path in sorted(Path(__file__).parent.glob('*.py')):
        if path.name == Path(__file__).name:
            continue
        for number, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
            if pattern.search(line) and 'environ=' not in line:
                hits.append(f'{path.name}:{number}: {line.strip()}')
    assert not hits, '\n'.join(hits)
