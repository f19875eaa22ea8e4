"""Test-wide setup: keep ROS on this machine and on a domain of this test run's own.

The environment is set here, at import of this conftest, so before any test module imports
rclpy (rclpy and the DDS middleware read it when a context is initialised).
"""

import os

import pytest

# DDS discovery on loopback only; ROS_LOCALHOST_ONLY is the older, deprecated switch and would
# conflict with it.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)
# `make test` exports a ROS_DOMAIN_ID; a bare `pytest` run gets one from its PID, in 10..99
# (valid domain ids are 0-101 and 215-232), so that parallel runs do not cross-talk.
if not os.environ.get('ROS_DOMAIN_ID', '').strip():
    os.environ['ROS_DOMAIN_ID'] = str(os.getpid() % 90 + 10)


@pytest.fixture
def ros_context():
    """Yield an initialised rclpy context of this test's own; shut it down afterwards.

    Pass it on as ``rclpy.create_node(..., context=ros_context)`` and
    ``SingleThreadedExecutor(context=ros_context)``, so no test uses the global default context.
    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()
