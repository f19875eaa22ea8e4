"""Offline closed loop: plant, disturbances and one controller, all in one Python loop.

No ROS here: this is what ``evaluate`` runs, what the tests use to check the paper's
claims, and the reference the sim-in-the-loop runs are compared against. Physics and
control run at fixed steps; the controller sees the true state (no sensor model) and its
output is held between control ticks (zero-order hold).
"""

from dataclasses import dataclass, field
import math

import numpy as np

from quadrnn_ros.common.state import ATT, POS, RATE, State, VEL
from quadrnn_ros.plant.model import QuadrotorModel


@dataclass
class SimResult:
    """Time histories of one run, sampled every ``record_every`` physics steps.

    Attributes:
        time: (N,) [s]. state: (N, 12) POS, VEL, ATT, RATE (see common.state).
        ref_position: (N, 3) [m]. ref_yaw: (N,) [rad]. desired_euler: (N, 3) [rad]
        (roll, pitch commanded by the position law; yaw reference). inputs: (N, 4) applied
        u1 [N], u2..u4 [N m]. weights: dict name -> (N,) Frobenius norms of the observers'
        weights (empty for non-adaptive controllers). weights_max_abs: largest |weight|
        over the run. wall_time_s: wall-clock time of the loop [s].
    """

    time: np.ndarray
    state: np.ndarray
    ref_position: np.ndarray
    ref_yaw: np.ndarray
    desired_euler: np.ndarray
    inputs: np.ndarray
    weights: dict = field(default_factory=dict)
    weights_max_abs: float = 0.0
    wall_time_s: float = 0.0
    diverged_at: float = math.nan
    output_weights: dict = field(default_factory=dict)


def _observers(controller):
    found = {}
    for law_name in ('position', 'attitude'):
        law = getattr(controller, law_name, None)
        observer = getattr(law, 'observer', None)
        if observer is not None:
            found[law_name] = observer
    return found


def simulate(plant, controller, trajectory, duration, dt=1e-3, control_dt=1e-3,
             initial_state=None, disturbance=None, wind=None, rotor_limits=True,
             record_every=10, progress=None, divergence_error=50.0):
    """Fly ``controller`` on ``plant`` along ``trajectory`` for ``duration`` [s].

    Args:
        plant: VehicleParams of the simulated vehicle (the truth).
        controller: a :class:`~quadrnn_ros.control.contract.Controller`.
        trajectory: a :class:`~quadrnn_ros.common.trajectory.Trajectory`.
        duration: simulated time [s].
        dt: physics step [s] (RK4). control_dt: controller period [s], a multiple of dt.
        initial_state: State (default: at rest at the reference's start position).
        disturbance: None or object with translational(t) [m/s^2], rotational(t) [rad/s^2].
        wind: None or :class:`~quadrnn_ros.plant.disturbance.Wind`.
        rotor_limits: pass commands through the mixer's rotor-speed limits.
        record_every: keep one sample every this many physics steps.
        progress: optional callable(fraction) called about 20 times.
        divergence_error: stop early once the position error exceeds this [m].
    """
    import time as _time
    if duration <= 0.0 or dt <= 0.0:
        raise ValueError(f'duration and dt must be positive, got {duration}, {dt}')
    ratio = control_dt / dt
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(f'control_dt ({control_dt}) must be a whole multiple of dt ({dt})')
    ratio = int(round(ratio))
    model = QuadrotorModel(plant, rotor_limits=rotor_limits)
    steps = int(round(duration / dt))
    if initial_state is None:
        ref0 = trajectory.sample(0.0)
        initial_state = State.hover(ref0.position, ref0.yaw)
    x = initial_state.to_vector()
    n_rec = steps // record_every + 1
    rec_t = np.zeros(n_rec)
    rec_x = np.zeros((n_rec, 12))
    rec_ref = np.zeros((n_rec, 3))
    rec_yaw = np.zeros(n_rec)
    rec_des = np.zeros((n_rec, 3))
    rec_u = np.zeros((n_rec, 4))
    observers = _observers(controller)
    rec_w = {f'{name}_{key}': np.zeros(n_rec) for name in observers
             for key in ('v', 'b', 'c', 'w', 'delta')}
    rec_v = {name: np.zeros((n_rec,) + observer.v.shape) for name, observer in observers.items()}
    weights_max = 0.0
    u, w_bar, out, ref = np.zeros(4), 0.0, None, None
    no_wind = (0.0, 0.0, 0.0)
    started = _time.perf_counter()
    progress_every = max(1, steps // 20)
    k_rec = 0
    diverged_at = math.nan
    for k in range(steps + 1):
        t = k * dt
        if k % ratio == 0:
            ref = trajectory.sample(t)
            state = State(x[POS], x[VEL], x[ATT], x[RATE])
            out = controller.update(t, state, ref)
            u, w_bar = model.actuate(out.u)
        if k % record_every == 0 and k_rec < n_rec:
            rec_t[k_rec], rec_x[k_rec], rec_u[k_rec] = t, x, u
            rec_ref[k_rec], rec_yaw[k_rec] = ref.position, ref.yaw
            rec_des[k_rec] = (out.roll, out.pitch, out.yaw)
            for name, observer in observers.items():
                for key, value in observer.weight_norms().items():
                    rec_w[f'{name}_{key}'][k_rec] = value
                rec_v[name][k_rec] = observer.v
                weights_max = max(weights_max, observer.max_abs_weight())
            k_rec += 1
            error = float(np.linalg.norm(x[POS] - ref.position))
            if not math.isfinite(error) or error > divergence_error:
                diverged_at = t
                break
        if k == steps:
            break
        wind_now = wind.step(dt, x[POS], x[VEL]) if wind is not None else no_wind
        x = model.step(x, u, w_bar, dt, t, wind_now, disturbance)
        if progress is not None and k % progress_every == 0:
            progress(k / steps)
    wall = _time.perf_counter() - started
    for observer in observers.values():
        weights_max = max(weights_max, observer.max_abs_weight())
    sl = slice(0, k_rec)
    return SimResult(rec_t[sl], rec_x[sl], rec_ref[sl], rec_yaw[sl], rec_des[sl], rec_u[sl],
                     {key: val[sl] for key, val in rec_w.items()}, weights_max, wall,
                     diverged_at, {name: val[sl] for name, val in rec_v.items()})
