"""The bridge node's handle on its link process (:mod:`quadrnn_ros.nodes.bridge_link`).

:class:`LinkProcess` starts ``python -m quadrnn_ros.nodes.bridge_link`` with one end of a local
socket pair, on the node's ROS domain; it sends commands (a service call, close) as
JSON lines and keeps the latest ``stats`` the link process sends back (counters, link state,
clock estimate), read by a thread of its own. Closing the node's end of the socket (or the
node's process ending, however it ends) ends the link process.
"""

import json
import os
import socket
import subprocess
import sys
import threading
import time

from quadrnn_ros.common import rosbridge

#: Seconds the link process gets to close its websocket before it is killed.
CLOSE_TIMEOUT = 3.0


class LinkProcess:
    """The link process of one bridge node.

    Args:
        values: the bridge's parameter values.
        name, namespace: the node's; the link process's node is ``<name>_link``.
        domain_id: the node's ROS domain (the link process publishes on it).
        logger: the node's rclpy logger.
    """

    def __init__(self, values, name, namespace, domain_id, logger):
        """Start the link process (it connects to rosbridge by itself)."""
        self._logger = logger
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._calls = {}  # request id -> [threading.Event, answer]
        self._next_id = 0
        self.stats = {'state': 'connecting', 'connected': False, 'telemetry_age_s': 0.0,
                      'connects': 0, 'losses': 0,
                      'received': {entry.key: 0 for entry in rosbridge.TELEMETRY}, 'drops': {},
                      'status_messages': {}, 'setpoints_forwarded': 0,
                      'setpoints_rejected': 0, 'brakes_sent': 0,
                      'brake_silence_s': None, 'authority_held': False, 'offset_ns': None,
                      'rtt_ns': None, 'latest_rtt_ns': None, 'samples': 0}
        self._stats_time = time.monotonic()
        self._sock, theirs = socket.socketpair()
        settings = {'values': values, 'name': f'{name}_link', 'namespace': namespace}
        env = dict(os.environ, ROS_DOMAIN_ID=str(int(domain_id)))
        try:
            self.process = subprocess.Popen(
                [sys.executable, '-m', 'quadrnn_ros.nodes.bridge_link', str(theirs.fileno()),
                 json.dumps(settings)], pass_fds=[theirs.fileno()], env=env)
        finally:
            theirs.close()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def snapshot(self):
        """Return (the latest stats, seconds since they came)."""
        with self._lock:
            return self.stats, time.monotonic() - self._stats_time

    def _lines(self):
        """Yield the link process's lines until its end of the socket closes (or resets)."""
        stream = self._sock.makefile('rb')
        try:
            yield from stream
        except OSError:  # reset: the link process ended with a command of ours unread
            pass

    def _read(self):
        for line in self._lines():
            try:
                message = json.loads(line)
            except ValueError:
                continue
            if message.get('op') == 'stats':
                with self._lock:
                    self.stats, self._stats_time = message, time.monotonic()
            elif message.get('op') == 'response':
                with self._lock:
                    call = self._calls.get(message.get('id'))
                if call is not None:
                    call[1] = message
                    call[0].set()
        if not self._closed:
            self._logger.error('the link process ended; the bridge carries nothing now')

    def send(self, message):
        """Send one command (a dict); False if the link process is gone."""
        data = (json.dumps(message) + '\n').encode('utf-8')
        try:
            with self._send_lock:
                self._sock.sendall(data)
        except OSError:
            return False
        return True

    def call(self, service, args, kind, timeout):
        """Call a ROS 1 service through the link; return (values, error), error None on success.

        ``kind``: 'authority' or 'task' (the link process updates its watchdog state on
        success) or 'plain'. ``(None, 'timeout')`` after ``timeout`` seconds.
        """
        event = threading.Event()
        with self._lock:
            self._next_id += 1
            request = self._next_id
            self._calls[request] = call = [event, None]
        try:
            if not self.send({'op': 'call', 'id': request, 'kind': kind, 'service': service,
                              'args': args}):
                return None, 'the link process is not running'
            if not event.wait(timeout):
                return None, 'timeout'
            return call[1].get('values'), call[1].get('error')
        finally:
            with self._lock:
                self._calls.pop(request, None)

    def close(self):
        """Close the link (the websocket first), wait for the process, then free the socket."""
        if self._closed:
            return
        self._closed = True
        self.send({'op': 'close'})
        try:
            self.process.wait(CLOSE_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        self._reader.join(1.0)
