"""The M100 bring-up of a SIL run (``--bring-up``): authority, take-off, flight, landing.

The runner of :mod:`quadrnn_ros.tools.sil` calls the sim's DJI services through a client node
as a user would on the drone, and notes the time of each phase (:class:`BringUp`).
"""


class BringUp:
    """The runner's side of the bring-up: service calls through a client node, phase times.

    :meth:`poll` is called once per executor turn; ``phase`` goes 'calls' (authority, local
    reference, take-off, one after the other), 'climbing' (until flight status 3), 'engaging'
    (until the controller is active and its ramp is over), 'starting' (``/trajectory/start``,
    then until the trajectory has joined its path), 'flying' (``duration``), 'landing' (until
    status 1), 'done'. Times are simulated seconds.
    """

    CALLS = ('authority', 'local_pos_ref', 'takeoff')

    def __init__(self, node, duration):
        from quadrnn_ros.common import dji
        from std_srvs.srv import SetBool, Trigger
        self._set_bool, self._trigger = SetBool, Trigger
        self.clients = {
            'authority': node.create_client(SetBool, dji.SERVICE_AUTHORITY),
            'local_pos_ref': node.create_client(Trigger, dji.SERVICE_LOCAL_POS_REF),
            'takeoff': node.create_client(Trigger, dji.SERVICE_TAKEOFF),
            'land': node.create_client(Trigger, dji.SERVICE_LAND),
            'start': node.create_client(Trigger, '/trajectory/start')}
        self.duration = float(duration)
        self.phase = 'calls'
        self.times = {}
        self.statuses = []
        self.answers = {}
        self._pending = None
        self._next_call = 0

    def ready(self):
        """Return True once every service has a server (discovery)."""
        return all(client.service_is_ready() for client in self.clients.values())

    def _call(self, name):
        if name == 'authority':
            request = self._set_bool.Request(data=True)
        else:
            request = self._trigger.Request()
        self._pending = (name, self.clients[name].call_async(request))

    def _answered(self):
        """Return the pending call's response once it arrived (None while waiting)."""
        name, future = self._pending
        if not future.done():
            return None
        response = future.result()
        self.answers[name] = response.message
        if not response.success:
            raise RuntimeError(f'bring-up: {name} refused: {response.message}')
        self._pending = None
        return response

    def poll(self, t, sim, controller, trajectory):
        """Advance the bring-up at simulated time ``t`` [s]; return the phase."""
        status = sim.tasks.status
        if not self.statuses or self.statuses[-1] != status:
            self.statuses.append(status)
        if self.phase == 'calls':
            if self._pending is None:
                self._call(self.CALLS[self._next_call])
            elif self._answered() is not None:
                self._next_call += 1
                if self._next_call == len(self.CALLS):
                    self.times['takeoff_call_s'] = t
                    self.phase = 'climbing'
        elif self.phase == 'climbing':
            if status == 3:
                self.times['in_air_s'] = t
                self.phase = 'engaging'
        elif self.phase == 'engaging':
            result = controller.last_result
            if result is not None and result.diagnostics.mode == 'active' \
                    and not result.diagnostics.ramping:
                self.times['engaged_s'] = t
                self._call('start')
                self.phase = 'starting'
        elif self.phase == 'starting':
            if self._pending is not None:
                self._answered()
            elif trajectory.mission.state == 'flying':
                self.times['flight_start_s'] = t
                self.phase = 'flying'
        elif self.phase == 'flying':
            if t >= self.times['flight_start_s'] + self.duration - 1e-9:
                self.times['flight_end_s'] = t
                self._call('land')
                self.phase = 'landing'
        elif self.phase == 'landing':
            if self._pending is not None:
                self._answered()
            elif status == 1:
                self.times['landed_s'] = t
                self.phase = 'done'
        return self.phase
