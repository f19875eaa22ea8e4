"""The bridge node's websocket link to rosbridge_server on the Manifold, through roslibpy.

:class:`RosbridgeLink` owns the connection (rosbridge v2 protocol): it connects, and reconnects
with exponential back-off (``reconnect_initial_delay`` doubling up to ``reconnect_max_delay``);
it takes every connection that opens, also one that opened before its handlers were attached;
on each it subscribes to the dji_sdk telemetry (``throttle_rate.<key>``, ``queue_length.<key>``)
and advertises the setpoint topic; it hands every incoming websocket message to its owner; it
drops a link that has been silent for ``link_timeout`` (so that it is reconnected); and it sends
messages and service calls. roslibpy runs its Twisted reactor on a thread of its own, started
by :meth:`RosbridgeLink.connect`: connection events and incoming messages run there.
"""

import sys
import time

from quadrnn_ros.common import dji, rosbridge


class RosbridgeLink:
    """The roslibpy connection of one bridge node.

    Args:
        values: the bridge's parameter values (host, port, delays, link timeout, throttling).
        lock: the owner's lock; the link state is changed under it.
        logger: the owner's rclpy logger.
        on_message: ``on_message(payload, proto, original)``, called on the reactor thread for
            every incoming websocket message (``original``: the connection's own handler).
        on_up: ``on_up()``, called on the reactor thread once a new connection is set up.

    Attributes:
        proto: the open connection, or None while the link is down.
        state: 'connecting', 'up' or 'down'.
        connects: connections taken; losses: connections lost after being taken.
        last_rx: ``time.monotonic()`` of the latest message (or of the latest connect).
        closing: True once :meth:`close` was called.
    """

    def __init__(self, values, lock, logger, on_message, on_up):
        """Store the settings; nothing connects before :meth:`connect`."""
        self._values = values
        self._lock = lock
        self._logger = logger
        self._on_message = on_message
        self._on_up = on_up
        self.connects = 0
        self.losses = 0
        self.last_rx = time.monotonic()
        self._call_id = 0
        self.proto = None
        self.state = 'connecting'
        self._taken_proto = None  # the connection _on_ready last set up (reactor thread only)
        self.closing = False
        self._ros = None
        self._roslibpy = None

    def connect(self):
        """Start connecting (and the Twisted reactor, on its own thread)."""
        import roslibpy  # the Twisted reactor starts here, not at import of this module

        self._roslibpy = roslibpy
        ros = roslibpy.Ros(self._values['host'], self._values['port'])
        factory = ros.factory
        factory.initialDelay = self._values['reconnect_initial_delay']
        factory.maxDelay = self._values['reconnect_max_delay']
        factory.factor = 2.0
        factory.resetDelay()
        self._ros = ros
        factory.manager.run()
        # roslibpy.Ros has already queued the connection; it may open before handlers added
        # from this thread exist (then its 'ready' would be missed and the link never used).
        # Attach them on the reactor thread, where every factory event runs, and take a
        # connection that is already open there.
        from twisted.internet import reactor

        reactor.callFromThread(self._attach, factory)

    def _attach(self, factory):
        """Reactor thread: follow the factory's connections, including one already open."""
        factory.on('ready', self._on_ready)
        factory.on('close', self._on_close)
        # Now if already open, else once more at the first 'ready' (_on_ready takes a connection
        # once). A handler of its own: roslibpy keys listeners by function, so passing
        # self._on_ready here would replace the lasting one above with a one-shot one.
        factory.on_ready(lambda proto: self._on_ready(proto))

    def _on_ready(self, proto):
        """Reactor thread: a connection opened; take its messages, subscribe, advertise."""
        if self.closing or proto is self._taken_proto:
            return
        self._taken_proto = proto
        original = proto.on_message

        def on_message(payload):
            self._on_message(payload, proto, original)

        proto.on_message = on_message
        message = self._roslibpy.Message
        for entry in rosbridge.TELEMETRY:
            proto.send_ros_message(message({
                'op': 'subscribe', 'id': f'subscribe:{entry.topic}', 'topic': entry.topic,
                'type': entry.ros_type,
                'throttle_rate': self._values['throttle_rate.' + entry.key],
                'queue_length': self._values['queue_length.' + entry.key]}))
        proto.send_ros_message(message({
            'op': 'advertise', 'id': f'advertise:{dji.TOPIC_SETPOINT}',
            'topic': dji.TOPIC_SETPOINT, 'type': rosbridge.SETPOINT_TYPE}))
        with self._lock:
            self.proto = proto
            self.state = 'up'
            self.connects += 1
            self.last_rx = time.monotonic()
        self._logger.info(f'rosbridge link up (connection {self.connects})')
        self._on_up()

    def _on_close(self, proto):
        """Reactor thread: the connection was lost; roslibpy reconnects with back-off."""
        with self._lock:
            was_up = self.proto is not None
            self.proto = None
            self.state = 'down'
            if was_up:
                self.losses += 1
        if was_up and not self.closing:
            self._logger.warning('rosbridge link lost; reconnecting')

    def check(self):
        """Drop a connection that has gone silent, so that it is reconnected."""
        proto = self.proto
        if proto is None or time.monotonic() - self.last_rx <= self._values['link_timeout']:
            return
        self._logger.warning(f"no message from rosbridge for {self._values['link_timeout']}"
                             ' s; dropping the link', throttle_duration_sec=5.0)
        with self._lock:
            self.last_rx = time.monotonic()
        from twisted.internet import reactor

        reactor.callFromThread(proto.dropConnection, True)

    def send(self, proto, message):
        """Send one rosbridge message (a dict) on the connection ``proto``."""
        proto.send_ros_message(self._roslibpy.Message(message))

    def call(self, proto, service, args, callback, errback):
        """Call a ROS 1 service on ``proto``; its answer goes to ``callback`` or ``errback``."""
        with self._lock:
            self._call_id += 1
            call_id = f'call_service:{service}:{self._call_id}'
        proto.send_ros_service_request(self._roslibpy.Message({
            'op': 'call_service', 'id': call_id, 'service': service, 'args': args}),
            callback, errback)

    def close(self):
        """Stop reconnecting and close the connection."""
        self.closing = True
        ros = self._ros
        if ros is not None:
            from twisted.internet import reactor

            # Twisted is not thread-safe: the connector belongs to the reactor thread.
            reactor.callFromThread(ros.factory.stopTrying)
            proto = self.proto
            self.proto = None
            if proto is not None:
                proto.send_close()


def stop_reactor():
    """Stop roslibpy's Twisted reactor thread if this process started it."""
    reactor = sys.modules.get('twisted.internet.reactor')
    if reactor is not None and reactor.running:
        reactor.callFromThread(reactor.stop)
