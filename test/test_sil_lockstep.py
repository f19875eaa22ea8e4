"""The SIL's lockstep executor: rclpy's callback order, one callback per turn, idle detection.

:class:`~quadrnn_ros.tools.sil_lockstep.LockstepExecutor` must run the callbacks of a graph in
the order rclpy's ``SingleThreadedExecutor`` runs them (node by node; within a node timers,
subscriptions, guard conditions, clients, services), report an idle executor only when
nothing is ready, and serve services and clients (the SIL's bring-up calls them). As in the
SIL, the nodes' QoS event handlers are detached (waitables are not supported).
"""

import pytest
from quadrnn_ros.tools.sil_executor import destroy, detach_event_handlers, matched, turn

pytestmark = pytest.mark.ros


def _graph(context, log, one_node):
    """Build a guard that publishes bursts on two topics and calls a service.

    The subscriptions and the service are on another node (``one_node``: on the same).
    """
    import rclpy
    from std_msgs.msg import Float64, UInt8
    from std_srvs.srv import Trigger
    talker = rclpy.create_node('lockstep_talker', context=context,
                               start_parameter_services=False)
    listener = talker if one_node else rclpy.create_node(
        'lockstep_listener', context=context, start_parameter_services=False)
    first = talker.create_publisher(Float64, '/lockstep_test/first', 100)
    second = talker.create_publisher(UInt8, '/lockstep_test/second', 100)
    client = talker.create_client(Trigger, '/lockstep_test/service')
    state = {'bursts': 0, 'futures': [], 'publishers': (first, second)}

    def burst():
        log.append(('guard', state['bursts']))
        state['bursts'] += 1
        for i in range(3):
            first.publish(Float64(data=float(10 * state['bursts'] + i)))
        second.publish(UInt8(data=state['bursts']))
        if state['bursts'] % 2 == 0:
            state['futures'].append(client.call_async(Trigger.Request()))
        if state['bursts'] < 6:
            guard.trigger()

    guard = talker.create_guard_condition(burst)
    listener.create_subscription(Float64, '/lockstep_test/first',
                                 lambda msg: log.append(('first', msg.data)), 100)
    listener.create_subscription(UInt8, '/lockstep_test/second',
                                 lambda msg: log.append(('second', msg.data)), 100)

    def serve(request, response):
        log.append(('service', state['bursts']))
        response.success, response.message = True, f'burst {state["bursts"]}'
        return response

    listener.create_service(Trigger, '/lockstep_test/service', serve)
    return talker, listener, guard, state


def _fly_graph(context, executor_class, one_node=True):
    import time
    log = []
    talker, listener, guard, state = _graph(context, log, one_node)
    nodes = (talker,) if one_node else (talker, listener)
    detached = [(node, detach_event_handlers(node)) for node in nodes]
    executor = executor_class(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 10.0
        client = next(iter(talker.clients))
        while not (all(publisher.get_subscription_count() for publisher in state['publishers'])
                   and client.service_is_ready() and matched(nodes)):
            assert time.monotonic() < deadline
            turn(executor)
        settled = time.monotonic() + 0.3  # the service's side of the client's topics
        while time.monotonic() < settled:
            turn(executor)
        guard.trigger()
        turns = 0
        while turn(executor, 0.0):
            turns += 1
            assert turns < 1000
        while turn(executor):   # the client's responses, futures: with the idle wait too
            turns += 1
        answers = [future.result().message for future in state['futures']]
        return log, answers, turns
    finally:
        executor.shutdown()
        for node, handlers in detached:
            destroy(node, handlers)


def test_it_runs_the_callbacks_in_the_order_of_rclpys_executor(ros_context):
    # One node (rclpy keeps several in a set: their order follows their memory addresses).
    from rclpy.executors import SingleThreadedExecutor
    from quadrnn_ros.tools.sil_lockstep import LockstepExecutor
    theirs, their_answers, their_turns = _fly_graph(ros_context, SingleThreadedExecutor)
    ours, our_answers, our_turns = _fly_graph(ros_context, LockstepExecutor)
    assert [entry[0] for entry in theirs].count('guard') == 6
    assert len([entry for entry in theirs if entry[0] == 'first']) == 18
    assert len([entry for entry in theirs if entry[0] == 'service']) == 3
    assert ours == theirs
    assert our_answers == their_answers
    # + the three responses and the done callbacks of their futures (rclpy tasks)
    assert our_turns == their_turns == len(theirs) + 6


def test_nodes_take_turns_in_the_order_they_were_added(ros_context):
    from quadrnn_ros.tools.sil_lockstep import LockstepExecutor
    runs = [_fly_graph(ros_context, LockstepExecutor, one_node=False) for _ in range(3)]
    log = runs[0][0]
    assert all(run[0] == log for run in runs)
    # The talker's guard was added first: after a burst it runs again before the listener
    # takes the burst's messages, which then come in their order.
    assert log[:2] == [('guard', 0), ('guard', 1)]
    firsts = [entry[1] for entry in log if entry[0] == 'first']
    assert firsts == sorted(firsts) and len(firsts) == 18
    assert len(runs[0][1]) == 3 and all(run[1] == runs[0][1] for run in runs)


def test_an_idle_executor_turns_false_and_a_node_with_a_waitable_is_refused(ros_context):
    import rclpy
    from rclpy.waitable import Waitable
    from quadrnn_ros.tools.sil_lockstep import LockstepExecutor
    node = rclpy.create_node('lockstep_idle', context=ros_context,
                             start_parameter_services=False)
    detached = detach_event_handlers(node)   # /parameter_events' QoS event handlers
    executor = LockstepExecutor(context=ros_context)
    executor.add_node(node)
    try:
        assert not turn(executor, 0.0)
        assert not turn(executor)          # waits IDLE_S, then polls once more
        waitable = Waitable(node.default_callback_group)
        node.add_waitable(waitable)
        with pytest.raises(RuntimeError, match='waitable'):
            turn(executor, 0.0)
        node.remove_waitable(waitable)
    finally:
        executor.shutdown()
        destroy(node, detached)
