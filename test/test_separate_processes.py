"""The nodes as separate processes, as ``ros2 run`` starts them (README, "one node at a time").

Each test runs the executables as ``python -m quadrnn_ros <node>`` (what the console scripts
call) with the README's arguments and watches them through real topics from a node of its own,
on a ROS domain of its own.
"""

import contextlib
import os
from pathlib import Path
import subprocess
import sys
import time

import pytest
from quadrnn_ros.common import dji
from ros_helpers import own_domain

# serial: the lockstep pace is measured in wall time (make test runs these alone).
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]

REPO = Path(__file__).resolve().parents[1]
CONTROLLER_M100 = str(REPO / 'config' / 'controller_m100.yaml')


@contextlib.contextmanager
def processes(domain, *commands):
    """Start ``python -m quadrnn_ros`` commands on ``domain``; yield their Popen objects.

    Each test has a domain of its own (ros_helpers.own_domain), not the suite's ROS_DOMAIN_ID.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    started = [subprocess.Popen([sys.executable, '-m', 'quadrnn_ros', *command], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for command in commands]
    try:
        yield started
    finally:
        for process in started:
            if process.poll() is None:
                process.terminate()
        for process in started:
            try:
                process.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.communicate()


def stderr_of(process):
    """Stop a process (SIGTERM) and return its stderr."""
    process.terminate()
    _, stderr = process.communicate(timeout=20)
    assert process.returncode == 0, stderr
    return stderr


class Probe:
    """A node of the test's own on ``domain``: records /clock (with wall times) and setpoints."""

    def __init__(self, domain):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Joy

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock = []        # (wall [s], simulated time [s])
        self.setpoints = []    # (simulated stamp [s], axes)
        self.answer = False    # publish a brake setpoint stamped with every /clock
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.setpoint_pub = self.node.create_publisher(Joy, dji.TOPIC_SETPOINT, qos)

        def on_clock(msg):
            stamp = msg.clock.sec + 1e-9 * msg.clock.nanosec
            self.clock.append((time.monotonic(), stamp))
            if self.answer:
                joy = Joy(axes=dji.Setpoint.brake().to_axes())
                joy.header.stamp = msg.clock
                self.setpoint_pub.publish(joy)

        def on_setpoint(msg):
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            self.setpoints.append((stamp, list(msg.axes)))

        from diagnostic_msgs.msg import DiagnosticArray
        self.diagnostics = []
        self.node.create_subscription(Clock, '/clock', on_clock, qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      lambda msg: self.diagnostics.append(time.monotonic()), 10)
        self.node.create_subscription(Joy, dji.TOPIC_SETPOINT, on_setpoint, qos)

    def spin(self, seconds, until=None):
        """Spin for ``seconds`` of wall time, or until ``until()`` is true; return it."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return True
        return until is None

    def call_enable(self, value=True, timeout=20.0):
        """Call /controller/enable; return the response."""
        from std_srvs.srv import SetBool
        client = self.node.create_client(SetBool, '/controller/enable')
        assert self.spin(timeout, client.service_is_ready), '/controller/enable never came up'
        future = client.call_async(SetBool.Request(data=value))
        assert self.spin(timeout, future.done), 'no answer from /controller/enable'
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def probe_on(request):
    made = []

    def make(domain):
        made.append(Probe(domain))
        return made[-1]

    yield make
    for probe in made:
        probe.close()


def test_lockstep_sim_without_controller_runs_at_real_time_and_warns_once(probe_on):
    domain = own_domain(6)
    probe = probe_on(domain)
    with processes(domain, ('sim', '--ros-args', '-p', 'plant:=ideal',
                            '-p', 'wait_for_controller:=0.5')) as (sim,):
        assert probe.spin(30.0, lambda: len(probe.clock) > 0), 'no /clock from the sim'
        # Past the first lockstep_timeout (1 s), then 6 s of wall time at the idle pace: not
        # faster than real time over the 6 s, and at real time in some second (a starved
        # machine may lose time in others: the idle pace does not catch up; and a starved
        # probe receives in bursts, so single seconds can look fast).
        probe.spin(2.0)
        first = len(probe.clock)
        probe.spin(6.0)
        (wall0, sim0), (wall1, sim1) = probe.clock[first], probe.clock[-1]
        pace = (sim1 - sim0) / (wall1 - wall0)
        idle_paces = window_paces(probe.clock[first:])
        assert pace <= 1.3, f'simulated time at {pace:.2f} x real time'
        assert max(idle_paces) >= 0.75, f'simulated time at {idle_paces} x real time'
        # An answering controller (a brake setpoint stamped with each /clock): lockstep again,
        # faster than real time (in its best second of three), and faster than the idle pace over
        # the 6 s of the same run by a quarter: the answering probe sets the lockstep's pace (2 x
        # real time on this machine when idle), and a starved machine slows it, not the idle one.
        probe.answer = True
        probe.spin(1.0)
        resumed = len(probe.clock)
        probe.spin(3.0)
        paces = window_paces(probe.clock[resumed:])
        assert paces and max(paces) > max(1.0, 1.25 * pace), \
            f'lockstep at {paces} x real time, idle at {pace:.2f}'
        stderr = stderr_of(sim)
    # Once per idle period, not once per chunk: one idle period here, or a few on a machine
    # that stalled the answering probe for longer than the timeout.
    idle, resumed = stderr.count('no controller answers'), stderr.count('setpoints resumed')
    assert 1 <= idle <= 3 and resumed in (idle, idle - 1), stderr
    assert 'Traceback' not in stderr, stderr


def window_paces(samples, width=1.0):
    """Return simulated s per wall s in consecutive windows of ``width`` wall seconds.

    ``samples``: (wall [s], simulated [s]) pairs in arrival order.
    """
    paces, start = [], 0
    for end in range(1, len(samples)):
        wall = samples[end][0] - samples[start][0]
        if wall >= width:
            paces.append((samples[end][1] - samples[start][1]) / wall)
            start = end
    return paces


def test_separate_sim_trajectory_and_controller_fly_after_enable(probe_on):
    """README: sim, trajectory and controller with -p use_sim_time:=true, then ~/enable."""
    domain = own_domain(7)
    probe = probe_on(domain)
    with processes(domain, ('sim', '--ros-args', '-p', 'plant:=ideal'),
                   ('trajectory', '--ros-args', '-p', 'use_sim_time:=true'),
                   ('controller', '--ros-args', '--params-file', CONTROLLER_M100,
                    '-p', 'use_sim_time:=true')) as (_, _, controller):
        assert probe.spin(30.0, lambda: len(probe.clock) > 0), 'no /clock from the sim'
        # Disabled, the controller does not answer: the sim goes on at real time and the
        # controller's 1 Hz /diagnostics (on simulated time) keep coming.
        probe.spin(2.0)
        count = len(probe.diagnostics)
        assert probe.spin(30.0, lambda: len(probe.diagnostics) - count >= 2), \
            'no /diagnostics while disabled'
        assert probe.call_enable(True).success
        flying = probe.spin(30.0, lambda: sum(
            1 for _, axes in probe.setpoints if int(axes[4]) != dji.BRAKE_FLAG) >= 50)
        flown = [axes for _, axes in probe.setpoints if int(axes[4]) != dji.BRAKE_FLAG]
        assert flying, f'{len(flown)} non-brake setpoints of {len(probe.setpoints)}'
        assert all(int(axes[4]) == dji.DEFAULT_FLAG for axes in flown)
        # On simulated time: the setpoint stamps are /clock times, not wall-clock ones.
        assert max(stamp for stamp, _ in probe.setpoints) < 1.0e6
        stderr = stderr_of(controller)
    assert 'state stamps are' not in stderr


def test_controller_without_use_sim_time_beside_the_sim_warns_once(probe_on):
    domain = own_domain(8)
    probe = probe_on(domain)
    with processes(domain, ('sim', '--ros-args', '-p', 'plant:=ideal',
                            '-p', 'wait_for_controller:=0.5'),
                   ('controller', '--ros-args', '--params-file', CONTROLLER_M100)) \
            as (_, controller):
        assert probe.spin(30.0, lambda: len(probe.clock) > 20), 'no /clock from the sim'
        probe.spin(6.0)  # its state callbacks and ticks (3 s were enough on an idle machine)
        stderr = stderr_of(controller)
    warnings = [line for line in stderr.splitlines() if 'state stamps are' in line]
    assert len(warnings) == 1, stderr
    assert 'behind the node clock' in warnings[0] and 'use_sim_time' in warnings[0]
    assert 'e+09 s' in warnings[0]
