/*
 * Compiled physics tick of quadrnn_ros.plant.autopilot.Autopilot: mixer, RK4, attitude response.
 *
 * The same arithmetic, in the same order, as the Python reference (Mixer.rotor_speeds and
 * Mixer.inputs, QuadrotorModel._derivative and step, AttitudeResponse.apply, the ground plane
 * and the yaw wrap of Autopilot._physics_step), so a tick costs one C call instead of some
 * forty Python and numpy calls. The rigid-body integrator is the same RK4 operation by
 * operation (IEEE double, no contraction into fused multiply-adds: setup.py builds this file
 * with -ffp-contract=off); the only results that may differ from the reference are the 4 x 4
 * matrix-vector products of the mixer, which numpy hands to OpenBLAS (its summation order and
 * fused multiply-adds depend on the CPU), here summed left to right: a last-bit difference,
 * which the tests bound over whole flights. Optional: when this module cannot be built the
 * Python code runs instead. `chunk` runs several ticks of a held thrust and attitude command
 * in one call, with the motor lag and the wind of Wind.step_floats (the Dryden turbulence on
 * the noise rows Python drew) in the same arithmetic: the bits of one `step` after another.
 *
 * Parameter block (doubles, built by Autopilot._kernel_params):
 *   0 g, 1 jx, 2 jy, 3 jz, 4 jr, 5-7 rho_t, 8-10 rho_r, 11 k_rd, 12-14 quadratic drag,
 *   15 extra drag (0/1), 16 rotor limits (0/1), 17 lo = speed_min^2, 18 hi = speed_max^2,
 *   19-34 mixer inverse (row-major 4 x 4), 35-50 allocation (row-major 4 x 4), 51 dt,
 *   52 response (0 none, 1 first order, 2 second order), 53-55 first-order decay,
 *   56-58 second-order gain, 59-70 second-order transition (per axis p00, p01, p10, p11);
 *   71 doubles in all. Only the buffer protocol is used (no numpy headers).
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define N_PARAMS 71
#define P_G 0
#define P_JX 1
#define P_JY 2
#define P_JZ 3
#define P_JR 4
#define P_RT 5
#define P_RR 8
#define P_KRD 11
#define P_CQ 12
#define P_EXTRA 15
#define P_LIMITS 16
#define P_LO 17
#define P_HI 18
#define P_INV 19
#define P_ALLOC 35
#define P_DT 51
#define P_RESPONSE 52
#define P_DECAY 53
#define P_GAIN 56
#define P_PHI 59

static const double TWO_PI = 2.0 * 3.14159265358979323846;
static const double PI = 3.14159265358979323846;

/* Python's float modulo (the sign of the divisor), as wrap_angle's `%` computes it */
static inline double
py_mod(double x, double y)
{
    double mod = fmod(x, y);
    if (mod != 0.0) {
        if ((y < 0.0) != (mod < 0.0)) {
            mod += y;
        }
    }
    else {
        mod = copysign(0.0, y);
    }
    return mod;
}

/* quadrnn_ros.common.rotations.wrap_angle */
static inline double
wrap_angle(double angle)
{
    return py_mod(angle + PI, TWO_PI) - PI;
}

/* Python's min(a, b) and max(a, b): the first argument unless the second compares past it */
static inline double
py_min(double a, double b)
{
    return (b < a) ? b : a;
}

static inline double
py_max(double a, double b)
{
    return (b > a) ? b : a;
}

/* numpy.clip(value, lo, hi): maximum then minimum, NaN kept */
static inline double
np_clip(double value, double lo, double hi)
{
    if (isnan(value)) {
        return value;
    }
    if (value < lo) {
        value = lo;
    }
    if (value > hi) {
        value = hi;
    }
    return value;
}

/* Mixer._fit: largest scale in [0, 1] keeping base + scale * part inside [lo, hi] */
static double
fit(const double base[4], const double part[4], double lo, double hi)
{
    double scale = 1.0;
    for (int i = 0; i < 4; i++) {
        if (part[i] > 0.0) {
            scale = py_min(scale, (hi - base[i]) / part[i]);
        }
        else if (part[i] < 0.0) {
            scale = py_min(scale, (lo - base[i]) / part[i]);
        }
    }
    return py_max(scale, 0.0);
}

/* Mixer.speeds(u, rotor_limits): rotor speeds [rad/s] */
static void
rotor_speeds(const double *p, const double u[4], double speeds[4])
{
    const double *inv = p + P_INV;
    double squares[4];
    for (int i = 0; i < 4; i++) {
        squares[i] = inv[4 * i] * u[0] + inv[4 * i + 1] * u[1] + inv[4 * i + 2] * u[2]
                     + inv[4 * i + 3] * u[3];
    }
    if (p[P_LIMITS] == 0.0) {
        for (int i = 0; i < 4; i++) {
            /* numpy.maximum(squares, 0.0) keeps NaN */
            speeds[i] = sqrt(isnan(squares[i]) ? squares[i] : (squares[i] < 0.0 ? 0.0
                                                                   : squares[i]));
        }
        return;
    }
    double lo = p[P_LO], hi = p[P_HI];
    int nan = 0;
    double mn = squares[0], mx = squares[0];
    for (int i = 0; i < 4; i++) {
        nan |= isnan(squares[i]);
        if (squares[i] < mn) {
            mn = squares[i];
        }
        if (squares[i] > mx) {
            mx = squares[i];
        }
    }
    if (!nan && (mn < lo || mx > hi)) {
        double base = py_min(py_max(inv[0] * u[0], lo), hi);
        double tilt[4], yaw[4];
        for (int i = 0; i < 4; i++) {
            squares[i] = base;
            tilt[i] = inv[4 * i + 1] * u[1] + inv[4 * i + 2] * u[2];
            yaw[i] = inv[4 * i + 3] * u[3];
        }
        double scale = fit(squares, tilt, lo, hi);
        for (int i = 0; i < 4; i++) {
            squares[i] = squares[i] + scale * tilt[i];
        }
        scale = fit(squares, yaw, lo, hi);
        for (int i = 0; i < 4; i++) {
            squares[i] = squares[i] + scale * yaw[i];
        }
    }
    for (int i = 0; i < 4; i++) {
        speeds[i] = sqrt(np_clip(squares[i], lo, hi));
    }
}

/* QuadrotorModel._drag (rotor + quadratic drag [N], ENU) */
static void
drag(const double *p, double vx, double vy, double vz, double cr, double sr, double cp,
     double sp, double cy, double sy, double speed_sum, double f[3])
{
    double fx = -p[P_CQ] * fabs(vx) * vx;
    double fy = -p[P_CQ + 1] * fabs(vy) * vy;
    double fz = -p[P_CQ + 2] * fabs(vz) * vz;
    double k = p[P_KRD] * speed_sum;
    if (k != 0.0) {
        double bx0 = cy * cp, bx1 = sy * cp, bx2 = -sp;
        double by0 = cy * sp * sr - sy * cr, by1 = sy * sp * sr + cy * cr, by2 = cp * sr;
        double vbx = bx0 * vx + bx1 * vy + bx2 * vz;
        double vby = by0 * vx + by1 * vy + by2 * vz;
        fx -= k * (vbx * bx0 + vby * by0);
        fy -= k * (vbx * bx1 + vby * by1);
        fz -= k * (vbx * bx2 + vby * by2);
    }
    f[0] = fx;
    f[1] = fy;
    f[2] = fz;
}

/* QuadrotorModel._derivative */
static void
derivative(const double *p, double m, const double x[12], const double u[4], double w_bar,
           const double wind[3], const double dp[3], const double da[3], double speed_sum,
           double out[12])
{
    double vx = x[3], vy = x[4], vz = x[5];
    double phi = x[6], theta = x[7], psi = x[8];
    double dphi = x[9], dtheta = x[10], dpsi = x[11];
    double jx = p[P_JX], jy = p[P_JY], jz = p[P_JZ], jr = p[P_JR];
    double cphi = cos(phi), sphi = sin(phi);
    double cth = cos(theta), sth = sin(theta);
    double cpsi = cos(psi), spsi = sin(psi);
    double a = u[0] / m;
    double ax = a * (cphi * sth * cpsi + sphi * spsi) - p[P_RT] * (vx - wind[0]) / m + dp[0];
    double ay = a * (cphi * sth * spsi - sphi * cpsi) - p[P_RT + 1] * (vy - wind[1]) / m + dp[1];
    double az = a * cphi * cth - p[P_G] - p[P_RT + 2] * (vz - wind[2]) / m + dp[2];
    if (p[P_EXTRA] != 0.0) {
        double f[3];
        drag(p, vx - wind[0], vy - wind[1], vz - wind[2], cphi, sphi, cth, sth, cpsi, spsi,
             speed_sum, f);
        ax += f[0] / m;
        ay += f[1] / m;
        az += f[2] / m;
    }
    out[0] = vx;
    out[1] = vy;
    out[2] = vz;
    out[3] = ax;
    out[4] = ay;
    out[5] = az;
    out[6] = dphi;
    out[7] = dtheta;
    out[8] = dpsi;
    out[9] = ((jy - jz) / jx * dtheta * dpsi - jr / jx * dtheta * w_bar
              - p[P_RR] / jx * dphi + u[1] / jx + da[0]);
    out[10] = ((jz - jx) / jy * dphi * dpsi + jr / jy * dphi * w_bar
               - p[P_RR + 1] / jy * dtheta + u[2] / jy + da[1]);
    out[11] = (jx - jy) / jz * dphi * dtheta - p[P_RR + 2] / jz * dpsi + u[3] / jz + da[2];
}

/* Read a sequence of n floats (list, tuple, numpy array) into out; -1 with an error set */
static int
read_floats(PyObject *object, double *out, Py_ssize_t n, const char *name)
{
    PyObject *seq = PySequence_Fast(object, name);
    if (seq == NULL) {
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd entries", name, n);
        Py_DECREF(seq);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

/* Autopilot._actuate and QuadrotorModel.actuate: the inputs u, w_bar, the speed sum */
static void
actuate(const double *p, const double u_cmd[4], int failed, double fraction, double u[4],
        double *w_bar_out, double *speed_sum_io)
{
    double speed_sum = *speed_sum_io;
    double speeds[4];
    const double *alloc = p + P_ALLOC;
    rotor_speeds(p, u_cmd, speeds);
    if (failed >= 1 && failed <= 4) {
        double squares[4];
        for (int i = 0; i < 4; i++) {
            squares[i] = speeds[i] * speeds[i];
        }
        squares[failed - 1] *= 1.0 - fraction;
        for (int i = 0; i < 4; i++) {
            u[i] = alloc[4 * i] * squares[0] + alloc[4 * i + 1] * squares[1]
                   + alloc[4 * i + 2] * squares[2] + alloc[4 * i + 3] * squares[3];
        }
        speed_sum = 0.0 + sqrt(squares[0]) + sqrt(squares[1]) + sqrt(squares[2])
                    + sqrt(squares[3]);
    }
    else {
        if (p[P_LIMITS] != 0.0) {
            for (int i = 0; i < 4; i++) {
                u[i] = alloc[4 * i] * (speeds[0] * speeds[0])
                       + alloc[4 * i + 1] * (speeds[1] * speeds[1])
                       + alloc[4 * i + 2] * (speeds[2] * speeds[2])
                       + alloc[4 * i + 3] * (speeds[3] * speeds[3]);
            }
        }
        else {
            memcpy(u, u_cmd, 4 * sizeof(double));
        }
        if (p[P_KRD] > 0.0) {
            speed_sum = 0.0 + speeds[0] + speeds[1] + speeds[2] + speeds[3];
        }
    }
    *w_bar_out = speeds[0] + speeds[2] - speeds[1] - speeds[3];
    *speed_sum_io = speed_sum;
}

/* One tick from x0 (12 doubles): the mixer, RK4, the response, the ground, the yaw wrap */
static void
tick(const double *p, double mass, const double x0[12], const double u_cmd[4],
     const double command[3], const double wind[3], const double dist[18],
     double *speed_sum_io, int failed, double fraction, double x[12], double u[4],
     double *w_bar_out)
{
    double w_bar;
    actuate(p, u_cmd, failed, fraction, u, &w_bar, speed_sum_io);
    double speed_sum = *speed_sum_io;

    /* QuadrotorModel.step: classical RK4, inputs held over the step */
    double dt = p[P_DT], half = 0.5 * dt, sixth = dt / 6.0;
    double k1[12], k2[12], k3[12], k4[12], xs[12];
    derivative(p, mass, x0, u, w_bar, wind, dist, dist + 3, speed_sum, k1);
    for (int i = 0; i < 12; i++) {
        xs[i] = x0[i] + half * k1[i];
    }
    derivative(p, mass, xs, u, w_bar, wind, dist + 6, dist + 9, speed_sum, k2);
    for (int i = 0; i < 12; i++) {
        xs[i] = x0[i] + half * k2[i];
    }
    derivative(p, mass, xs, u, w_bar, wind, dist + 6, dist + 9, speed_sum, k3);
    for (int i = 0; i < 12; i++) {
        xs[i] = x0[i] + dt * k3[i];
    }
    derivative(p, mass, xs, u, w_bar, wind, dist + 12, dist + 15, speed_sum, k4);
    for (int i = 0; i < 12; i++) {
        x[i] = x0[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }

    /* AttitudeResponse.apply */
    if (p[P_RESPONSE] == 1.0) {
        for (int i = 0; i < 3; i++) {
            double decay = p[P_DECAY + i];
            double error = wrap_angle(x0[6 + i] - command[i]);
            x[6 + i] = wrap_angle(command[i] + error * decay);
            x[9 + i] = -error * (1.0 - decay) / dt;
        }
    }
    else if (p[P_RESPONSE] == 2.0) {
        for (int i = 0; i < 3; i++) {
            const double *phi = p + P_PHI + 4 * i;
            double target = p[P_GAIN + i] * command[i];
            double error = wrap_angle(x0[6 + i] - target);
            double rate = x0[9 + i];
            x[6 + i] = wrap_angle(target + phi[0] * error + phi[1] * rate);
            x[9 + i] = phi[2] * error + phi[3] * rate;
        }
    }

    /* the ground plane and the yaw wrap of Autopilot._physics_step */
    if (x[2] < 0.0) {
        x[2] = 0.0;
        x[5] = py_max(x[5], 0.0);
    }
    if (!(-PI <= x[8] && x[8] < PI)) {
        x[8] = wrap_angle(x[8]);
    }

    *w_bar_out = w_bar;
}

PyDoc_STRVAR(step_doc,
"step(params, mass, x, u_cmd, command, wind, disturbance, speed_sum, failed, fraction)\n"
"    -> (x_new, u, w_bar, speed_sum)\n\n"
"One physics tick from the state x (12 floats, a float64 buffer): the mixer (with the\n"
"rotor-speed limits, and the thrust of rotor `failed` (1..4, 0: none) scaled by\n"
"1 - fraction), one RK4 step of dt with the wind (3,) and the disturbance (None, or the\n"
"(d_p, d_a) of the step's start, middle and end: 18 floats) held, the attitude response to\n"
"`command` (3 floats, unused without a response), the ground plane and the yaw wrap.\n"
"`speed_sum` is the previous tick's, kept when there is no rotor drag and no failure, as\n"
"Autopilot._actuate does. Returns x_new and u (tuples), w_bar and the new speed sum.");

static PyObject *
step(PyObject *self, PyObject *args)
{
    Py_buffer params_view, x_view;
    double mass, speed_sum, fraction;
    PyObject *u_obj, *command_obj, *wind_obj, *disturbance_obj;
    int failed;
    if (!PyArg_ParseTuple(args, "y*dy*OOOOdid", &params_view, &mass, &x_view, &u_obj,
                          &command_obj, &wind_obj, &disturbance_obj, &speed_sum, &failed,
                          &fraction)) {
        return NULL;
    }
    PyObject *result = NULL;
    if (params_view.len != (Py_ssize_t)sizeof(double) * N_PARAMS) {
        PyErr_Format(PyExc_ValueError, "params must hold %d doubles", N_PARAMS);
        goto done;
    }
    if (x_view.len != (Py_ssize_t)sizeof(double) * 12) {
        PyErr_SetString(PyExc_ValueError, "x must hold 12 doubles");
        goto done;
    }
    const double *p = (const double *)params_view.buf;
    double x0[12];
    memcpy(x0, x_view.buf, sizeof x0);
    double u_cmd[4], command[3] = {0.0, 0.0, 0.0}, wind[3], dist[18];
    if (read_floats(u_obj, u_cmd, 4, "u_cmd") < 0 || read_floats(wind_obj, wind, 3, "wind") < 0) {
        goto done;
    }
    if (p[P_RESPONSE] != 0.0 && read_floats(command_obj, command, 3, "command") < 0) {
        goto done;
    }
    if (disturbance_obj == Py_None) {
        memset(dist, 0, sizeof dist);
    }
    else if (read_floats(disturbance_obj, dist, 18, "disturbance") < 0) {
        goto done;
    }

    double x[12], u[4], w_bar;
    tick(p, mass, x0, u_cmd, command, wind, dist, &speed_sum, failed, fraction, x, u, &w_bar);

    PyObject *x_tuple = PyTuple_New(12);
    PyObject *u_tuple = PyTuple_New(4);
    if (x_tuple == NULL || u_tuple == NULL) {
        Py_XDECREF(x_tuple);
        Py_XDECREF(u_tuple);
        goto done;
    }
    for (int i = 0; i < 12; i++) {
        PyTuple_SET_ITEM(x_tuple, i, PyFloat_FromDouble(x[i]));
    }
    for (int i = 0; i < 4; i++) {
        PyTuple_SET_ITEM(u_tuple, i, PyFloat_FromDouble(u[i]));
    }
    result = Py_BuildValue("(NNdd)", x_tuple, u_tuple, w_bar, speed_sum);
done:
    PyBuffer_Release(&params_view);
    PyBuffer_Release(&x_view);
    return result;
}


/* DrydenTurbulence of Wind.step_floats: constants, state, noise rows (see chunk_doc) */
#define T_PARAMS 20
typedef struct {
    double c[T_PARAMS];   /* su sv sw floor rtol cached_v phu gu ev lev v11 v21 v22 ew lew
                             w11 w21 w22 c1 c2 */
    double s[5];          /* the state xu, xv1, xv2, xw1, xw2 */
    PyObject *noise;      /* list of rows of 5 floats */
    Py_ssize_t index;
} Turbulence;

/* Wind.step_floats at the state x: 1 with the wind in out, 0 when Python must take the tick
 * (a non-finite state, a refresh of the cached coefficients, the noise block used up), -1
 * with an error set */
static int
wind_step(const double mean[5], Turbulence *turb, const double x[12], double out[3])
{
    for (int i = 0; i < 6; i++) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    if (turb == NULL) {
        memcpy(out, mean, 3 * sizeof(double));
        return 1;
    }
    const double *c = turb->c;
    double rx = x[3] - mean[0], ry = x[4] - mean[1], rz = x[5] - mean[2];
    double airspeed = sqrt(rx * rx + ry * ry + rz * rz);
    if (airspeed < c[3]) {
        airspeed = c[3];
    }
    if (fabs(airspeed - c[5]) > c[4] * c[5] || turb->index >= PyList_GET_SIZE(turb->noise)) {
        return 0;
    }
    double n[5];
    if (read_floats(PyList_GET_ITEM(turb->noise, turb->index), n, 5, "noise row") < 0) {
        return -1;
    }
    turb->index += 1;
    double *z = turb->s, xv1 = z[1], xw1 = z[3];  /* xu, xv1, xv2, xw1, xw2 */
    z[0] = c[6] * z[0] + c[7] * n[0];
    z[1] = c[8] * xv1 + c[10] * n[1];
    z[2] = c[9] * xv1 + c[8] * z[2] + c[11] * n[1] + c[12] * n[2];
    z[3] = c[13] * xw1 + c[15] * n[3];
    z[4] = c[14] * xw1 + c[13] * z[4] + c[16] * n[3] + c[17] * n[4];
    double u = c[0] * z[0];
    double v = c[1] * (c[18] * z[1] + c[19] * z[2]);
    double w = c[2] * (c[18] * z[3] + c[19] * z[4]);
    out[0] = mean[0] + mean[3] * u - mean[4] * v;
    out[1] = mean[1] + mean[4] * u + mean[3] * v;
    out[2] = mean[2] + w;
    return 1;
}

/* Read chunk's turbulence argument (None, or (constants, state, noise, index)) */
static int
read_turbulence(PyObject *object, Turbulence *turb)
{
    PyObject *params, *state;
    if (!PyArg_ParseTuple(object, "OOO!n", &params, &state, &PyList_Type, &turb->noise,
                          &turb->index)) {
        return -1;
    }
    if (read_floats(params, turb->c, T_PARAMS, "turbulence constants") < 0
            || read_floats(state, turb->s, 5, "turbulence state") < 0) {
        return -1;
    }
    if (turb->index < 0) {
        PyErr_SetString(PyExc_ValueError, "noise index must be >= 0");
        return -1;
    }
    return 0;
}

/* A tuple of n doubles (a new reference, NULL with an error set) */
static PyObject *
float_tuple(const double *values, Py_ssize_t n)
{
    PyObject *tuple = PyTuple_New(n);
    if (tuple == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *value = PyFloat_FromDouble(values[i]);
        if (value == NULL) {
            Py_DECREF(tuple);
            return NULL;
        }
        PyTuple_SET_ITEM(tuple, i, value);
    }
    return tuple;
}

/* The ticks of chunk (x, u, w_bar, the speed sum, the lag, the wind updated in place):
 * how many ran, -1 with an error set */
static Py_ssize_t
run_ticks(const double *p, double mass, double x[12], double thrust_cmd, double *lag,
          PyObject *commands, const double mean[5], Turbulence *turb, double u[4],
          double *w_bar, double *speed_sum, double wind[3])
{
    double dist[18], command[3] = {0.0, 0.0, 0.0};
    memset(dist, 0, sizeof dist);
    Py_ssize_t ticks = 0, n = PyList_GET_SIZE(commands);
    for (; ticks < n; ticks++) {
        int ready = wind_step(mean, turb, x, wind);
        if (ready <= 0) {
            return ready < 0 ? -1 : ticks;
        }
        /* FirstOrderLag.step_float */
        double thrust = thrust_cmd;
        if (lag != NULL) {
            lag[0] = (lag[1] == 0.0) ? thrust_cmd : thrust_cmd + (lag[0] - thrust_cmd) * lag[1];
            thrust = lag[0];
        }
        double u_cmd[4] = {thrust, 0.0, 0.0, 0.0}, x_new[12];
        if (p[P_RESPONSE] != 0.0
                && read_floats(PyList_GET_ITEM(commands, ticks), command, 3, "command") < 0) {
            return -1;
        }
        tick(p, mass, x, u_cmd, command, wind, dist, speed_sum, 0, 0.0, x_new, u, w_bar);
        memcpy(x, x_new, 12 * sizeof(double));
    }
    return ticks;
}

PyDoc_STRVAR(chunk_doc,
"chunk(params, mass, x, thrust, lag, commands, mean, turbulence, speed_sum)\n"
"    -> (ticks, x_new, u, w_bar, speed_sum, lag_value, wind, turbulence_state, index)\n\n"
"Up to len(commands) ticks of Autopilot._physics_step_compiled with a held thrust command\n"
"[N] and no torque (an emulated attitude loop), no rotor failure, no gust and no\n"
"disturbance: per tick the motor lag (None, or (value [N], decay)), the wind of\n"
"Wind.step_floats (mean: (mx, my, mz [m/s], cos, sin) of the mean wind; turbulence: None, or\n"
"(the 20 constants su, sv, sw, floor, rtol, cached airspeed, the 12 coefficients, C1, C2;\n"
"the state xu, xv1, xv2, xw1, xw2; the list of noise rows; the next row)), then step with\n"
"the tick's attitude command (commands[i], 3 floats). Stops before a tick that Python must\n"
"take (a non-finite state, a coefficient refresh, the noise rows used up); ticks may be 0.\n"
"The same arithmetic in the same order as the Python of one tick after another.");

static PyObject *
chunk(PyObject *self, PyObject *args)
{
    Py_buffer params_view, x_view;
    double mass, thrust_cmd, speed_sum, lag[2] = {0.0, 0.0}, mean[5];
    PyObject *lag_obj, *commands, *mean_obj, *turbulence_obj;
    if (!PyArg_ParseTuple(args, "y*dy*dOO!OOd", &params_view, &mass, &x_view, &thrust_cmd,
                          &lag_obj, &PyList_Type, &commands, &mean_obj, &turbulence_obj,
                          &speed_sum)) {
        return NULL;
    }
    PyObject *result = NULL, *x_tuple = NULL, *u_tuple = NULL, *wind_tuple = NULL;
    PyObject *state_tuple = NULL;
    Turbulence turb_data, *turb = NULL;
    if (params_view.len != (Py_ssize_t)sizeof(double) * N_PARAMS
            || x_view.len != (Py_ssize_t)sizeof(double) * 12) {
        PyErr_SetString(PyExc_ValueError, "params must hold N_PARAMS and x 12 doubles");
        goto done;
    }
    if ((lag_obj != Py_None && read_floats(lag_obj, lag, 2, "lag") < 0)
            || read_floats(mean_obj, mean, 5, "mean") < 0) {
        goto done;
    }
    if (turbulence_obj != Py_None) {
        if (read_turbulence(turbulence_obj, &turb_data) < 0) {
            goto done;
        }
        turb = &turb_data;
    }
    double x[12], u[4] = {0.0, 0.0, 0.0, 0.0}, w_bar = 0.0, wind[3] = {0.0, 0.0, 0.0};
    memcpy(x, x_view.buf, sizeof x);
    Py_ssize_t ticks = run_ticks((const double *)params_view.buf, mass, x, thrust_cmd,
                                 lag_obj != Py_None ? lag : NULL, commands, mean, turb, u,
                                 &w_bar, &speed_sum, wind);
    if (ticks < 0) {
        goto done;
    }
    double none[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
    x_tuple = float_tuple(x, 12);
    u_tuple = float_tuple(u, 4);
    wind_tuple = float_tuple(wind, 3);
    state_tuple = float_tuple(turb != NULL ? turb->s : none, 5);
    if (x_tuple != NULL && u_tuple != NULL && wind_tuple != NULL && state_tuple != NULL) {
        result = Py_BuildValue("(nNNdddNNn)", ticks, x_tuple, u_tuple, w_bar, speed_sum,
                               lag[0], wind_tuple, state_tuple,
                               turb != NULL ? turb->index : (Py_ssize_t)0);
        x_tuple = u_tuple = wind_tuple = state_tuple = NULL;  /* stolen (or freed on failure) */
    }
done:
    Py_XDECREF(x_tuple);
    Py_XDECREF(u_tuple);
    Py_XDECREF(wind_tuple);
    Py_XDECREF(state_tuple);
    PyBuffer_Release(&params_view);
    PyBuffer_Release(&x_view);
    return result;
}

PyDoc_STRVAR(derivative_doc,
"derivative(params, mass, x, u, w_bar, wind, d_p, d_a, speed_sum) -> dx/dt (12 floats)\n\n"
"QuadrotorModel.derivative of the state x (a float64 buffer of 12) with the rotors' u (4),\n"
"w_bar [rad/s], the wind (3) [m/s], the disturbances d_p [m/s^2] and d_a [rad/s^2] (3 each)\n"
"and the rotor speed sum [rad/s], in the arithmetic of QuadrotorModel._derivative.");

static PyObject *
derivative_py(PyObject *self, PyObject *args)
{
    Py_buffer params_view, x_view;
    double mass, w_bar, speed_sum, x[12], u[4], wind[3], dp[3], da[3], out[12];
    PyObject *u_obj, *wind_obj, *dp_obj, *da_obj, *result = NULL;
    if (!PyArg_ParseTuple(args, "y*dy*OdOOOd", &params_view, &mass, &x_view, &u_obj, &w_bar,
                          &wind_obj, &dp_obj, &da_obj, &speed_sum)) {
        return NULL;
    }
    if (params_view.len != (Py_ssize_t)sizeof(double) * N_PARAMS
            || x_view.len != (Py_ssize_t)sizeof(double) * 12) {
        PyErr_SetString(PyExc_ValueError, "params must hold N_PARAMS and x 12 doubles");
        goto done;
    }
    memcpy(x, x_view.buf, sizeof x);
    if (read_floats(u_obj, u, 4, "u") < 0 || read_floats(wind_obj, wind, 3, "wind") < 0
            || read_floats(dp_obj, dp, 3, "d_p") < 0 || read_floats(da_obj, da, 3, "d_a") < 0) {
        goto done;
    }
    derivative((const double *)params_view.buf, mass, x, u, w_bar, wind, dp, da, speed_sum,
               out);
    result = float_tuple(out, 12);
done:
    PyBuffer_Release(&params_view);
    PyBuffer_Release(&x_view);
    return result;
}

static PyMethodDef methods[] = {
    {"step", step, METH_VARARGS, step_doc},
    {"chunk", chunk, METH_VARARGS, chunk_doc},
    {"derivative", derivative_py, METH_VARARGS, derivative_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_plant_kernel",
    "Compiled physics tick of quadrnn_ros.plant.autopilot (see _plant_kernel.c).", -1, methods,
};

PyMODINIT_FUNC
PyInit__plant_kernel(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddIntConstant(m, "N_PARAMS", N_PARAMS) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
