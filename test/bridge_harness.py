"""Test infrastructure: the bridge, controller and trajectory nodes against the test server.

As deployed, each in a process of its own: the test server (the simulated M100 behind a
rosbridge v2 websocket, :class:`rosbridge_server.RemoteServer`), the controller and the
trajectory generator (``python -m quadrnn_ros ...``); the bridge node runs in the test process on
a MultiThreadedExecutor (so its counters can be read; its link process is its child, as
deployed), with a probe node on an executor of its own that records the
reference and the setpoints. All on wall time, as on the drone (no /clock); or, with
``lockstep``, on the server's paced clock (see :mod:`rosbridge_server`): the controller and the
trajectory generator then run with use_sim_time on the /clock the server publishes, so that a
process starved of CPU pauses the flight instead of reading as link latency. The bridge stays
on wall time (it refuses use_sim_time): its offset estimate and the server's stamps put the
telemetry on the flight's clock, its watchdog and link checks run on wall time.
"""

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
from quadrnn_ros.common import dji
from quadrnn_ros.common.params import config_dir
from quadrnn_ros.nodes import conversions
from quadrnn_ros.tools.cli import stop_process
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import call_service, Spinner, wait_for
from rosbridge_server import DELIVERED_PATH, RemoteServer
from sensor_msgs.msg import Joy
from trajectory_msgs.msg import MultiDOFJointTrajectory

#: Control period of the controller [s] (config/controller.yaml: 50 Hz).
CONTROL_PERIOD = 0.02
#: Lockstep: how far [s] the vehicle may run past the newest setpoint's stamp, beyond the
#: injected one-way latency and jitter: one control period (the time between setpoints) and
#: 10 ms for the processes' own work. A setpoint later than that holds the vehicle.
LOCKSTEP_MARGIN = CONTROL_PERIOD + 0.010
#: Lockstep flights: the bridge's parameters that run on wall time. The vehicle holds (and
#: sends nothing) while the controller is starved, up to the server's hold_limit, and the
#: controller sends nothing while it is starved: the defaults (0.5 s, 0.15 s) would read a long
#: hold as a silent link and a starved controller as a silent one, whose watchdog brake,
#: reaching the vehicle just after the controller's next setpoint, would be flown.
LOCKSTEP_BRIDGE = {'link_timeout': 2.0, 'setpoint_timeout': 1.0}


def _start(executable, values):
    """Start ``python -m quadrnn_ros <executable>`` with config/<executable>.yaml + overrides."""
    command = [sys.executable, '-m', 'quadrnn_ros', executable, '--ros-args', '--params-file',
               os.path.join(config_dir(), executable + '.yaml')]
    for name, value in values.items():
        command += ['-p', f'{name}:={json.dumps(value)}']
    # BRIDGE_TEST_LOG names a file for the nodes' output (debugging a flight); else it is dropped.
    log = open(os.environ.get('BRIDGE_TEST_LOG', os.devnull), 'a')
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)


def _params(values):
    return [Parameter(name, value=value) for name, value in (values or {}).items()]


