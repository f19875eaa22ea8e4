"""Small helpers shared by the command-line tools (evaluate, campaign, bench): no ROS."""

import argparse
import math
import signal
import subprocess


def json_safe(value):
    """Return ``value`` with every non-finite float replaced by None, recursively.

    JSON has no NaN or inf; dicts (keys as strings), lists and tuples are walked (tuples become
    lists); numpy floats count as floats.
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


def int_at_least(minimum):
    """Return an argparse ``type`` accepting integers >= ``minimum``."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f'must be >= {minimum}, got {value}')
        return value
    return parse


def positive_float(text):
    """Argparse ``type``: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text!r}')
    return value


def stop_process(process, timeout=10.0):
    """Stop a child process: SIGINT (a clean ROS shutdown), then SIGKILL after ``timeout`` [s].

    Does nothing to a process that has already exited; returns its exit status.
    """
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode
