"""The M100's bring-up as dji_sdk 3.8 exposes it: authority, local reference, take-off, landing.

ROS-free and clock-free: :class:`FlightTasks` wraps an
:class:`~quadrnn_ros.plant.autopilot.Autopilot`, reads its simulated time and is advanced with
it (:meth:`FlightTasks.step_ticks`). The sim node offers it as ROS 2 services (std_srvs, names
in :mod:`quadrnn_ros.common.dji`), the test rosbridge server as dji_sdk's ROS 1 services; both
get the same answers from here. It emulates control authority (only with the remote in F),
the local reference (GPS health > 3), take-off, landing and go home (flight status 1 -> 2 -> 3,
3 -> 4 -> 5 -> 1), touchdown without a task, GPS health and the remote; ``start_in_air``
(default true) starts hovering with authority and the local reference in place.

Each behaviour and its source (DJI's documentation or our assumption): docs/interfaces.md,
'Bring-up services and their sources'.
"""

from typing import NamedTuple

import numpy as np

from quadrnn_ros.common import dji

#: Height [m] of DJI's automatic take-off (the M100 climbs to about 1.2 m and hovers).
TAKEOFF_HEIGHT = 1.2
#: The take-off ends this close [m] below TAKEOFF_HEIGHT.
TAKEOFF_TOLERANCE = 0.05
#: Landing descent rate [m/s] (assumption; DJI does not document it for the M100).
LAND_SPEED = 0.8
#: Height [m] at or below which the landing counts as touched down.
TOUCHDOWN_HEIGHT = 0.02
#: Time [s] in status 5 (finishing landing) before standby (Onboard SDK 3.x appendix).
FINISH_LANDING_TIME = 2.0
#: Go-home horizontal speed [m/s] (assumption) and the distance [m] at which it lands.
GO_HOME_SPEED = 2.0
GO_HOME_TOLERANCE = 0.2
#: Period [s] at which a running task renews its command (well inside setpoint_timeout).
TASK_PERIOD = 0.02

TASK_NAMES = ('takeoff', 'land', 'go_home')


class TaskResult(NamedTuple):
    """Answer of a bring-up call: ``success`` and a readable ``message`` (why, if refused)."""

    success: bool
    message: str


