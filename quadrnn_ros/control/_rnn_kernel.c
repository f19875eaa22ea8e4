/*
 * Compiled forward pass and update laws of quadrnn_ros.control.rnn.RNNObserver.
 *
 * The same arithmetic as the observer's numpy code (RNNObserver._estimate_numpy and
 * _update_numpy, the reference the tests compare this against), on the observer's one
 * float64 workspace, so a tick costs two C calls instead of some thirty numpy calls on
 * 5 x 3 arrays. Optional: when this module cannot be built the numpy code runs instead.
 *
 * Workspace layout (n neurons, m = 3 inputs, 3 outputs; row-major, offsets in doubles):
 *   v [n x 3] at 0, b [n x 3] at 3n, c [n x 3] at 6n, w [3] at 9n, delta [3] at 9n + 3,
 *   exh [n] at 9n + 6, z [n x 3] at 10n + 6, h [n] at 13n + 6,
 *   v0 [n x 3] at 14n + 6, b0 at 17n + 6, c0 at 20n + 6, w0 [3] at 23n + 6;
 *   23n + 9 doubles in all. Only the buffer protocol is used (no numpy headers).
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define M 3

static double *
workspace(Py_buffer *view, Py_ssize_t n)
{
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "neurons must be >= 1");
        return NULL;
    }
    if (view->len != (Py_ssize_t)sizeof(double) * (23 * n + 9)) {
        PyErr_Format(PyExc_ValueError,
                     "workspace must hold 23 n + 9 = %zd doubles for n = %zd, got %zd bytes",
                     23 * n + 9, n, view->len);
        return NULL;
    }
    return (double *)view->buf;
}

/* clamp that keeps NaN (as numpy.minimum / numpy.maximum do) */
static inline double
clamp(double value, double lo, double hi)
{
    if (value > hi) {
        value = hi;
    }
    if (value < lo) {
        value = lo;
    }
    return value;
}

PyDoc_STRVAR(estimate_doc,
"estimate(workspace, n, x0, x1, x2) -> (d0, d1, d2)\n\n"
"Forward pass: z_ij = x_j + w_j exh_i - c_ij, h_i = exp(-sum_j z_ij^2 / b_ij^2),\n"
"stored in the workspace; returns D_hat = v^T h.");

static PyObject *
estimate(PyObject *self, PyObject *args)
{
    Py_buffer view;
    Py_ssize_t n;
    double x[M];
    (void)self;
    if (!PyArg_ParseTuple(args, "w*nddd", &view, &n, &x[0], &x[1], &x[2])) {
        return NULL;
    }
    double *ws = workspace(&view, n);
    if (ws == NULL) {
        PyBuffer_Release(&view);
        return NULL;
    }
    const double *v = ws, *b = ws + 3 * n, *c = ws + 6 * n, *w = ws + 9 * n;
    const double *exh = ws + 9 * n + 6;
    double *z = ws + 10 * n + 6, *h = ws + 13 * n + 6;
    double d[M] = {0.0, 0.0, 0.0};
    for (Py_ssize_t i = 0; i < n; ++i) {
        double net = 0.0;
        for (int j = 0; j < M; ++j) {
            double zij = x[j] + exh[i] * w[j] - c[M * i + j];
            double bij = b[M * i + j];
            z[M * i + j] = zij;
            net += zij * zij / (bij * bij);
        }
        h[i] = exp(-net);
        for (int k = 0; k < M; ++k) {
            d[k] += h[i] * v[M * i + k];
        }
    }
    PyBuffer_Release(&view);
    return Py_BuildValue("(ddd)", d[0], d[1], d[2]);
}

PyDoc_STRVAR(update_doc,
"update(workspace, n, e0, e1, e2, dt, eta_v, eta_b, eta_c, eta_w, eta_delta, sigma,\n"
"       bound, delta_bound, b_min, adapt) -> None\n\n"
"Explicit-Euler step of the update laws over dt with error e, using the z and h of the\n"
"preceding estimate(); sigma-modification if sigma > 0, projection to +-bound (b to\n"
"[b_min, bound], Delta to +-delta_bound); with adapt false or dt <= 0 only exh advances. Then exh = h.");

static PyObject *
update(PyObject *self, PyObject *args)
{
    Py_buffer view;
    Py_ssize_t n;
    double e[M], dt, eta_v, eta_b, eta_c, eta_w, eta_delta, sigma, bound, delta_bound, b_min;
    int adapt;
    (void)self;
    if (!PyArg_ParseTuple(args, "w*ndddddddddddddp", &view, &n, &e[0], &e[1], &e[2], &dt,
                          &eta_v, &eta_b, &eta_c, &eta_w, &eta_delta, &sigma, &bound,
                          &delta_bound, &b_min, &adapt)) {
        return NULL;
    }
    double *ws = workspace(&view, n);
    if (ws == NULL) {
        PyBuffer_Release(&view);
        return NULL;
    }
    double *v = ws, *b = ws + 3 * n, *c = ws + 6 * n, *w = ws + 9 * n, *delta = ws + 9 * n + 3;
    double *exh = ws + 9 * n + 6;
    const double *z = ws + 10 * n + 6, *h = ws + 13 * n + 6;
    const double *v0 = ws + 14 * n + 6, *b0 = ws + 17 * n + 6, *c0 = ws + 20 * n + 6;
    const double *w0 = ws + 23 * n + 6;
    if (adapt && dt > 0.0) {
        const double leak = dt * sigma;
        const double two_dt = 2.0 * dt, dt_eta_v = dt * eta_v;
        double dw[M] = {0.0, 0.0, 0.0};
        for (Py_ssize_t i = 0; i < n; ++i) {
            double *vi = v + M * i, *bi = b + M * i, *ci = c + M * i;
            const double *zi = z + M * i;
            double ve = 0.0;
            for (int k = 0; k < M; ++k) {
                ve += vi[k] * e[k];
            }
            /* g_ij = dt * dh_i/dc_ij * (v e)_i = 2 dt h_i (v e)_i z_ij / b_ij^2 */
            const double hv = two_dt * h[i] * ve;
            const double dv_scale = dt_eta_v * h[i];
            for (int j = 0; j < M; ++j) {
                const double bij = bi[j];
                const double g = hv * zi[j] / (bij * bij);
                double db = eta_b * g * zi[j] / bij;
                double dc = eta_c * g;
                double dv = dv_scale * e[j];
                dw[j] += exh[i] * g;
                if (sigma > 0.0) {
                    dv -= leak * eta_v * (vi[j] - v0[M * i + j]);
                    db -= leak * eta_b * (bij - b0[M * i + j]);
                    dc -= leak * eta_c * (ci[j] - c0[M * i + j]);
                }
                vi[j] = clamp(vi[j] + dv, -bound, bound);
                bi[j] = clamp(bij + db, b_min, bound);
                ci[j] = clamp(ci[j] + dc, -bound, bound);
            }
        }
        for (int j = 0; j < M; ++j) {
            double dwj = -eta_w * dw[j];
            double dd = dt * eta_delta * e[j];
            if (sigma > 0.0) {
                dwj -= leak * eta_w * (w[j] - w0[j]);
                dd -= leak * eta_delta * delta[j];
            }
            w[j] = clamp(w[j] + dwj, -bound, bound);
            delta[j] = clamp(delta[j] + dd, -delta_bound, delta_bound);
        }
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        exh[i] = h[i];
    }
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"estimate", estimate, METH_VARARGS, estimate_doc},
    {"update", update, METH_VARARGS, update_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_rnn_kernel",
    "Compiled forward pass and update laws of RNNObserver (see rnn.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__rnn_kernel(void)
{
    return PyModule_Create(&module);
}