class Flight:
    """The nodes of one test flight and what they did (see the module docstring)."""

    def __init__(self, context, server, bridge=None, controller=None, trajectory=None,
                 fly=True, lockstep=False):
        """Start the server and the nodes (controller and trajectory only with ``fly``).

        ``lockstep``: the server was made with ``make_server(..., lockstep=True)``; the
        controller and trajectory nodes run on its /clock.
        """
        from quadrnn_ros.nodes.bridge_node import BridgeNode

        self.server = server
        port = server.start()
        self.context = context
        self.nodes = []
        values = {'port': port}
        if lockstep:
            values.update(LOCKSTEP_BRIDGE)
        values.update(bridge or {})
        self.bridge = BridgeNode(context=context, parameter_overrides=_params(values))
        self.nodes.append(self.bridge)
        self.processes = []
        if fly:
            clock = {'use_sim_time': True} if lockstep else {}
            values = dict({'relative_start': True, 'start_time': 1.0}, **clock)
            values.update(trajectory or {})
            self.processes = [_start('controller', dict(clock, **(controller or {}))),
                              _start('trajectory', values)]
        self.probe = rclpy.create_node('flight_probe', context=context)
        self.nodes.append(self.probe)
        self.references = []  # (stamp [s], position (3,))
        self.setpoints = []  # (stamp [s]: the controller's tick time, axes)
        self._lock = threading.Lock()
        self.probe.create_subscription(MultiDOFJointTrajectory, dji.TOPIC_REFERENCE,
                                       self._on_reference, 10)
        self.probe.create_subscription(Joy, dji.TOPIC_SETPOINT, self._on_setpoint, 10)
        self._delivered = None
        if lockstep:
            # Report each position the bridge delivers, so that the vehicle waits for a
            # starved bridge (rosbridge_server's lockstep).
            from geometry_msgs.msg import PointStamped
            from websockets.sync.client import connect

            self._delivered = connect(f'ws://127.0.0.1:{port}{DELIVERED_PATH}').__enter__()
            self.probe.create_subscription(PointStamped, dji.TOPIC_LOCAL_POSITION,
                                           self._on_position, 10)
        # Two executors: the bridge's services may block a thread while dji_sdk answers; the
        # probe, which paces the lockstep with its delivery reports, waits on its own small
        # wait set instead of the bridge node's (its services and parameter services).
        self.executor = MultiThreadedExecutor(num_threads=2, context=context)
        self.executor.add_node(self.bridge)
        self.probe_executor = SingleThreadedExecutor(context=context)
        self.probe_executor.add_node(self.probe)
        self._spinners = [Spinner(self.executor), Spinner(self.probe_executor)]

    def _on_reference(self, msg):
        reference, stamp = conversions.msg_to_reference(msg)
        with self._lock:
            self.references.append((stamp, np.array(reference.position, dtype=float)))

    def _on_position(self, msg):
        try:
            self._delivered.send(str(msg.header.stamp.sec * 1_000_000_000
                                     + msg.header.stamp.nanosec))
        except Exception:  # noqa: BLE001 - the server is gone: the flight is ending
            pass

    def _on_setpoint(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            self.setpoints.append((stamp, list(msg.axes)))

    def wait_for(self, predicate, timeout, what):
        """Poll ``predicate()`` until true; AssertionError after ``timeout`` s."""
        wait_for(predicate, timeout, what)

    def call(self, service_type, name, request, timeout=10.0):
        """Call a ROS 2 service from the probe node; return the response."""
        return call_service(self.probe, service_type, name, request, timeout)

    def wait_clock(self, t, timeout, what='the flight', stalled=30.0):
        """Wait until the server's clock (:meth:`RemoteServer.clock`) reads ``t`` [s].

        AssertionError after ``timeout`` wall seconds, or once the clock stood still for
        ``stalled`` wall seconds (a flight that stopped, not one a starved machine slowed).
        """
        started = time.monotonic()
        last, moved = self.server.clock(), started
        while (now := self.server.clock()) < t:
            wall = time.monotonic()
            if now > last:
                last, moved = now, wall
            assert wall - moved < stalled, f'{what}: the clock stood still for {stalled:g} s'
            assert wall - started < timeout, f'timed out waiting for {what}'
            time.sleep(0.05)

    def tracking_error(self, start, end, snapshot=None):
        """Return the true position minus the reference (N, 3) [m] over clock times [start, end].

        The clock is the server's (wall time, or the lockstep clock); ``snapshot``: one taken
        already (else one is taken now).
        """
        with self._lock:
            references = list(self.references)
        snapshot = snapshot if snapshot is not None else self.server.snapshot()
        truth = [(t, np.array(p)) for t, p in snapshot['truth'] if start <= t <= end]
        ref_t = np.array([t for t, _ in references])
        ref_p = np.array([p for _, p in references])
        times = np.array([t for t, _ in truth])
        keep = (times >= ref_t[0]) & (times <= ref_t[-1])
        position = np.array([p for _, p in truth])[keep]
        reference = np.column_stack([np.interp(times[keep], ref_t, ref_p[:, i])
                                     for i in range(3)])
        return position - reference

    def close(self):
        """Stop the executor, destroy the nodes, stop the processes and the server."""
        for process in self.processes:
            stop_process(process)
        for spinner in self._spinners:
            spinner.stop()
        time.sleep(0.2)  # nor one still running on the executor's worker threads
        self.executor.shutdown(timeout_sec=5.0)
        self.probe_executor.shutdown(timeout_sec=5.0)
        for node in self.nodes:
            node.destroy_node()
        if self._delivered is not None:
            self._delivered.close()
        self.server.stop()


def make_server(latency=0.0, jitter=0.0, lockstep=False, **m100):
    """Return a test server in a subprocess (keyword arguments go to ``M100``).

    ``lockstep``: pace the vehicle (slack: the one-way latency and jitter plus
    :data:`LOCKSTEP_MARGIN`) and publish /clock (see :mod:`rosbridge_server`).
    """
    if lockstep:
        m100['lockstep'] = {'slack': latency + jitter + LOCKSTEP_MARGIN}
        return RemoteServer(latency=latency, jitter=jitter, publish_clock=True, **m100)
    return RemoteServer(latency=latency, jitter=jitter, **m100)