class FlightTasks:
    """Flight status, control authority, local reference and DJI's tasks of one simulated M100.

    Attributes:
        autopilot: the :class:`~quadrnn_ros.plant.autopilot.Autopilot` it drives.
        status: flight status (M100 codes of :mod:`quadrnn_ros.common.dji`).
        authority: True while control authority is held.
        local_ref: (3,) ENU position [m] of the local reference, or None before it is set.
        task: 'takeoff', 'land', 'finish_landing', 'go_home' or None.
        home: (2,) ENU x, y [m] of the take-off point (go home flies there).
        counts: {'setpoints_ignored', 'setpoints_flown', 'authority_revoked', ...}.
    """

    def __init__(self, autopilot):
        """Take the start state from ``autopilot.config.start_in_air``."""
        self.autopilot = autopilot
        in_air = bool(autopilot.config.start_in_air)
        self.status = dji.STATUS_IN_AIR if in_air else dji.STATUS_ON_GROUND
        self.authority = in_air
        self.local_ref = np.zeros(3) if in_air else None
        self.task = None
        position = autopilot.state.position
        self.home = np.array([float(position[0]), float(position[1])])
        self.counts = {'setpoints_ignored': 0, 'setpoints_flown': 0, 'authority_revoked': 0,
                       'takeoffs': 0, 'landings': 0}
        self._task_tick = None
        self._next_task_tick = 0
        self._hold_height = None  # hover after a task until a setpoint is flown: height [m]
        self._publish_status()

    # -- queries ----------------------------------------------------------------------------------
    @property
    def rc_mode(self):
        """Mode switch of the remote: 'F', 'A' or 'P' (parameter ``rc.mode``)."""
        return self.autopilot.config.rc_mode

    @property
    def gps_health(self):
        """GPS health 0..5 now (see :attr:`Autopilot.gps_health`)."""
        return self.autopilot.gps_health

    def rc_axes(self):
        """Return /dji_sdk/rc's axes [roll, pitch, yaw, throttle, mode, gear].

        dji_sdk 3.8 (M100 broadcast): the sticks divided by 10000 (-1..1; all centred here),
        mode and gear raw (P -8000, A 0, F 8000; gear down -4545).
        """
        return [0.0, 0.0, 0.0, 0.0, dji.RC_MODE_VALUES[self.rc_mode], dji.RC_GEAR_DOWN]

    def local_position(self, position):
        """Return ``position`` (3,) [m, ENU] relative to the local reference, or None if unset."""
        if self.local_ref is None:
            return None
        return np.asarray(position, dtype=float) - self.local_ref

    # -- services ---------------------------------------------------------------------------------
    def request_authority(self, enable):
        """Obtain (``enable`` true) or release control authority."""
        if not enable:
            self.authority = False
            return TaskResult(True, 'control authority released')
        if self.rc_mode != 'F':
            return TaskResult(False, f'remote controller in {self.rc_mode} mode: API control '
                              'needs the mode switch in F')
        self.authority = True
        return TaskResult(True, 'control authority obtained')

    def set_local_pos_ref(self):
        """Set the local reference at the current position (needs GPS health > 3)."""
        health = self.gps_health
        if health <= dji.GPS_HEALTH_FOR_LOCAL_REF:
            return TaskResult(False, f'GPS health {health}: set_local_pos_ref needs > '
                              f'{dji.GPS_HEALTH_FOR_LOCAL_REF}')
        self.local_ref = self.autopilot.state.position.copy()
        return TaskResult(True, 'local position reference set')

    def call_task(self, name):
        """Start DJI's task 'takeoff', 'land' or 'go_home'; refused with the reason."""
        if name not in TASK_NAMES:
            raise ValueError(f'task must be one of {list(TASK_NAMES)}, got {name!r}')
        if not self.authority:
            return TaskResult(False, f'{name}: no control authority')
        if name == 'takeoff':
            if self.status != dji.STATUS_ON_GROUND or self.task is not None:
                return TaskResult(False, f'takeoff: flight status {self.status} '
                                  f'({dji.FLIGHT_STATUS_NAMES.get(self.status)}), not on ground')
            position = self.autopilot.state.position
            self.home = np.array([float(position[0]), float(position[1])])
            self.counts['takeoffs'] += 1
            self._start('takeoff', dji.STATUS_TAKING_OFF)
            return TaskResult(True, 'taking off')
        if self.status != dji.STATUS_IN_AIR or self.task not in (None, 'go_home'):
            return TaskResult(False, f'{name}: flight status {self.status} '
                              f'({dji.FLIGHT_STATUS_NAMES.get(self.status)}), not in air')
        if name == 'go_home':
            if not self.autopilot.gps_usable:
                return TaskResult(False, f'go_home: GPS health {self.gps_health}, no home '
                                  'position to return to')
            self._start('go_home', dji.STATUS_IN_AIR)
            return TaskResult(True, 'going home')
        self.counts['landings'] += 1
        self._start('land', dji.STATUS_LANDING)
        return TaskResult(True, 'landing')

    def setpoint(self, axes):
        """Fly an external setpoint if DJI would; return the autopilot's CommandResult or None.

        None (ignored, counted) without authority, outside flight status 3 or while a task flies.
        """
        if not self.authority or self.status != dji.STATUS_IN_AIR or self.task is not None:
            self.counts['setpoints_ignored'] += 1
            return None
        result = self.autopilot.command(axes)
        if result.accepted:
            self.counts['setpoints_flown'] += 1
            self._hold_height = None
        return result

    @property
    def ignore_reason(self):
        """Why an external setpoint would be ignored now ('' if it would be flown)."""
        if not self.authority:
            return 'no control authority'
        if self.task is not None:
            return f'DJI task {self.task} is flying'
        if self.status != dji.STATUS_IN_AIR:
            return (f'flight status {self.status} '
                    f'({dji.FLIGHT_STATUS_NAMES.get(self.status)}), not in air')
        return ''

    # -- stepping ---------------------------------------------------------------------------------
    def step_ticks(self, n):
        """Advance the autopilot ``n`` physics ticks, flying the task first."""
        self.update()
        self.autopilot.step_ticks(n)

    def update(self):
        """Apply the remote switch and run the task at the autopilot's current time."""
        ap = self.autopilot
        if self.authority and self.rc_mode != 'F':
            self.authority = False
            self.counts['authority_revoked'] += 1
        tick = ap.tick
        z = ap.height
        if self.task is None:
            if self.status == dji.STATUS_IN_AIR and z <= 0.0 and self._hold_height is None \
                    and ap.applied_inputs[0] < ap.plant.mass * ap.plant.gravity:
                self.status = dji.STATUS_ON_GROUND
                self._publish_status()
            if self._hold_height is not None and tick >= self._next_task_tick:
                self._height(self._hold_height)
                self._next_task_tick = tick + int(round(TASK_PERIOD / ap.dt))
            return
        if self.task == 'takeoff':
            if z >= TAKEOFF_HEIGHT - TAKEOFF_TOLERANCE:
                self._finish(dji.STATUS_IN_AIR, TAKEOFF_HEIGHT)
                return
            if tick >= self._next_task_tick:
                self._height(TAKEOFF_HEIGHT)
                self._next_task_tick = tick + int(round(TASK_PERIOD / ap.dt))
        elif self.task == 'land':
            if z <= TOUCHDOWN_HEIGHT:
                self._start('finish_landing', dji.STATUS_FINISHING_LANDING)
            self._renew(tick, -LAND_SPEED)
        elif self.task == 'finish_landing':
            if (tick - self._task_tick) * ap.dt >= FINISH_LANDING_TIME - 1e-9:
                self._finish(dji.STATUS_ON_GROUND, 0.0)
                return
            self._renew(tick, -LAND_SPEED)
        elif self.task == 'go_home':
            position = ap.state.position
            offset = self.home - np.array([float(position[0]), float(position[1])])
            distance = float(np.hypot(offset[0], offset[1]))
            if distance <= GO_HOME_TOLERANCE or not ap.gps_usable:
                self.counts['landings'] += 1
                self._start('land', dji.STATUS_LANDING)
                self._renew(tick, -LAND_SPEED)
                return
            if tick >= self._next_task_tick:
                velocity = offset * min(GO_HOME_SPEED, distance) / max(distance, 1e-9)
                ap.command([float(velocity[0]), float(velocity[1]), 0.0, 0.0,
                            float(dji.BRAKE_FLAG)], internal=True)
                self._next_task_tick = tick + int(round(TASK_PERIOD / ap.dt))

    def _start(self, task, status):
        self._hold_height = None
        self.task = task
        self.status = status
        self._task_tick = self.autopilot.tick
        self._next_task_tick = self.autopilot.tick
        self._publish_status()

    def _finish(self, status, hold_height):
        self.task = None
        self.status = status
        self._hold_height = hold_height
        self._next_task_tick = self.autopilot.tick
        self._publish_status()
        self.update()

    def _renew(self, tick, vertical_speed):
        if tick >= self._next_task_tick:
            self._hold(vertical_speed)
            self._next_task_tick = tick + int(round(TASK_PERIOD / self.autopilot.dt))

    def _height(self, height):
        """Command zero horizontal velocity (level without GPS), yaw rate 0, ``height`` [m]."""
        ap = self.autopilot
        horizontal = (dji.HORIZONTAL_VELOCITY | dji.HORIZONTAL_GROUND | dji.STABLE_ENABLE
                      if ap.gps_usable else dji.HORIZONTAL_ANGLE | dji.HORIZONTAL_BODY)
        flag = horizontal | dji.VERTICAL_POSITION | dji.YAW_RATE
        ap.command([0.0, 0.0, float(height), 0.0, float(flag)], internal=True)

    def _hold(self, vertical_speed):
        """Command zero horizontal velocity (level attitude without GPS) and a climb rate."""
        ap = self.autopilot
        flag = dji.BRAKE_FLAG if ap.gps_usable else dji.LEVEL_HOLD_FLAG
        ap.command([0.0, 0.0, float(vertical_speed), 0.0, float(flag)], internal=True)

    def _publish_status(self):
        self.autopilot.reported_status = self.status
