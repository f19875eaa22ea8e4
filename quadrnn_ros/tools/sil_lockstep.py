"""The executor of a SIL run: rclpy's single-threaded semantics with a lighter wait.

:class:`LockstepExecutor` is what :func:`quadrnn_ros.tools.sil.fly` spins its nodes with, one
callback per :func:`quadrnn_ros.tools.sil_executor.turn`.
"""

import collections
import inspect

from rclpy.executors import (ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription

_TIMER, _SUBSCRIPTION, _GUARD, _CLIENT, _SERVICE = range(5)


class LockstepExecutor(SingleThreadedExecutor):
    """A ``SingleThreadedExecutor`` whose :meth:`turn` runs one ready callback, cheaply.

    rclpy's executor rebuilds its wait set from scratch on every wait (a context manager per
    entity, about 60 in a SIL run), wraps every callback in a Task and coroutine, and triggers
    its own guard condition twice per callback, which makes the next wait return at once: in a
    lockstep run that plumbing cost more than the three nodes' own work. :meth:`turn` keeps
    rclpy's semantics for what runs when: one wait collects what is ready, then the ready
    entities run one per turn, node by node, within a node timers (if still ready when their
    turn comes), subscriptions, guard conditions, clients and services, each in creation
    order; tasks (future callbacks, coroutines) run before the next wait. The nodes take turns
    in the order they were added (rclpy's executor keeps them in a set, so its order follows
    their memory addresses, which any change of the code may shuffle). The wait set is reused
    until a node creates or destroys an entity (rclpy wakes the executor then) or a node is
    added or removed; callbacks run directly (a coroutine callback goes through rclpy's own
    handler). Node waitables (action
    servers and clients, QoS event handlers that :func:`detach_event_handlers` did not take
    out) are not supported: :meth:`turn` raises RuntimeError if a node has one.

    Unlike rclpy's ``wait_for_ready_callbacks`` there is no cached generator that a change of
    timeout throws away half-consumed: with rclpy, a wait that overran its timeout (a process
    descheduled for a few ms on a loaded machine) made :func:`turn` poll again with another
    timeout, which dropped the rest of the batch and re-ordered the callbacks of the next one,
    so the same seed flew slightly different numbers run to run.
    """

    def __init__(self, *, context=None):
        """Create the executor on ``context`` (None: rclpy's default context)."""
        super().__init__(context=context)
        self._ready = collections.deque()
        self._graph = None      # the entity lists of the cached wait set
        self._wait_set = None
        self._adds = self._lookup = self._guards = None
        self._coroutine = {}    # entity -> whether its callback is a coroutine function
        self._takes = {}        # subscription -> what _run takes its messages with
        self._graph_changed = True   # set by wake(): an entity was created or destroyed
        self._order = []             # the nodes, in the order they were added
        self._nodes_waited = None

    def _gather(self):
        """Return [(node, timers, subscriptions, guards, clients, services)] of every node."""
        graph = []
        for node in self.get_nodes():
            for _ in node.waitables:
                raise RuntimeError(f'LockstepExecutor: node {node.get_name()} has a waitable '
                                   '(not supported)')
            graph.append((node, list(node.timers), list(node.subscriptions), list(node.guards),
                          list(node.clients), list(node.services)))
        return graph

    def add_node(self, node):
        """Add ``node``; its callbacks come after those of the nodes added before it."""
        added = super().add_node(node)
        if added:
            self._order.append(node)
            self._graph_changed = True
        return added

    def remove_node(self, node):
        """Remove ``node`` from the executor."""
        super().remove_node(node)
        if node in self._order:
            self._order.remove(node)
        self._graph_changed = True

    def get_nodes(self):
        """Return the nodes in the order they were added."""
        nodes = set(super().get_nodes())
        return [node for node in self._order if node in nodes]

    def wake(self):
        """Wake a wait; rclpy's Node calls it whenever it creates or destroys an entity."""
        self._graph_changed = True
        super().wake()

    def _wait(self, timeout_ns):
        """Wait up to ``timeout_ns`` [ns] (0: poll) and queue what is ready."""
        nodes = self._nodes
        if self._graph_changed or self._wait_set is None \
                or self._nodes_waited != (id(nodes), len(nodes)):
            self._build_wait_set()
        wait_set = self._wait_set
        wait_set.clear_entities()
        for entity in self._guards:
            if entity._executor_triggered:
                entity.trigger()  # triggered but not handled yet (as rclpy does)
        for add, handles in self._adds:
            for handle in handles:
                add(handle)
        wait_set.wait(timeout_ns)
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            raise ExternalShutdownException()
        get_ready = wait_set.get_ready_entities
        found = []
        for kind, name in enumerate(('timer', 'subscription', 'guard_condition', 'client',
                                     'service')):
            lookup = self._lookup[kind]
            for pointer in get_ready(name):
                entry = lookup.get(pointer)
                if entry is not None:
                    found.append(entry)
        if not found:
            return
        found.sort()  # node by node, then kind, then creation order (as rclpy runs them)
        queue = self._ready
        for _, kind, _, entity in found:
            if kind == _GUARD:
                entity._executor_triggered = True
            queue.append((kind, entity))

    def _build_wait_set(self):
        """Rebuild the wait set, its handles and the lookup of ready pointers."""
        self._graph_changed = False
        self._nodes_waited = (id(self._nodes), len(self._nodes))
        self._takes = {}
        graph = self._gather()
        counts = [0, 0, 0, 0, 0]
        for entry in graph:
            for kind in range(5):
                counts[kind] += len(entry[kind + 1])
        wait_set = self._wait_set = _rclpy.WaitSet(
            counts[_SUBSCRIPTION], counts[_GUARD] + 2, counts[_TIMER], counts[_CLIENT],
            counts[_SERVICE], 0, self._context.handle)
        self._graph = graph
        handles = [[entity.handle for entry in graph for entity in entry[kind + 1]]
                   for kind in range(5)]
        handles[_GUARD] += [self._guard.handle, self._sigint_gc.handle]
        # (bound add method, handles) in the order rclpy adds them.
        self._adds = [(wait_set.add_subscription, handles[_SUBSCRIPTION]),
                      (wait_set.add_client, handles[_CLIENT]),
                      (wait_set.add_service, handles[_SERVICE]),
                      (wait_set.add_timer, handles[_TIMER]),
                      (wait_set.add_guard_condition, handles[_GUARD])]
        # Per kind: pointer -> (node index, kind, creation index, entity), the run order.
        self._lookup = [{entity.handle.pointer: (index, kind, position, entity)
                         for index, entry in enumerate(graph)
                         for position, entity in enumerate(entry[kind + 1])}
                        for kind in range(5)]
        self._guards = [entity for entry in graph for entity in entry[_GUARD + 1]]

    def _run_tasks(self):
        """Run one pending task (a future's callback, a coroutine); return True if one ran."""
        with self._tasks_lock:
            tasks = [entry for entry in self._tasks if not entry[0].done()]
            self._tasks = tasks
        for task, _, _ in reversed(tasks):
            if not task.executing() and not task.done():
                task()
                if task.exception() is not None:
                    raise task.exception()
                return True
        return False

    def _run(self, kind, entity):
        """Run the callback of one ready entity; return False if there was nothing to run."""
        coroutine = self._coroutine.get(entity)
        if coroutine is None:
            coroutine = kind != _CLIENT and inspect.iscoroutinefunction(entity.callback)
            self._coroutine[entity] = coroutine
        if coroutine:
            take = (self._take_timer, self._take_subscription, self._take_guard_condition,
                    self._take_client, self._take_service)[kind]
            if kind == _TIMER and not entity.handle.is_timer_ready():
                return False
            handler = self._make_handler(entity, None, take)
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            return True
        if kind == _SUBSCRIPTION:
            take = self._takes.get(entity)
            if take is None:  # (take_message, its arguments, whether the callback gets the msg)
                take = self._takes[entity] = (
                    entity.handle.take_message, entity.msg_type, entity.raw,
                    entity._callback_type is Subscription.CallbackType.MessageOnly)
            taken = take[0](take[1], take[2])
            if taken is not None:
                if take[3]:
                    entity.callback(taken[0])
                else:
                    entity.callback(*taken)
        elif kind == _TIMER:
            if not entity.handle.is_timer_ready():
                return False  # rclpy yields a timer only if it is still ready
            entity.handle.call_timer()
            entity.callback()
        elif kind == _GUARD:
            if not entity._executor_triggered:
                return False
            entity._executor_triggered = False
            entity.callback()
        elif kind == _CLIENT:
            header, response = entity.handle.take_response(entity.srv_type.Response)
            if header is not None:
                try:
                    future = entity.get_pending_request(header.request_id.sequence_number)
                except KeyError:
                    pass  # the request was cancelled
                else:
                    future._set_executor(self)
                    future.set_result(response)
        else:
            request, header = entity.handle.service_take_request(entity.srv_type.Request)
            if header is not None:
                response = entity.callback(request, entity.srv_type.Response())
                entity.send_response(response, header)
        return True

    def _run_ready(self):
        """Run the next queued callback, else a pending task; return True if one ran."""
        queue = self._ready
        while queue:
            kind, entity = queue.popleft()
            if self._run(kind, entity):
                return True
        return bool(self._tasks) and self._run_tasks()

    def turn(self, timeout_sec):
        """Run one ready callback, waiting up to ``timeout_sec`` [s]; False if none was ready.

        What one wait found runs first, one callback per call; when nothing is queued, one wait
        of up to ``timeout_sec`` and then one poll must both find nothing for False.
        """
        if self._run_ready():
            return True
        for timeout_ns in (int(timeout_sec * 1e9), 0):
            self._wait(timeout_ns)
            if self._run_ready():
                return True
        return False
