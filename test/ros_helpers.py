"""Helpers the node tests share (test infrastructure, not part of the package)."""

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
