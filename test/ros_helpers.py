"""Helpers the node tests share (test infrastructure, not part of the package)."""

import threading
import time


def spin_until(executor, condition, timeout=5.0):
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` [s] of wall time passed.

    Returns the last value of ``condition()`` (falsy on a timeout: the caller asserts).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.002)
    return condition()


class Spinner:
    """Spin an executor on a daemon thread until :meth:`stop`.

    ``spin_once`` in a loop rather than ``spin()``: ``MultiThreadedExecutor.shutdown()`` destroys
    its guard condition without waiting for a spinning thread, so the thread stops first.
    """

    def __init__(self, executor):
        """Start spinning ``executor``."""
        self.executor = executor
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self._spinning:
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self, timeout=5.0):
        """Stop and join the thread (no callback may run on a node destroyed after this)."""
        self._spinning = False
        self._thread.join(timeout)
