"""The executor side of a SIL run: discovery, crosstalk check and one executor turn at a time.

All nodes of a :mod:`quadrnn_ros.tools.sil` run share one
:class:`~quadrnn_ros.tools.sil_lockstep.LockstepExecutor` (an rclpy ``SingleThreadedExecutor``
with a lighter wait); the runner turns it one callback at a time
(:func:`turn`) and advances the lockstep sim when it is idle.
"""

import os
import time


#: Wall time [s] without any ready callback after which the SIL executor counts as idle.
IDLE_S = 0.005


def detach_event_handlers(node):
    """Take a node's QoS event handlers out of the executor's wait set.

    rclpy gives every publisher and subscription default handlers that only log a QoS or type
    mismatch; each is one more waitable in every executor turn, and with the controller's 30
    they cost a large share of a lockstep run's wall time. The SIL graph is fixed and checked
    by :func:`wait_for_graph`, so they are not needed; they stay owned by their publisher or
    subscription and are destroyed with it.
    """
    from rclpy.event_handler import EventHandler
    detached = [waitable for waitable in node.waitables if isinstance(waitable, EventHandler)]
    for waitable in detached:
        node.remove_waitable(waitable)
    return detached


def destroy(node, detached):
    """Destroy a node after giving back its detached handlers (rclpy removes them again)."""
    for waitable in detached:
        node.add_waitable(waitable)
    node.destroy_node()


def check_alone(sim):
    """Raise RuntimeError if another ROS graph shares this run's domain.

    Another simulator (a second /clock publisher) or controller (a second setpoint publisher)
    on the same ``ROS_DOMAIN_ID`` would feed this run its messages: the results would be
    meaningless (seen in practice as lockstep timeouts and failsafe brakes).
    """
    from quadrnn_ros.common import dji
    clocks = sim.count_publishers('/clock')
    setpoints = sim.count_publishers(dji.TOPIC_SETPOINT)
    if clocks > 1 or setpoints > 1:  # this run's sim and controller only
        raise RuntimeError(
            f'another ROS graph shares ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")} '
            f'({clocks} /clock and {setpoints} setpoint publishers): run with a distinct '
            'ROS_DOMAIN_ID (e.g. one per worker)')


def matched(nodes):
    """Return True once the publishers and subscriptions of ``nodes`` are matched both ways.

    That is, each publisher to at least as many subscriptions and each subscription to at
    least as many publishers as ``nodes`` hold on its topic (what other processes hold is not
    waited for). Until then DDS may deliver a message later than the publishing call (seen
    right after discovery: a subscription found nothing ready after a publication), which the
    lockstep runner, polling for idleness, would take for an unanswered chunk.
    """
    nodes = list(nodes)
    subscriptions, publishers = {}, {}
    for node in nodes:
        for subscription in node.subscriptions:
            topic = subscription.topic_name
            subscriptions[topic] = subscriptions.get(topic, 0) + 1
        for publisher in node.publishers:
            publishers[publisher.topic_name] = publishers.get(publisher.topic_name, 0) + 1
    for node in nodes:
        for publisher in node.publishers:
            if publisher.get_subscription_count() < subscriptions.get(publisher.topic_name, 0):
                return False
        for subscription in node.subscriptions:
            if subscription.handle.get_publisher_count() < publishers.get(
                    subscription.topic_name, 0):
                return False
    return True


def wait_for_graph(executor, sim, nodes, timeout=10.0):
    """Spin until every publisher the flight needs is matched (in-process discovery)."""
    from quadrnn_ros.common import dji
    deadline = time.monotonic() + timeout
    controller = nodes['controller']
    while time.monotonic() < deadline:
        check_alone(sim)
        ready = (sim.connected()
                 and controller.count_publishers(dji.TOPIC_REFERENCE) > 0
                 and nodes['trajectory'].reference_pub.get_subscription_count() > 0
                 and matched(nodes.values()))
        if ready:
            return
        turn(executor)
    raise RuntimeError('SIL nodes did not discover each other within '
                       f'{timeout} s (is ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST set?)')


def _run_one(executor, timeout):
    """Run one ready callback within ``timeout`` [s]; return False on rclpy's timeout."""
    from rclpy.executors import TimeoutException
    try:
        handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=timeout)
    except TimeoutException:
        return False
    handler()
    if handler.exception() is not None:
        raise handler.exception()
    return True


def turn(executor, timeout=IDLE_S):
    """Run one ready callback; return False only if the executor is really idle.

    ``timeout``: wall seconds to wait for a callback to become ready. The flight loop of
    :func:`quadrnn_ros.tools.sil.fly` passes 0: every node is in its process and DDS delivers
    in-process messages, service requests and responses within the publishing call, so a
    poll that finds nothing means nothing will come (measured: the same numbers and the same
    unanswered chunks as with 5 ms, which cost 1.6 s of the demo's 320 unanswered chunks);
    discovery, which happens in the middleware's threads, is awaited with :data:`IDLE_S`.
    A :class:`~quadrnn_ros.tools.sil_lockstep.LockstepExecutor` waits up to ``timeout`` once,
    then polls once more; any other rclpy executor goes through its
    ``wait_for_ready_callbacks``:

    rclpy reports a timeout also after it has yielded work (when its timeout timer expired
    while the wait set was built or the callbacks ran), so a timeout is confirmed by polls
    without timeout: the second one is a fresh wait that must find nothing ready.
    """
    lockstep_turn = getattr(executor, 'turn', None)
    if lockstep_turn is not None:
        return lockstep_turn(timeout)
    return _run_one(executor, timeout) or _run_one(executor, 0.0) or _run_one(executor, 0.0)
