"""What a SIL run records: the flight's time histories, the observer's weights, a rosbag.

:class:`Recorder` is a passive node's subscriptions (ground truth, inputs, reference,
setpoints, weight norms) paired by stamp into a :class:`Flight`; :class:`WeightSampler` reads
the in-process controller's output weights once per lockstep chunk; :class:`BagRecorder` writes
every topic to one rosbag2 MCAP file. Used by :mod:`quadrnn_ros.tools.sil`.
"""

from dataclasses import dataclass, field
import math
import os

import numpy as np

_NANO = 1_000_000_000


@dataclass
class Flight:
    """Time histories and results of one SIL flight.

    Attributes:
        time: (N,) [s] ground-truth stamps paired with a reference.
        position, ref_position: (N, 3) [m] ENU. velocity: (N, 3) [m/s] ENU.
        euler: (N, 3) true (roll, pitch, yaw) [rad]; ref_yaw: (N,) [rad].
        inputs: (N, 4) applied u1 [N], u2..u4 [N m].
        setpoint_time: (M,) [s]; setpoints: (M, 5) Joy axes [roll rad, pitch rad, thrust %,
            yaw rad, flag].
        metrics: the result dict (see :func:`run_sil`).
        weight_time: (K,) [s] simulated time of each observer sample (one per lockstep chunk;
            empty without an observer). output_weights: (K, n, 3) the position observer's
            output weights V (column i is the paper's v_i). weight_norms: name ('v', 'b', 'c',
            'w', 'delta') -> (K,) Frobenius norms. Read from the controller node in this
            process (the /quadrnn/weight_norms topic carries the norms only).
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    euler: np.ndarray
    ref_position: np.ndarray
    ref_yaw: np.ndarray
    inputs: np.ndarray
    setpoint_time: np.ndarray
    setpoints: np.ndarray
    metrics: dict = field(default_factory=dict)
    weight_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    output_weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    weight_norms: dict = field(default_factory=dict)


class WeightSampler:
    """Samples the controller node's position observer once per lockstep chunk (in-process)."""

    def __init__(self):
        self.time, self.v, self.norms = [], [], {}
        self._last_tick = None

    def sample(self, controller, sim):
        tick = sim.autopilot.tick
        if tick == self._last_tick:
            return
        self._last_tick = tick
        law = getattr(getattr(controller, 'supervisor', None), 'law', None)
        observer = getattr(law, 'observer', None)
        if observer is None:
            return
        self.time.append(sim.autopilot.time)
        self.v.append(np.array(observer.v))
        for name, value in observer.weight_norms().items():
            self.norms.setdefault(name, []).append(value)

    def attach(self, flight, until_s, since_s=None):
        """Give ``flight`` the samples in [since_s, until_s] [s] (since_s None: from the start)."""
        start = -math.inf if since_s is None else since_s - 1e-9
        keep = [i for i, t in enumerate(self.time) if start <= t <= until_s + 1e-9]
        if not keep:
            return
        flight.weight_time = np.array([self.time[i] for i in keep])
        flight.output_weights = np.array([self.v[i] for i in keep])
        flight.weight_norms = {name: np.array([values[i] for i in keep])
                               for name, values in self.norms.items()}


class Recorder:
    """Subscriptions of a passive node that keep what the metrics and plots need.

    Every subscription takes the serialized message and decodes what it keeps
    (``cdr.decode_*``: a few struct reads instead of a Python message per message).
    """

    def __init__(self, node):
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from quadrnn_ros.common import dji
        from quadrnn_ros.nodes import cdr, conversions
        from quadrnn_ros.nodes.sim_publishers import TOPIC_SIM_INPUTS
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Joy
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.truth = {}
        self.reference = {}
        self.inputs = {}
        self.setpoints = []
        self.weights_max_abs = 0.0
        self.max_error = 0.0
        self._max_abs_index = dji.WEIGHT_NORMS_LAYOUT.index('max_abs')
        self._conversions, self._cdr = conversions, cdr
        quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
        for msg_type, topic, callback in (
                (Odometry, dji.TOPIC_SIM_GROUND_TRUTH, self._on_truth),
                (MultiDOFJointTrajectory, dji.TOPIC_REFERENCE, self._on_reference),
                (WrenchStamped, TOPIC_SIM_INPUTS, self._on_inputs),
                (Joy, dji.TOPIC_SETPOINT, self._on_setpoint),
                (Float64MultiArray, dji.TOPIC_WEIGHT_NORMS, self._on_weights)):
            # A passive recorder: no QoS event handlers (each is a waitable in every turn).
            node.create_subscription(msg_type, topic, callback, qos, raw=True,
                                     event_callbacks=quiet)

    @staticmethod
    def _ns(stamp):
        return stamp.sec * _NANO + stamp.nanosec

    def _on_truth(self, data):
        msg = self._cdr.decode_odometry(data)
        position, velocity, euler, _ = self._conversions.odometry_to_state(msg)
        key = self._ns(msg.header.stamp)
        self.truth[key] = (position, velocity, euler)
        ref = self.reference.get(key)
        if ref is not None:
            self.max_error = max(self.max_error, float(np.linalg.norm(position - ref[0])))

    def _on_reference(self, data):
        reference, stamp = self._conversions.msg_to_reference(self._cdr.decode_reference(data))
        key = int(round(stamp * _NANO))
        self.reference[key] = (np.array(reference.position), reference.yaw)
        truth = self.truth.get(key)
        if truth is not None:
            self.max_error = max(self.max_error,
                                 float(np.linalg.norm(truth[0] - reference.position)))

    def _on_inputs(self, data):
        header, force, torque = self._cdr.decode_wrench_stamped(data)
        self.inputs[self._ns(header.stamp)] = (force[2], torque[0], torque[1], torque[2])

    def _on_setpoint(self, data):
        sec, nanosec, axes = self._cdr.decode_joy(data)
        if len(axes) == 5:
            self.setpoints.append(((sec * _NANO + nanosec) / _NANO, list(axes)))

    def _on_weights(self, data):
        values = self._cdr.decode_float64_array(data)
        if len(values) > self._max_abs_index:
            value = float(values[self._max_abs_index])
            self.weights_max_abs = max(self.weights_max_abs, value) \
                if math.isfinite(value) else math.inf

    def flight(self, until_ns=None, since_ns=None):
        """Return a :class:`Flight` of the samples that have both truth and reference.

        ``until_ns``, ``since_ns``: keep the samples stamped in [since_ns, until_ns] [ns] only.
        """
        keys = sorted(k for k in set(self.truth) & set(self.reference)
                      if (until_ns is None or k <= until_ns)
                      and (since_ns is None or k >= since_ns))
        zero4 = (0.0, 0.0, 0.0, 0.0)
        limit = math.inf if until_ns is None else until_ns / _NANO + 1e-9
        start = -math.inf if since_ns is None else since_ns / _NANO - 1e-9
        kept = [(t, a) for t, a in self.setpoints if start <= t <= limit]
        setpoint_time = np.array([t for t, _ in kept])
        setpoints = np.array([a for _, a in kept]).reshape(-1, 5)
        return Flight(
            time=np.array([k / _NANO for k in keys]),
            position=np.array([self.truth[k][0] for k in keys]).reshape(-1, 3),
            velocity=np.array([self.truth[k][1] for k in keys]).reshape(-1, 3),
            euler=np.array([self.truth[k][2] for k in keys]).reshape(-1, 3),
            ref_position=np.array([self.reference[k][0] for k in keys]).reshape(-1, 3),
            ref_yaw=np.array([self.reference[k][1] for k in keys]),
            inputs=np.array([self.inputs.get(k, zero4) for k in keys]).reshape(-1, 4),
            setpoint_time=setpoint_time, setpoints=setpoints)


class BagRecorder:
    """Raw (serialized) subscriptions to every topic, written to one rosbag2 MCAP file.

    rosbags writes a rosbag2 directory (``<name>/<name>.mcap`` + ``metadata.yaml``) into a
    temporary folder; :meth:`close` moves the MCAP file to the requested path (one self-contained
    file: Foxglove, PlotJuggler and ``ros2 bag info`` read it without the metadata).
    Timestamps are simulated time [ns].
    """

    def __init__(self, node, path, now_ns):
        import tempfile
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
        if os.path.exists(path):
            raise ValueError(f'{path} exists; the recorder does not overwrite files')
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise ValueError(f'cannot record to {path}: folder {folder} does not exist')
        self._temporary = tempfile.mkdtemp(prefix='quadrnn_sil_bag_', dir=folder)
        self._bag = os.path.join(self._temporary, 'flight')
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self._bag, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
        self._node = node
        self._now_ns = now_ns
        self._connections = {}
        self._qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.messages = 0
        self.path = path

    def subscribe_all(self):
        """Subscribe (raw) to every topic currently in the graph; return their names."""
        import importlib
        names = []
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._connections or topic.startswith('/parameter_events') \
                    or topic == '/rosout':
                continue
            msgtype = types[0]
            if msgtype not in self._typestore.fielddefs:
                raise ValueError(f'cannot record {topic}: rosbags does not know {msgtype}')
            connection = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
            self._connections[topic] = connection
            qos = self._latched if topic.endswith('/path') else self._qos
            package, kind, name = msgtype.split('/')
            msg_class = getattr(importlib.import_module(f'{package}.{kind}'), name)
            self._node.create_subscription(
                msg_class, topic,
                lambda data, c=connection: self._write(c, data), qos, raw=True,
                event_callbacks=self._quiet)
            names.append(topic)
        return names

    def _write(self, connection, data):
        try:
            self._writer.write(connection, self._now_ns(), data)
        except Exception as error:  # noqa: BLE001 - any writer failure ends the run clearly
            raise RuntimeError(f'recording {connection.topic} to {self.path} failed: '
                               f'{error!r}') from error
        self.messages += 1

    def close(self, keep=True):
        """Finish the MCAP file and move it to :attr:`path` (``keep=False``: discard it).

        Raises:
            RuntimeError: if the file cannot be finished or moved.
        """
        import shutil
        try:
            self._writer.close()
            if keep:
                os.replace(os.path.join(self._bag, 'flight.mcap'), self.path)
        except Exception as error:  # noqa: BLE001 - report any writer failure clearly
            if keep:
                raise RuntimeError(f'writing {self.path} failed: {error!r}') from error
        finally:
            shutil.rmtree(self._temporary, ignore_errors=True)
