/* flexfollow._native: one compiled RK4 step of each built-in vehicle model.
 *
 * Each kernel is the Python model's `*_derivative_values` (flexfollow/vehicles)
 * and `flexfollow.sim.integrate.rk4_step_values` written out in C with the
 * same IEEE-754 double operations in the same order, calling the same C
 * library functions (sin, cos, sqrt, pow) that CPython's float and math
 * module call, and Python's own math.hypot. Compiled without floating-point
 * contraction (-ffp-contract=off, see setup.py), a kernel returns the Python
 * step's numbers to the last bit; tests/sim/test_native.py checks that on
 * seeded random states, inputs and environments, every branch included.
 *
 * Where the Python step would raise instead of returning numbers (a division
 * by zero, sin/cos of an infinity, an overflowing power), or where an
 * argument is not what the simulator passes (C-contiguous float64 buffers of
 * the model's sizes), a kernel returns False without writing a result, and
 * the caller runs the Python step: the same numbers, or the same exception.
 *
 * Signature of every kernel (METH_FASTCALL):
 *   kernel(k, x, u, current, wind, force, dt, out) -> bool
 *     k: the model's constants (float64, in the order its Python module builds
 *        them), x: state, u: actuator command, current/wind/force: (3,)
 *        environment (NED), dt: step [s], out: the state after the step.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <string.h>

/* Exact IEEE-754 double arithmetic or no build (the package then steps in Python):
 * no fused multiply-add, no extended-precision intermediates (x87), no fast-math. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif
#if defined(__FAST_MATH__) || (defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD != 0)
#error "flexfollow._native needs strict double arithmetic (FLT_EVAL_METHOD 0, no fast-math)"
#endif
#ifdef _MSC_VER
/* the C library's functions, as CPython's math module calls them, not intrinsics */
#pragma function(sin, cos, pow, atan2, fmod, ceil, hypot, exp)
#endif

#define ABI_VERSION 6 /* flexfollow.compiled.ABI: the Python side refuses another build */

#define MAX_STATE 16
#define MAX_CONSTANTS 64

static PyObject *py_hypot = NULL; /* math.hypot */

typedef struct {
    const double *current;
    const double *wind;
    const double *force;
} env_t;

/* A model's derivative: 1 = done, 0 = the Python step must decide (it would
 * raise), -1 = a Python exception is set. */
typedef int (*deriv_fn)(const double *k, const double *x, const double *u, const env_t *env,
                        double *dx);

/* ---------------------------------------------------------------- USV (usv.py) */
enum {
    U_M11, U_M22, U_M23, U_M32, U_M33, U_INV_DET,
    U_XU, U_XUU, U_XUUU,
    U_YV, U_YVV, U_YRV, U_YR, U_YVR, U_YRR,
    U_NV, U_NVV, U_NRV, U_NR, U_NVR, U_NRR,
    U_CCF, U_H, U_TWIN, U_LO1, U_HI1, U_LO2, U_HI2, U_IT1, U_IT2, U_RATE1, U_RATE2,
    U_ARM, U_KA, U_KS, U_XT, U_YT,
    U_N_K
};

static int usv_deriv(const double *k, const double *x, const double *u, const env_t *env,
                     double *dx)
{
    const double m11 = k[U_M11], m22 = k[U_M22], m23 = k[U_M23], m32 = k[U_M32];
    const double m33 = k[U_M33], inv_det = k[U_INV_DET];
    const double lo1 = k[U_LO1], hi1 = k[U_HI1], lo2 = k[U_LO2], hi2 = k[U_HI2];
    const double rate1 = k[U_RATE1], rate2 = k[U_RATE2];
    const double ccf = k[U_CCF], h = k[U_H];
    double psi = x[2], ur = x[3], vr = x[4], r = x[5], a1 = x[6], a2 = x[7];
    double c1 = u[0], c2 = u[1];
    double cn = env->current[0], ce = env->current[1];
    double fn = env->force[0], fe = env->force[1];
    double d1, d2, tau_u, tau_r, cpsi, spsi, fx, fy, au, av, ar;
    double d11, d22, d23, d32, d33, mvr, X, Y, N;

    c1 = c1 < lo1 ? lo1 : (c1 > hi1 ? hi1 : c1);
    c2 = c2 < lo2 ? lo2 : (c2 > hi2 ? hi2 : c2);
    d1 = (c1 - a1) * k[U_IT1];
    d1 = d1 < -rate1 ? -rate1 : (d1 > rate1 ? rate1 : d1);
    d2 = (c2 - a2) * k[U_IT2];
    d2 = d2 < -rate2 ? -rate2 : (d2 > rate2 ? rate2 : d2);
    a1 = a1 < lo1 ? lo1 : (a1 > hi1 ? hi1 : a1);
    a2 = a2 < lo2 ? lo2 : (a2 > hi2 ? hi2 : a2);
    if (k[U_TWIN] != 0.0) {
        double t1 = (a1 > 0.0 ? k[U_KA] : k[U_KS]) * a1 * fabs(a1);
        double t2 = (a2 > 0.0 ? k[U_KA] : k[U_KS]) * a2 * fabs(a2);
        tau_u = t1 + t2;
        tau_r = k[U_ARM] * (t1 - t2);
    }
    else {
        tau_u = a1;
        tau_r = a2;
    }
    if (isinf(psi)) {
        return 0; /* math.cos raises */
    }
    cpsi = cos(psi);
    spsi = sin(psi);
    fx = cpsi * fn + spsi * fe;
    fy = cpsi * fe - spsi * fn;

    au = fabs(ur);
    av = fabs(vr);
    ar = fabs(r);
    d11 = -k[U_XU] - k[U_XUU] * au - k[U_XUUU] * ur * ur;
    d22 = -k[U_YV] - k[U_YVV] * av - k[U_YRV] * ar;
    d23 = -k[U_YR] - k[U_YVR] * av - k[U_YRR] * ar;
    d32 = -k[U_NV] - k[U_NVV] * av - k[U_NRV] * ar;
    d33 = -k[U_NR] - k[U_NVR] * av - k[U_NRR] * ar;
    mvr = m22 * vr + m23 * r;

    X = tau_u + fx + mvr * r - d11 * ur;
    Y = fy - m11 * ur * r - d22 * vr - d23 * r;
    N = tau_r + k[U_XT] * fy - k[U_YT] * fx - mvr * ur + m11 * ur * vr - d32 * vr - d33 * r;

    if (ccf > 0.0) {
        double w1 = vr - h * r;
        double w2 = vr + h * r;
        if (w1 * w2 >= 0.0) {
            double s = vr > 0.0 ? ccf : -ccf;
            double L = 2.0 * h;
            Y -= s * (vr * vr * L + r * r * L * L * L / 12.0);
            N -= s * (vr * r * L * L * L / 6.0);
        }
        else {
            double aw1 = fabs(w1), aw2 = fabs(w2);
            double q1 = pow(aw1, 3.0);
            double q2 = pow(aw2, 3.0);
            double r3 = 3.0 * r, rr = r * r, f1, f2;
            if ((isinf(q1) && !isinf(aw1)) || (isinf(q2) && !isinf(aw2))) {
                return 0; /* float ** int overflows: OverflowError */
            }
            if (r3 == 0.0 || rr == 0.0) {
                return 0; /* ZeroDivisionError */
            }
            Y -= ccf * (q2 - q1) / r3;
            f1 = 0.25 * w1 * q1 - vr * q1 / 3.0;
            f2 = 0.25 * w2 * q2 - vr * q2 / 3.0;
            N -= ccf * (f2 - f1) / rr;
        }
    }
    if (m11 == 0.0) {
        return 0;
    }
    dx[0] = cpsi * ur - spsi * vr + cn;
    dx[1] = spsi * ur + cpsi * vr + ce;
    dx[2] = r;
    dx[3] = X / m11;
    dx[4] = (m33 * Y - m23 * N) * inv_det;
    dx[5] = (m22 * N - m32 * Y) * inv_det;
    dx[6] = d1;
    dx[7] = d2;
    return 1;
}

/* ---------------------------------------------------------------- AUV (auv.py) */
enum {
    A_RPM_MAX, A_RUDDER_MAX, A_PLANE_MAX, A_U_REF, A_PITCH_OMEGA, A_T_FIN,
    A_SPEED_PER_RPM, A_T_SURGE, A_MASS, A_NOMOTO_K, A_NOMOTO_T, A_PITCH_ZETA,
    A_PLANE_GAIN, A_T_RPM,
    A_N_K
};

static int auv_deriv(const double *k, const double *x, const double *u, const env_t *env,
                     double *dx)
{
    double psi = x[3], th = x[4], us = x[5], r = x[6], q = x[7], rpm = x[8];
    double dr = x[9], ds = x[10];
    double nc = u[0], drc = u[1], dsc = u[2], lim;
    double cn = env->current[0], ce = env->current[1], cd = env->current[2];
    double fn = env->force[0], fe = env->force[1], fd = env->force[2];
    double cth, sth, cps, sps, fx, s, w, inv_tf;

    if (nc > k[A_RPM_MAX]) {
        nc = k[A_RPM_MAX];
    }
    else if (nc < 0.0) {
        nc = 0.0;
    }
    lim = k[A_RUDDER_MAX];
    if (drc > lim) {
        drc = lim;
    }
    else if (drc < -lim) {
        drc = -lim;
    }
    lim = k[A_PLANE_MAX];
    if (dsc > lim) {
        dsc = lim;
    }
    else if (dsc < -lim) {
        dsc = -lim;
    }
    if (isinf(th) || isinf(psi)) {
        return 0; /* math.cos raises */
    }
    if (k[A_U_REF] == 0.0 || k[A_T_FIN] == 0.0 || k[A_T_SURGE] == 0.0 || k[A_MASS] == 0.0 ||
        k[A_NOMOTO_T] == 0.0 || k[A_T_RPM] == 0.0) {
        return 0; /* ZeroDivisionError */
    }
    cth = cos(th);
    sth = sin(th);
    cps = cos(psi);
    sps = sin(psi);
    fx = (fn * cps + fe * sps) * cth - fd * sth;
    s = us / k[A_U_REF];
    w = k[A_PITCH_OMEGA];
    inv_tf = 1.0 / k[A_T_FIN];
    dx[0] = us * cth * cps + cn;
    dx[1] = us * cth * sps + ce;
    dx[2] = -us * sth + cd;
    dx[3] = r;
    dx[4] = q;
    dx[5] = (k[A_SPEED_PER_RPM] * rpm - us) / k[A_T_SURGE] + fx / k[A_MASS];
    dx[6] = (k[A_NOMOTO_K] * s * dr - r) / k[A_NOMOTO_T];
    dx[7] = -2.0 * k[A_PITCH_ZETA] * w * q - w * w * sth + k[A_PLANE_GAIN] * s * fabs(s) * ds;
    dx[8] = (nc - rpm) / k[A_T_RPM];
    dx[9] = (drc - dr) * inv_tf;
    dx[10] = (dsc - ds) * inv_tf;
    return 1;
}

/* -------------------------------------------------------- multirotor (multirotor.py) */
enum {
    M_A_XY_MAX, M_A_UP_MAX, M_A_DOWN_MAX, M_YAW_RATE_MAX, M_MASS, M_DRAG, M_TAU_ATT,
    M_TAU_YAW,
    M_N_K
};

/* Python's math.hypot(a, b) (its own algorithm, not the C library's). */
static int python_hypot(double a, double b, double *out)
{
    PyObject *args[2], *res;
    args[0] = PyFloat_FromDouble(a);
    args[1] = PyFloat_FromDouble(b);
    if (args[0] == NULL || args[1] == NULL) {
        Py_XDECREF(args[0]);
        Py_XDECREF(args[1]);
        return -1;
    }
    res = PyObject_Vectorcall(py_hypot, args, 2, NULL);
    Py_DECREF(args[0]);
    Py_DECREF(args[1]);
    if (res == NULL) {
        return -1;
    }
    *out = PyFloat_AsDouble(res);
    Py_DECREF(res);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 1;
}

static int multirotor_deriv(const double *k, const double *x, const double *u,
                            const env_t *env, double *dx)
{
    double vn = x[3], ve = x[4], vd = x[5], an = x[6], ae = x[7], ad = x[8], r = x[10];
    double cn = u[0], ce = u[1], cd = u[2], rc = u[3];
    double amax = k[M_A_XY_MAX], rmax = k[M_YAW_RATE_MAX];
    double wn = env->wind[0], we = env->wind[1], wd = env->wind[2];
    double fn = env->force[0], fe = env->force[1], fd = env->force[2];
    double rn, re, rd, inv_m, kd, inv_tau;

    /* |(cn, ce)| > a_xy,max: decided by Python's hypot wherever the squares
     * cannot decide it (within a relative 1e-9 of the limit, or overflowing) */
    if (!(amax * amax >= DBL_MIN && cn * cn + ce * ce < amax * amax * (1.0 - 1e-9))) {
        double hh;
        int ok = python_hypot(cn, ce, &hh);
        if (ok != 1) {
            return ok;
        }
        if (hh > amax) {
            double kk = amax / hh;
            cn *= kk;
            ce *= kk;
        }
    }
    if (cd < -k[M_A_UP_MAX]) {
        cd = -k[M_A_UP_MAX];
    }
    else if (cd > k[M_A_DOWN_MAX]) {
        cd = k[M_A_DOWN_MAX];
    }
    if (rc > rmax) {
        rc = rmax;
    }
    else if (rc < -rmax) {
        rc = -rmax;
    }
    if (k[M_MASS] == 0.0 || k[M_TAU_ATT] == 0.0 || k[M_TAU_YAW] == 0.0) {
        return 0; /* ZeroDivisionError */
    }
    rn = vn - wn;
    re = ve - we;
    rd = vd - wd;
    inv_m = 1.0 / k[M_MASS];
    kd = k[M_DRAG] * inv_m * sqrt(rn * rn + re * re + rd * rd);
    inv_tau = 1.0 / k[M_TAU_ATT];
    dx[0] = vn;
    dx[1] = ve;
    dx[2] = vd;
    dx[3] = an - kd * rn + fn * inv_m;
    dx[4] = ae - kd * re + fe * inv_m;
    dx[5] = ad - kd * rd + fd * inv_m;
    dx[6] = (cn - an) * inv_tau;
    dx[7] = (ce - ae) * inv_tau;
    dx[8] = (cd - ad) * inv_tau;
    dx[9] = r;
    dx[10] = (rc - r) / k[M_TAU_YAW];
    return 1;
}

/* ---------------------------------------------------- simple marine (simple_marine.py) */
enum {
    S_THRUST_FACTOR, S_TURN_LOSS, S_TAU_SPEED, S_MAX_ACCEL, S_MAX_DECEL, S_MASS,
    S_TURN_RATE, S_DEG, S_TAU_THRUST, S_TAU_RUDDER,
    S_N_K
};

static int simple_marine_deriv(const double *k, const double *x, const double *u,
                               const env_t *env, double *dx)
{
    double psi = x[2], us = x[3], th = x[4], rd = x[5];
    double tc = u[0], rc = u[1];
    double cn = env->current[0], ce = env->current[1];
    double fn = env->force[0], fe = env->force[1];
    double cps, sps, target, du, r;

    if (tc > 100.0) {
        tc = 100.0;
    }
    else if (tc < 0.0) {
        tc = 0.0;
    }
    if (rc > 100.0) {
        rc = 100.0;
    }
    else if (rc < -100.0) {
        rc = -100.0;
    }
    if (isinf(psi)) {
        return 0; /* math.cos raises */
    }
    if (k[S_THRUST_FACTOR] == 0.0 || k[S_TAU_SPEED] == 0.0 || k[S_MASS] == 0.0 ||
        k[S_TAU_THRUST] == 0.0 || k[S_TAU_RUDDER] == 0.0) {
        return 0; /* ZeroDivisionError */
    }
    cps = cos(psi);
    sps = sin(psi);
    target = th / k[S_THRUST_FACTOR] * (1.0 - k[S_TURN_LOSS] * fabs(rd) * 0.01);
    du = (target - us) / k[S_TAU_SPEED];
    if (du > k[S_MAX_ACCEL]) {
        du = k[S_MAX_ACCEL];
    }
    else if (du < -k[S_MAX_DECEL]) {
        du = -k[S_MAX_DECEL];
    }
    du += (fn * cps + fe * sps) / k[S_MASS];
    r = us > 0.0 ? rd * k[S_TURN_RATE] * 0.01 * th * 0.02 * k[S_DEG] : 0.0;
    dx[0] = us * cps + cn;
    dx[1] = us * sps + ce;
    dx[2] = r;
    dx[3] = du;
    dx[4] = (tc - th) / k[S_TAU_THRUST];
    dx[5] = (rc - rd) / k[S_TAU_RUDDER];
    return 1;
}

/* ---------------------------------------------------------------- RK4 (integrate.py) */
static int rk4(deriv_fn f, Py_ssize_t n, const double *k, const double *x, const double *u,
               const env_t *env, double dt, double *out)
{
    double k1[MAX_STATE], k2[MAX_STATE], k3[MAX_STATE], k4[MAX_STATE], y[MAX_STATE];
    double h2 = 0.5 * dt, c;
    Py_ssize_t i;
    int ok;

    if ((ok = f(k, x, u, env, k1)) != 1) {
        return ok;
    }
    for (i = 0; i < n; i++) {
        y[i] = x[i] + h2 * k1[i];
    }
    if ((ok = f(k, y, u, env, k2)) != 1) {
        return ok;
    }
    for (i = 0; i < n; i++) {
        y[i] = x[i] + h2 * k2[i];
    }
    if ((ok = f(k, y, u, env, k3)) != 1) {
        return ok;
    }
    for (i = 0; i < n; i++) {
        y[i] = x[i] + dt * k3[i];
    }
    if ((ok = f(k, y, u, env, k4)) != 1) {
        return ok;
    }
    c = dt / 6.0;
    for (i = 0; i < n; i++) {
        out[i] = x[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
    return 1;
}

/* A float64 C-contiguous buffer of exactly `n` elements (writable if asked);
 * 0 (no exception) if it is anything else. */
static int get_doubles(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Clear();
        return 0;
    }
    if (view->ndim != 1 || view->itemsize != (Py_ssize_t)sizeof(double) || view->format == NULL ||
        strcmp(view->format, "d") != 0 || view->len != n * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(view);
        return 0;
    }
    return 1;
}

static PyObject *run_kernel(deriv_fn f, Py_ssize_t n_k, Py_ssize_t n_x, Py_ssize_t n_u,
                            PyObject *const *args, Py_ssize_t nargs, const char *name)
{
    Py_buffer views[7];
    Py_ssize_t sizes[7] = {n_k, n_x, n_u, 3, 3, 3, n_x};
    int got = 0, ok = 0;
    double dt;
    env_t env;

    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError,
                     "%s(k, x, u, current, wind, force, dt, out) takes 8 arguments, got %zd",
                     name, nargs);
        return NULL;
    }
    if (!PyFloat_CheckExact(args[6])) {
        Py_RETURN_FALSE; /* Python's arithmetic on another type: the Python step decides */
    }
    dt = PyFloat_AS_DOUBLE(args[6]);
    for (got = 0; got < 7; got++) {
        PyObject *obj = args[got < 6 ? got : 7];
        if (!get_doubles(obj, &views[got], sizes[got], got == 6)) {
            break;
        }
    }
    if (got == 7) {
        /* private copies: `out` may overlap any input */
        double kc[MAX_CONSTANTS], xc[MAX_STATE], uc[MAX_STATE], cur[3], wind[3], force[3];
        memcpy(kc, views[0].buf, (size_t)n_k * sizeof(double));
        memcpy(xc, views[1].buf, (size_t)n_x * sizeof(double));
        memcpy(uc, views[2].buf, (size_t)n_u * sizeof(double));
        memcpy(cur, views[3].buf, sizeof cur);
        memcpy(wind, views[4].buf, sizeof wind);
        memcpy(force, views[5].buf, sizeof force);
        env.current = cur;
        env.wind = wind;
        env.force = force;
        ok = rk4(f, n_x, kc, xc, uc, &env, dt, (double *)views[6].buf);
    }
    while (got-- > 0) {
        PyBuffer_Release(&views[got]);
    }
    if (ok < 0) {
        return NULL;
    }
    return PyBool_FromLong(ok == 1);
}

/* ------------------------------------------- USV autopilot (usv.py, USVAutopilot.command) */

/* Python's float % for a divisor w != 0: the remainder takes the divisor's sign. */
static double py_mod(double v, double w)
{
    double mod = fmod(v, w);
    if (mod != 0.0 || isnan(mod)) {
        if ((w < 0.0) != (mod < 0.0)) {
            mod += w;
        }
    }
    else {
        mod = copysign(0.0, w);
    }
    return mod;
}

/* flexfollow.angles.wrap_pi */
static double wrap_pi(double a)
{
    const double pi = 3.141592653589793;
    if (-pi < a && a <= pi) {
        return a;
    }
    return pi - py_mod(pi - a, 2.0 * pi);
}

/* builtins.min(a, b) and max(a, b) on floats: the first unless the second is
 * strictly smaller (larger) */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }
static double clamp_sym(double v, double lim) { return v < -lim ? -lim : (v > lim ? lim : v); }

enum {
    P_STOP_SPEED, P_SPEED_TOP, P_SPEED_TC, P_ACCEL_MAX, P_M11, P_XU, P_XUU, P_XUUU,
    P_KP_U, P_KI_U, P_ZU_MAX, P_YAW_RATE_MAX, P_LAT_ACCEL_MAX, P_M_YAW, P_D_YAW,
    P_YAW_QUAD, P_KP_R, P_KD_R, P_KI_R, P_ZR_MAX, P_TWIN, P_ARM, P_T_LO, P_T_HI,
    P_K_AHEAD, P_K_ASTERN, P_TX_LO, P_TX_HI, P_U_LO1, P_U_LO2, P_U_HI1, P_U_HI2,
    P_CRAB_TC, P_COURSE_SPEED, P_CRAB_MAX,
    P_N_K
};

#define REF_MAX_SUBSTEP 0.1 /* flexfollow.vehicles.reference.MAX_SUBSTEP */
#define REF_MAX_SUBSTEPS 1000000.0 /* beyond: the Python loop decides (slowly) */

static PyObject *s_started, *s_u_ref, *s_z_u, *s_z_r, *s_psi_target, *s_beta;
static PyObject *s_psi, *s_rate, *s_accel, *s_k1, *s_k2, *s_k3, *s_accel_max, *s_omega;

/* An attribute that is a Python float (exactly), or -1 (no exception set): then
 * the Python method decides, with whatever the attribute is. */
static int get_float_attr(PyObject *obj, PyObject *name, double *out)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL) {
        PyErr_Clear();
        return -1;
    }
    if (!PyFloat_CheckExact(v)) {
        Py_DECREF(v);
        return -1;
    }
    *out = PyFloat_AS_DOUBLE(v);
    Py_DECREF(v);
    return 0;
}

static int set_float_attr(PyObject *obj, PyObject *name, double value)
{
    PyObject *v = PyFloat_FromDouble(value);
    int rc;
    if (v == NULL) {
        return -1;
    }
    rc = PyObject_SetAttr(obj, name, v);
    Py_DECREF(v);
    return rc;
}

/* USVAutopilot._crab; 0 where Python would raise (never: atan2 does not). */
static double usv_crab(const double *k, double vn, double ve, double sog, double psi)
{
    double b;
    if (sog <= k[P_COURSE_SPEED]) {
        return 0.0;
    }
    b = wrap_pi(atan2(ve, vn) - psi);
    return clamp_sym(b, k[P_CRAB_MAX]);
}

/* usv_autopilot(k, ap, ref, vn, ve, psi, r, speed, course, dt) -> (c1, c2) or None.
 * USVAutopilot.command on the autopilot `ap` and its HeadingReference `ref`:
 * reads their state attributes, writes them back only once the whole step is
 * computed; None (nothing written) where the Python method would raise or a
 * value is not finite, so the caller runs the Python method. */
static PyObject *usv_autopilot(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer kv;
    const double *k;
    PyObject *ap, *refo, *res = NULL;
    double in[7], vn, ve, psi, r, u_d, chi_d, dt, sog, h;
    double u_ref, z_u, z_r, psi_target, beta, rpsi, rrate, raccel;
    double du, sigma, chi_hat, e_u, tau_x, rate_max, r_d, e_psi, e_r, tau_n, c1, c2;
    double ref_k1, ref_k2, ref_k3, ref_amax, ref_omega;
    int started, moving, x_hi, x_lo, n_hi, n_lo, i, truth;
    PyObject *started_obj;
    (void)self;

    if (nargs != 10) {
        PyErr_Format(PyExc_TypeError, "usv_autopilot takes 10 arguments, got %zd", nargs);
        return NULL;
    }
    ap = args[1];
    refo = args[2];
    for (i = 0; i < 7; i++) {
        if (!PyFloat_CheckExact(args[3 + i])) {
            Py_RETURN_NONE; /* Python's arithmetic on another type: the method decides */
        }
        in[i] = PyFloat_AS_DOUBLE(args[3 + i]);
    }
    vn = in[0]; ve = in[1]; psi = in[2]; r = in[3]; u_d = in[4]; chi_d = in[5]; dt = in[6];
    if (!isfinite(vn) || !isfinite(ve) || !isfinite(psi) || !isfinite(r)) {
        Py_RETURN_NONE;
    }
    if (!get_doubles(args[0], &kv, P_N_K, 0)) {
        Py_RETURN_NONE;
    }
    k = (const double *)kv.buf;

    /* the state, read as the Python method reads it (only once started), and the
     * reference model's own constants (it reads them at every step); anything that is
     * not a Python float: the method decides */
    started_obj = PyObject_GetAttr(ap, s_started);
    if (started_obj == NULL) {
        PyErr_Clear();
        goto defer;
    }
    truth = (started_obj == Py_True) ? 1 : ((started_obj == Py_False) ? 0 : -1);
    Py_DECREF(started_obj);
    if (truth < 0) {
        goto defer;
    }
    started = truth;
    u_ref = z_u = z_r = psi_target = beta = rpsi = rrate = raccel = 0.0;
    if (started &&
        (get_float_attr(ap, s_u_ref, &u_ref) < 0 || get_float_attr(ap, s_z_u, &z_u) < 0 ||
         get_float_attr(ap, s_z_r, &z_r) < 0 ||
         get_float_attr(ap, s_psi_target, &psi_target) < 0 ||
         get_float_attr(ap, s_beta, &beta) < 0 || get_float_attr(refo, s_psi, &rpsi) < 0 ||
         get_float_attr(refo, s_rate, &rrate) < 0 || get_float_attr(refo, s_accel, &raccel) < 0)) {
        goto defer;
    }
    if (get_float_attr(refo, s_k1, &ref_k1) < 0 || get_float_attr(refo, s_k2, &ref_k2) < 0 ||
        get_float_attr(refo, s_k3, &ref_k3) < 0 ||
        get_float_attr(refo, s_accel_max, &ref_amax) < 0 ||
        get_float_attr(refo, s_omega, &ref_omega) < 0) {
        goto defer;
    }
    {
        double hyp;
        if (python_hypot(vn, ve, &hyp) != 1) {
            goto done;
        }
        sog = hyp;
    }
    if (!started) {
        u_ref = py_min(sog, k[P_SPEED_TOP]);
        z_u = 0.0;
        rpsi = py_mod(psi, 2.0 * 3.141592653589793);
        rrate = r;
        raccel = 0.0;
        z_r = 0.0;
        psi_target = psi;
        beta = usv_crab(k, vn, ve, sog, psi);
    }
    h = (dt > 0.0 && isfinite(dt)) ? dt : 0.0;

    /* speed reference */
    if (!isfinite(u_d) || u_d < k[P_STOP_SPEED]) {
        u_d = 0.0;
        moving = 0;
    }
    else {
        u_d = py_min(u_d, k[P_SPEED_TOP]);
        moving = 1;
    }
    du = (u_d - u_ref) / k[P_SPEED_TC];
    du = clamp_sym(du, k[P_ACCEL_MAX]);
    if (h > 0.0) {
        double nxt = u_ref + h * du;
        if ((nxt - u_d) * (u_ref - u_d) < 0.0) {
            nxt = u_d;
        }
        u_ref = nxt;
    }
    sigma = py_min(1.0, u_ref / k[P_STOP_SPEED]);
    chi_hat = psi + beta;
    if (isinf(chi_hat)) {
        goto defer; /* math.cos raises */
    }
    e_u = vn * cos(chi_hat) + ve * sin(chi_hat) - u_ref;
    tau_x = k[P_M11] * du + (-k[P_XU] - k[P_XUU] * u_ref - k[P_XUUU] * u_ref * u_ref) * u_ref;
    tau_x -= sigma * (k[P_KP_U] * e_u + k[P_KI_U] * z_u);

    /* heading reference (HeadingReference.step) */
    if (moving && isfinite(chi_d)) {
        psi_target = py_mod(chi_d - beta, 2.0 * 3.141592653589793);
    }
    rate_max = py_min(k[P_YAW_RATE_MAX], k[P_LAT_ACCEL_MAX] / py_max(u_ref, 1e-6));
    if (h > 0.0) {
        double k1 = ref_k1, k2 = ref_k2, k3 = ref_k3, amax = ref_amax;
        double x = h * ref_omega, hs, n_sub;
        long long j, n;
        if (x <= REF_MAX_SUBSTEP) {
            n_sub = 1.0;
        }
        else {
            double q = x / REF_MAX_SUBSTEP;
            if (!(q <= REF_MAX_SUBSTEPS)) {
                goto defer; /* math.ceil of inf/nan raises; a huge loop is Python's */
            }
            n_sub = ceil(q);
        }
        hs = h / n_sub;
        n = (long long)n_sub;
        for (j = 0; j < n; j++) {
            double jerk = k3 * wrap_pi(psi_target - rpsi) - k2 * rrate - k1 * raccel;
            rpsi += hs * rrate;
            rrate += hs * raccel;
            raccel += hs * jerk;
            raccel = raccel < -amax ? -amax : (raccel > amax ? amax : raccel);
            if (rrate > rate_max) {
                rrate = rate_max;
                raccel = py_min(raccel, 0.0);
            }
            else if (rrate < -rate_max) {
                rrate = -rate_max;
                raccel = py_max(raccel, 0.0);
            }
        }
        rpsi = py_mod(rpsi, 2.0 * 3.141592653589793);
    }
    r_d = rrate;
    e_psi = wrap_pi(psi - rpsi);
    e_r = r - r_d;
    tau_n = k[P_M_YAW] * raccel + (k[P_D_YAW] + k[P_YAW_QUAD] * fabs(r_d)) * r_d -
            k[P_KP_R] * e_psi - k[P_KD_R] * e_r - k[P_KI_R] * z_r;

    /* mixing */
    if (!isfinite(tau_x)) {
        tau_x = 0.0;
    }
    if (!isfinite(tau_n)) {
        tau_n = 0.0;
    }
    if (k[P_TWIN] != 0.0) {
        double t_lo = k[P_T_LO], t_hi = k[P_T_HI], dmax = t_hi - t_lo, diff, s_lo, s_hi, tot;
        double tp, ts;
        if (k[P_ARM] == 0.0 || k[P_K_AHEAD] == 0.0 || k[P_K_ASTERN] == 0.0) {
            goto defer; /* ZeroDivisionError */
        }
        diff = tau_n / k[P_ARM];
        n_hi = diff > dmax;
        n_lo = diff < -dmax;
        diff = n_hi ? dmax : (n_lo ? -dmax : diff);
        s_lo = 2.0 * t_lo + fabs(diff);
        s_hi = 2.0 * t_hi - fabs(diff);
        x_hi = tau_x > s_hi;
        x_lo = tau_x < s_lo;
        tot = x_hi ? s_hi : (x_lo ? s_lo : tau_x);
        tp = py_min(py_max(0.5 * (tot + diff), t_lo), t_hi);
        ts = py_min(py_max(0.5 * (tot - diff), t_lo), t_hi);
        c1 = tp >= 0.0 ? sqrt(tp / k[P_K_AHEAD]) : -sqrt(-tp / k[P_K_ASTERN]);
        c2 = ts >= 0.0 ? sqrt(ts / k[P_K_AHEAD]) : -sqrt(-ts / k[P_K_ASTERN]);
    }
    else {
        x_hi = tau_x > k[P_TX_HI];
        x_lo = tau_x < k[P_TX_LO];
        c1 = x_hi ? k[P_TX_HI] : (x_lo ? k[P_TX_LO] : tau_x);
        n_hi = tau_n > k[P_U_HI2];
        n_lo = tau_n < k[P_U_LO2];
        c2 = n_hi ? k[P_U_HI2] : (n_lo ? k[P_U_LO2] : tau_n);
    }
    c1 = py_min(py_max(c1, k[P_U_LO1]), k[P_U_HI1]);
    c2 = py_min(py_max(c2, k[P_U_LO2]), k[P_U_HI2]);

    /* integrators, crab estimate */
    if (h > 0.0) {
        if (sigma <= 0.0) {
            z_u = 0.0;
        }
        else if (!((x_hi && e_u < 0.0) || (x_lo && e_u > 0.0)) && isfinite(e_u)) {
            z_u = clamp_sym(z_u + h * e_u, k[P_ZU_MAX]);
        }
        if (!((n_hi && e_psi < 0.0) || (n_lo && e_psi > 0.0)) && isfinite(e_psi)) {
            z_r = clamp_sym(z_r + h * e_psi, k[P_ZR_MAX]);
        }
        if (fabs(rrate) < 0.2 * k[P_YAW_RATE_MAX]) {
            double kk = py_min(1.0, h / k[P_CRAB_TC]);
            beta = beta + kk * wrap_pi(usv_crab(k, vn, ve, sog, psi) - beta);
        }
    }

    /* commit (the result made first: nothing written if that fails) */
    res = Py_BuildValue("(dd)", c1, c2);
    if (res == NULL) {
        goto done;
    }
    if (PyObject_SetAttr(ap, s_started, Py_True) < 0 || set_float_attr(ap, s_u_ref, u_ref) < 0 ||
        set_float_attr(ap, s_z_u, z_u) < 0 || set_float_attr(ap, s_z_r, z_r) < 0 ||
        set_float_attr(ap, s_psi_target, psi_target) < 0 || set_float_attr(ap, s_beta, beta) < 0 ||
        set_float_attr(refo, s_psi, rpsi) < 0 || set_float_attr(refo, s_rate, rrate) < 0 ||
        set_float_attr(refo, s_accel, raccel) < 0) {
        Py_CLEAR(res);
        goto done;
    }
    goto done;
defer:
    res = Py_None;
    Py_INCREF(res);
done:
    PyBuffer_Release(&kv);
    return res;
}

static PyObject *usv_rk4(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    return run_kernel(usv_deriv, U_N_K, 8, 2, args, nargs, "usv_rk4");
}

static PyObject *auv_rk4(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    return run_kernel(auv_deriv, A_N_K, 11, 3, args, nargs, "auv_rk4");
}

static PyObject *multirotor_rk4(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    return run_kernel(multirotor_deriv, M_N_K, 11, 4, args, nargs, "multirotor_rk4");
}

static PyObject *simple_marine_rk4(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    return run_kernel(simple_marine_deriv, S_N_K, 6, 2, args, nargs, "simple_marine_rk4");
}

/* ------------------------------ turn-rate backup check (safety.py, SafetyFilter._turning) */

#define TURN_MAX_GRID 512
#define TURN_SMALL_OBS 8 /* obstacles held on the stack; more: the heap */

/* numpy's float64 minimum: the first unless it is not <= the second and not NaN */
static double np_minimum(double a, double b) { return (a <= b || isnan(a)) ? a : b; }

/* numpy's pairwise summation of a contiguous float64 array (np.add.reduce) */
static double pairwise_sum(const double *a, Py_ssize_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            res += a[i];
        }
        return res;
    }
    if (n <= 128) {
        double r[8], res;
        Py_ssize_t i;
        for (int j = 0; j < 8; j++) {
            r[j] = a[j];
        }
        for (i = 8; i < n - (n % 8); i += 8) {
            for (int j = 0; j < 8; j++) {
                r[j] += a[i + j];
            }
        }
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) {
            res += a[i];
        }
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* args[idx[i]] (Python floats, and finite with `finite`) into f[idx[i]], i < n: 1, or 0
 * where one is not (the kernel declines) */
static int read_floats(PyObject *const *args, const int *idx, size_t n, double *f, int finite)
{
    for (size_t i = 0; i < n; i++) {
        PyObject *a = args[idx[i]];
        if (!PyFloat_CheckExact(a)) {
            return 0;
        }
        f[idx[i]] = PyFloat_AS_DOUBLE(a);
        if (finite && !isfinite(f[idx[i]])) {
            return 0;
        }
    }
    return 1;
}

/* An optional float argument: None (*has = 0) or a Python float (*has = 1, *value);
 * 0 for anything else (the kernel declines). */
static int optional_float(PyObject *obj, int *has, double *value)
{
    if (obj == Py_None) {
        *has = 0;
        return 1;
    }
    if (!PyFloat_CheckExact(obj)) {
        return 0;
    }
    *has = 1;
    *value = PyFloat_AS_DOUBLE(obj);
    return 1;
}

/* A float64 array of `ndim` dimensions (the last of `cols` elements when ndim is 2),
 * any strides: 1; 0 (no exception) if it is anything else; -1 with an exception
 * that is not about the object's type (out of memory, an interrupt). */
static int get_strided(PyObject *obj, Py_buffer *view, int ndim, Py_ssize_t cols)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_STRIDES | PyBUF_FORMAT) != 0) {
        if (!PyErr_ExceptionMatches(PyExc_TypeError) &&
            !PyErr_ExceptionMatches(PyExc_BufferError)) {
            return -1; /* MemoryError, KeyboardInterrupt, ...: the caller's to raise */
        }
        PyErr_Clear();
        return 0;
    }
    if (view->ndim != ndim || view->itemsize != (Py_ssize_t)sizeof(double) ||
        view->format == NULL || strcmp(view->format, "d") != 0 ||
        (ndim == 2 && view->shape[1] != cols) || view->shape[0] < 1) {
        PyBuffer_Release(view);
        return 0;
    }
    return 1;
}

static double at2(const Py_buffer *v, Py_ssize_t i, Py_ssize_t j)
{
    return *(const double *)((const char *)v->buf + i * v->strides[0] + j * v->strides[1]);
}

static double at1(const Py_buffer *v, Py_ssize_t i)
{
    return *(const double *)((const char *)v->buf + i * v->strides[0]);
}

/* numpy's float64 maximum: the first unless it is not >= the second and not NaN */
static double np_maximum(double a, double b) { return (a >= b || isnan(a)) ? a : b; }

/* One phase of margin_one's trajectory, samples k0 <= k < k1 (the hold: from the
 * start, towards the set-point's course at `rate`, the speed settling from `s_from`
 * to `s_to`; the backup: its time from the hold's end, `shift`, a step response when
 * tau = 0): the heading, speed and their cos/sin, as _time_grid and margin_one
 * compute them. */
static int turn_phase(Py_ssize_t k0, Py_ssize_t k1, const double *t, double half, int backup,
                      double shift, double tau, double t_d, double sign, double rate,
                      double abs_d, double chi_start, double s_from, double s_to,
                      double *head, double *speed_t, double *cos_h, double *sin_h)
{
    int quiet = 1; /* 0: numpy would warn of an overflow that leaves no infinity here */
    for (Py_ssize_t k = k0; k < k1; k++) {
        double x = backup ? (t[k] - half) - shift : t[k] - half;
        double scaled = tau > 0.0 ? -x / tau : 0.0;
        double lag = tau > 0.0 ? exp(scaled) : (backup && x <= 0.0 ? 1.0 : 0.0);
        double turn = np_maximum(x - t_d, 0.0);
        double angle = rate * turn;
        /* -x / tau overflowing (a subnormal tau) becomes exp's 0, and rate * turn
         * overflowing np.minimum's |d|: finite numbers where numpy warns */
        quiet = quiet && !(isinf(scaled) && isfinite(x)) && !(isinf(angle) && isfinite(rate));
        head[k] = sign * np_minimum(angle, abs_d);
        head[k] += chi_start;
        speed_t[k] = (s_from - s_to) * lag;
        speed_t[k] += s_to;
        cos_h[k] = cos(head[k]);
        sin_h[k] = sin(head[k]);
    }
    return quiet;
}

/* The arithmetic of margin_one (SafetyFilter._turning), its time grid
 * (SafetyFilter._time_grid) included, on C doubles; 1 = done (*worst set), 0 = the
 * Python code must decide (it would raise, or a value is not finite somewhere:
 * numpy would warn, and its warnings may be errors). */
#if defined(__GNUC__) && !defined(__clang__)
/* head[n_hold - 1] and speed_t[n_hold - 1] are read only when n_hold > 0, after
 * turn_phase wrote samples 0 .. n_hold - 1: GCC cannot see it through the call */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
static int turn_margin_values(double cx, double cy, double chi0, double s0, double rate,
                              int has_radius, double radius, double tau, double t_d,
                              double hold, Py_ssize_t n_t, const double *p0, const double *vo,
                              const double *h_now, Py_ssize_t n_obs, Py_ssize_t near,
                              double reach, double u_b, double w_b, double *worst)
{
    const double pi = 3.141592653589793, two_pi = 2.0 * 3.141592653589793;
    double t[TURN_MAX_GRID], head[TURN_MAX_GRID], speed_t[TURN_MAX_GRID],
        cos_h[TURN_MAX_GRID], sin_h[TURN_MAX_GRID], prod[TURN_MAX_GRID];
    double spd = hypot(cx, cy), chi_c = chi0, w1 = rate, d1, d2, sign1, sign2, abs1, abs2;
    double backup, step, half, shift, chi_h, s_h, dx_h, dy_h, hold_time, ax, ay, chi_away;
    double best = 0.0;
    Py_ssize_t k, m, n_hold = 0;
    int finite = 1;

    /* the grid (_time_grid): HOLD of the set-point, then the backup */
    if (w_b == 0.0 || n_t < 1 || n_t > TURN_MAX_GRID) {
        return 0; /* Python: ZeroDivisionError (or a grid this kernel does not hold) */
    }
    backup = py_min(pi / w_b, 120.0) + 3.0 * tau + t_d + 5.0;
    step = (hold + backup) / (double)n_t;
    half = 0.5 * step;
    for (k = 0; k < n_t; k++) {
        t[k] = ((double)k + 1.0) * step;
        n_hold += (t[k] - half) <= hold;
    }
    shift = (double)n_hold * step;

    if (spd > 1e-9) {
        chi_c = atan2(cy, cx);
    }
    if (has_radius) {
        if (radius == 0.0) {
            return 0; /* Python: ZeroDivisionError */
        }
        w1 = py_min(w1, py_max(spd, 1e-3) / radius);
    }
    d1 = py_mod(chi_c - chi0 + pi, two_pi) - pi;
    sign1 = d1 > 0.0 ? 1.0 : (d1 < 0.0 ? -1.0 : 0.0);
    abs1 = fabs(d1);
    finite = turn_phase(0, n_hold, t, half, 0, 0.0, tau, t_d, sign1, w1, abs1, chi0, s0, spd,
                        head, speed_t, cos_h, sin_h);
    if (n_hold) {
        chi_h = head[n_hold - 1];
        s_h = speed_t[n_hold - 1];
        for (k = 0; k < n_hold; k++) {
            prod[k] = speed_t[k] * cos_h[k];
        }
        dx_h = step * pairwise_sum(prod, n_hold);
        for (k = 0; k < n_hold; k++) {
            prod[k] = speed_t[k] * sin_h[k];
        }
        dy_h = step * pairwise_sum(prod, n_hold);
    }
    else {
        chi_h = chi0;
        s_h = s0;
        dx_h = 0.0;
        dy_h = 0.0;
    }
    hold_time = (double)n_hold * step;
    ay = p0[2 * near + 1] + dy_h - vo[2 * near + 1] * hold_time;
    ax = p0[2 * near] + dx_h - vo[2 * near] * hold_time;
    chi_away = atan2(ay, ax);
    d2 = py_mod(chi_away - chi_h + pi, two_pi) - pi;
    sign2 = d2 > 0.0 ? 1.0 : (d2 < 0.0 ? -1.0 : 0.0);
    abs2 = fabs(d2);
    finite = turn_phase(n_hold, n_t, t, half, 1, shift, tau, t_d, sign2, w_b, abs2, chi_h, s_h,
                        u_b, head, speed_t, cos_h, sin_h) && finite;
    /* speed_t *= step; disp = cumsum(speed_t * cos/sin) (a running sum) */
    for (k = 0; k < n_t; k++) {
        speed_t[k] *= step;
        cos_h[k] = speed_t[k] * cos_h[k];
        sin_h[k] = speed_t[k] * sin_h[k];
        if (k) {
            cos_h[k] = cos_h[k - 1] + cos_h[k];
            sin_h[k] = sin_h[k - 1] + sin_h[k];
        }
        finite = finite && isfinite(head[k]) && isfinite(cos_h[k]) && isfinite(sin_h[k]);
    }
    finite = finite && isfinite(dx_h) && isfinite(dy_h) && isfinite(chi_away) && isfinite(step);
    for (m = 0; m < n_obs && finite; m++) {
        double px = p0[2 * m], py = p0[2 * m + 1], wx = vo[2 * m], wy = vo[2 * m + 1];
        double h0 = h_now[m], floor_m = !(h0 > 0.0) ? h0 : 0.0, low = 0.0;
        for (k = 0; k < n_t; k++) {
            double rx = px + cos_h[k] - wx * t[k];
            double ry = py + sin_h[k] - wy * t[k];
            double h = sqrt(rx * rx + ry * ry) - reach;
            double v = h - floor_m;
            if (!isfinite(v)) {
                finite = 0;
                break;
            }
            low = k == 0 ? v : np_minimum(low, v);
        }
        best = m == 0 ? low : np_minimum(best, low);
    }
    if (!finite) {
        return 0;
    }
    *worst = best;
    return 1;
}
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

/* turn_margin(cx, cy, chi0, s0, turn_rate, turn_radius, time_constant, turn_delay, hold,
 *             n_grid, p0, vo, h_now, near, reach, u_b, w_b) -> float | None
 * margin_one's worst margin, or None where the Python code must run (an argument
 * of another type, a value not finite). turn_rate and turn_radius: a float or None;
 * p0, vo: (M, 2) float64, h_now (M,) float64, any strides. */
static PyObject *turn_margin(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const int floats[] = {0, 1, 2, 3, 6, 7, 8, 14, 15, 16};
    double f[17];
    double rate = INFINITY, radius = 0.0, worst = 0.0;
    int has_rate = 0, has_radius = 0, ok = 0, got = 0;
    Py_ssize_t n_grid, near;
    Py_buffer v[3]; /* p0, vo, h_now */
    (void)self;

    if (nargs != 17) {
        PyErr_Format(PyExc_TypeError, "turn_margin takes 17 arguments, got %zd", nargs);
        return NULL;
    }
    if (!read_floats(args, floats, sizeof floats / sizeof floats[0], f, 0) ||
        !optional_float(args[4], &has_rate, &rate) ||
        !optional_float(args[5], &has_radius, &radius)) {
        Py_RETURN_NONE;
    }
    if (!has_rate) {
        rate = INFINITY;
    }
    if (!PyLong_CheckExact(args[9]) || !PyLong_CheckExact(args[13])) {
        Py_RETURN_NONE;
    }
    n_grid = PyLong_AsSsize_t(args[9]);
    near = PyLong_AsSsize_t(args[13]);
    if ((n_grid == -1 || near == -1) && PyErr_Occurred()) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    if (get_strided(args[10], &v[0], 2, 2) == 1 && ++got &&
        get_strided(args[11], &v[1], 2, 2) == 1 && ++got &&
        get_strided(args[12], &v[2], 1, 0) == 1 && ++got &&
        v[1].shape[0] == v[0].shape[0] && v[2].shape[0] == v[0].shape[0] && near >= 0 &&
        near < v[0].shape[0]) {
        Py_ssize_t n_obs = v[0].shape[0];
        double small[5 * TURN_SMALL_OBS], *buf = small;
        if (n_obs > TURN_SMALL_OBS) {
            buf = PyMem_Malloc((size_t)n_obs * 5 * sizeof(double));
        }
        if (buf != NULL) {
            double *p0 = buf, *vo = buf + 2 * n_obs, *h_now = buf + 4 * n_obs;
            for (Py_ssize_t m = 0; m < n_obs; m++) {
                p0[2 * m] = at2(&v[0], m, 0);
                p0[2 * m + 1] = at2(&v[0], m, 1);
                vo[2 * m] = at2(&v[1], m, 0);
                vo[2 * m + 1] = at2(&v[1], m, 1);
                h_now[m] = at1(&v[2], m);
            }
            ok = turn_margin_values(f[0], f[1], f[2], f[3], rate, has_radius, radius, f[6],
                                    f[7], f[8], n_grid, p0, vo, h_now, n_obs, near, f[14], f[15],
                                    f[16], &worst);
            if (buf != small) {
                PyMem_Free(buf);
            }
        }
    }
    while (got-- > 0) {
        PyBuffer_Release(&v[got]);
    }
    if (PyErr_Occurred()) {
        return NULL;
    }
    if (!ok) {
        Py_RETURN_NONE;
    }
    return PyFloat_FromDouble(worst);
}

/* SafetyConfig.rate_at(speed); 0 where Python raises (a zero turn radius) */
static int rate_at(int has_rate, double rate, int has_radius, double radius, double speed,
                   double *w)
{
    *w = has_rate ? rate : INFINITY;
    if (has_radius) {
        if (radius == 0.0) {
            return 0;
        }
        *w = py_min(*w, py_max(speed, 1e-3) / radius);
    }
    return 1;
}

/* turn_recoverable(cx, cy, rx, ry, vx, vy, obstacles, velocities, delay, reach, u_top,
 *                  u_min, turn_rate, turn_radius, time_constant, turn_delay, hold,
 *                  n_grid, rz) -> float | None
 * SafetyFilter._turning's first test, whether the set-point (cx, cy) is recoverable by
 * the full-speed backup (u_top) or the slowest one (u_min): margin_one(u_top) where it
 * is >= 0, else margin_one(u_min) (recoverable where >= 0), from the own state
 * (rx, ry, rz), (vx, vy) predicted at t + delay and the obstacles (M, 3) with their
 * velocities (M, 3) (float64, any strides): the set-up of _turning (p0, h_now, s0,
 * chi0, the nearest obstacle) and margin_one twice, on C doubles. None where the
 * Python code must run (another type, a value not finite: also in the vertical
 * column, which only the Python's arrays compute, and where numpy would warn). */
static PyObject *turn_recoverable(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const int floats[] = {0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 14, 15, 16, 18};
    double f[19], rate = INFINITY, radius = 0.0, worst = 0.0, s0, chi0, w_b;
    double small[5 * TURN_SMALL_OBS], *buf = small;
    int has_rate = 0, has_radius = 0, ok = 0, got = 0;
    Py_ssize_t n_grid, n_obs = 0, near = 0;
    Py_buffer v[2]; /* obstacles, velocities */
    (void)self;

    if (nargs != 19) {
        PyErr_Format(PyExc_TypeError, "turn_recoverable takes 19 arguments, got %zd", nargs);
        return NULL;
    }
    if (!read_floats(args, floats, sizeof floats / sizeof floats[0], f, 1) ||
        !optional_float(args[12], &has_rate, &rate) ||
        !optional_float(args[13], &has_radius, &radius)) {
        Py_RETURN_NONE;
    }
    if (!has_rate) {
        rate = INFINITY;
    }
    if (!PyLong_CheckExact(args[17])) {
        Py_RETURN_NONE;
    }
    n_grid = PyLong_AsSsize_t(args[17]);
    if (n_grid == -1 && PyErr_Occurred()) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    if (get_strided(args[6], &v[0], 2, 3) == 1 && ++got &&
        get_strided(args[7], &v[1], 2, 3) == 1 && ++got && v[1].shape[0] == v[0].shape[0]) {
        n_obs = v[0].shape[0];
        if (n_obs > TURN_SMALL_OBS) {
            buf = PyMem_Malloc((size_t)n_obs * 5 * sizeof(double));
        }
        ok = buf != NULL;
    }
    if (ok) {
        /* p0 = (r_hat - (obstacles + velocities * delay))[:, :2], vo = velocities[:, :2],
         * h_now = sqrt(einsum("md,md->m", p0, p0)) - reach, near = argmin(h_now) */
        double *p0 = buf, *vo = buf + 2 * n_obs, *h_now = buf + 4 * n_obs, d = f[8];
        for (Py_ssize_t m = 0; m < n_obs && ok; m++) {
            p0[2 * m] = f[2] - (at2(&v[0], m, 0) + at2(&v[1], m, 0) * d);
            p0[2 * m + 1] = f[3] - (at2(&v[0], m, 1) + at2(&v[1], m, 1) * d);
            vo[2 * m] = at2(&v[1], m, 0);
            vo[2 * m + 1] = at2(&v[1], m, 1);
            h_now[m] = sqrt(p0[2 * m] * p0[2 * m] + p0[2 * m + 1] * p0[2 * m + 1]) - f[9];
            ok = isfinite(h_now[m]) && isfinite(vo[2 * m]) && isfinite(vo[2 * m + 1]) &&
                 isfinite(f[18] - (at2(&v[0], m, 2) + at2(&v[1], m, 2) * d));
            if (ok && h_now[m] < h_now[near]) {
                near = m;
            }
        }
        if (ok && python_hypot(f[4], f[5], &s0) < 0) {
            ok = -1;
        }
        if (ok == 1) {
            chi0 = s0 > 1e-6 ? atan2(f[5], f[4]) : atan2(f[1], f[0]);
            /* margin_one(u_top) (f[10]), then margin_one(u_min) (f[11]) where that is < 0 */
            for (int b = 10; b <= 11 && ok == 1 && !(b == 11 && worst >= 0.0); b++) {
                ok = rate_at(has_rate, rate, has_radius, radius, f[b], &w_b) &&
                     turn_margin_values(f[0], f[1], chi0, s0, rate, has_radius, radius, f[14],
                                        f[15], f[16], n_grid, p0, vo, h_now, n_obs, near, f[9],
                                        f[b], w_b, &worst);
            }
        }
    }
    if (buf != small && buf != NULL) {
        PyMem_Free(buf);
    }
    while (got-- > 0) {
        PyBuffer_Release(&v[got]);
    }
    if (ok < 0 || PyErr_Occurred()) {
        return NULL;
    }
    if (!ok) {
        Py_RETURN_NONE;
    }
    return PyFloat_FromDouble(worst);
}

/* ------------------------- own-state prediction (safety.py, SafetyLayer.predict) */

#define PREDICT_MAX_SUBSTEPS 1000000.0 /* beyond: the Python loop decides (slowly) */

/* SafetyLayer._turn_segment on doubles; 1 = done, 0 = the Python code must decide,
 * -1 = a Python exception (from math.hypot). */
static int turn_segment(double *r, double *v, const double *nu, double dur, double tau,
                        double u_min, int has_rate, double rate, int has_radius,
                        double radius)
{
    double hyp, s_c, chi_c = 0.0, spd, chi, steps, h, decay, x = r[0], y = r[1];
    int has_chi_c;
    Py_ssize_t n;
    if (python_hypot(nu[0], nu[1], &hyp) < 0 || python_hypot(v[0], v[1], &spd) < 0) {
        return -1;
    }
    s_c = py_max(hyp, u_min);
    has_chi_c = s_c > 1e-9;
    if (has_chi_c) {
        chi_c = atan2(nu[1], nu[0]);
    }
    if (spd > 1e-9) {
        chi = atan2(v[1], v[0]);
    }
    else {
        chi = (has_chi_c && chi_c != 0.0) ? chi_c : 0.0; /* chi_c or 0.0 */
    }
    steps = ceil(dur / 0.1); /* math.ceil: an int, here below 2**53 */
    if (!(steps <= PREDICT_MAX_SUBSTEPS)) {
        return 0; /* NaN or inf: Python raises; a huge count: Python's loop */
    }
    n = steps < 1.0 ? 1 : (Py_ssize_t)steps;
    h = dur / (double)n;
    decay = tau > 0.0 ? exp(-h / tau) : 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (has_chi_c) {
            double w;
            if (!rate_at(has_rate, rate, has_radius, radius, spd, &w)) {
                return 0;
            }
            w = w * h;
            chi += py_max(-w, py_min(w, wrap_pi(chi_c - chi)));
        }
        spd = s_c + (spd - s_c) * decay;
        if (!isfinite(chi)) {
            return 0; /* math.cos(inf) raises */
        }
        x += spd * cos(chi) * h;
        y += spd * sin(chi) * h;
    }
    r[0] = x;
    r[1] = y;
    r[2] = r[2] + nu[2] * dur;
    v[0] = spd * cos(chi);
    v[1] = spd * sin(chi);
    v[2] = nu[2];
    return 1;
}

/* (t_j, (x, y, z)) of the sent set-points: 1 = read, 0 = not Python floats so */
static int sent_entry(PyObject *item, double *tj, double *nu)
{
    PyObject *vec;
    if (!PyTuple_CheckExact(item) || PyTuple_GET_SIZE(item) != 2) {
        return 0;
    }
    vec = PyTuple_GET_ITEM(item, 1);
    if (!PyFloat_CheckExact(PyTuple_GET_ITEM(item, 0)) || !PyTuple_CheckExact(vec) ||
        PyTuple_GET_SIZE(vec) != 3) {
        return 0;
    }
    *tj = PyFloat_AS_DOUBLE(PyTuple_GET_ITEM(item, 0));
    for (int i = 0; i < 3; i++) {
        PyObject *c = PyTuple_GET_ITEM(vec, i);
        if (!PyFloat_CheckExact(c)) {
            return 0;
        }
        nu[i] = PyFloat_AS_DOUBLE(c);
    }
    return 1;
}

/* own_prediction(sent, t, delay, time_constant, u_min, turn_rate, turn_radius,
 *                rx, ry, rz, vx, vy, vz) -> (rx, ry, rz, vx, vy, vz) | None
 * SafetyLayer.predict for delay > 0: the set-points sent (a sequence of
 * (t_j, (x, y, z)), oldest first) replayed through the lag (and the turn-rate limit,
 * where turn_rate or turn_radius is not None), or None where the Python code must run
 * (another type, a value not finite, a sub-step count beyond the kernel's). */
static PyObject *own_prediction(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const int floats[] = {1, 2, 3, 4, 7, 8, 9, 10, 11, 12};
    double f[13], r[3], v[3], t, td, tau, u_min, rate = 0.0, radius = 0.0, start;
    int has_rate = 0, has_radius = 0, turn, ok = 1;
    PyObject *seq;
    Py_ssize_t n;
    (void)self;

    if (nargs != 13) {
        PyErr_Format(PyExc_TypeError, "own_prediction takes 13 arguments, got %zd", nargs);
        return NULL;
    }
    if (!read_floats(args, floats, sizeof floats / sizeof floats[0], f, 1) ||
        !optional_float(args[5], &has_rate, &rate) ||
        !optional_float(args[6], &has_radius, &radius)) {
        Py_RETURN_NONE;
    }
    turn = has_rate || has_radius; /* SafetyConfig.turn_limited */
    t = f[1];
    td = f[2];
    tau = f[3];
    u_min = f[4];
    for (int i = 0; i < 3; i++) {
        r[i] = f[7 + i];
        v[i] = f[10 + i];
    }
    if (!(td > 0.0)) {
        Py_RETURN_NONE; /* predict returns the state itself: Python's copy */
    }
    if (!PySequence_Check(args[0])) {
        Py_RETURN_NONE; /* an iterator, say: not used up here, the Python's to refuse */
    }
    seq = PySequence_Fast(args[0], "own_prediction: sent must be a sequence");
    if (seq == NULL) {
        if (!PyErr_ExceptionMatches(PyExc_TypeError)) {
            return NULL; /* MemoryError, KeyboardInterrupt, ...: raised */
        }
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    n = PySequence_Fast_GET_SIZE(seq);
    start = t;
    {
        PyObject **items = PySequence_Fast_ITEMS(seq);
        double tj, nu[3], t_next, nu_next[3];
        if (n > 0 && !sent_entry(items[0], &tj, nu)) {
            ok = 0;
        }
        for (Py_ssize_t j = 0; j < n && ok; j++) {
            double lo, hi, dur;
            if (j + 1 < n) {
                if (!sent_entry(items[j + 1], &t_next, nu_next)) {
                    ok = 0;
                    break;
                }
            }
            else {
                t_next = t;
            }
            lo = py_max(tj + td, start);
            hi = py_min(t_next + td, t + td);
            if (!(hi <= lo)) {
                if (lo > start) { /* before the oldest known set-point acts: hold */
                    double gap = lo - start;
                    for (int i = 0; i < 3; i++) {
                        r[i] = r[i] + v[i] * gap;
                    }
                }
                dur = hi - lo;
                if (turn) {
                    int got = turn_segment(r, v, nu, dur, tau, u_min, has_rate, rate, has_radius,
                                           radius);
                    if (got < 0) {
                        Py_DECREF(seq);
                        return NULL;
                    }
                    ok = got;
                }
                else if (tau > 0.0) {
                    double e = exp(-dur / tau), k = tau * (1.0 - e);
                    for (int i = 0; i < 3; i++) {
                        r[i] += nu[i] * dur + (v[i] - nu[i]) * k;
                    }
                    for (int i = 0; i < 3; i++) {
                        v[i] = nu[i] + (v[i] - nu[i]) * e;
                    }
                }
                else {
                    for (int i = 0; i < 3; i++) {
                        r[i] = r[i] + nu[i] * dur;
                        v[i] = nu[i];
                    }
                }
                start = hi;
            }
            tj = t_next;
            nu[0] = nu_next[0];
            nu[1] = nu_next[1];
            nu[2] = nu_next[2];
        }
    }
    Py_DECREF(seq);
    if (ok && start < t + td) {
        double gap = t + td - start;
        for (int i = 0; i < 3; i++) {
            r[i] = r[i] + v[i] * gap;
        }
    }
    for (int i = 0; i < 3 && ok; i++) {
        ok = isfinite(r[i]) && isfinite(v[i]);
    }
    if (!ok) {
        Py_RETURN_NONE;
    }
    return Py_BuildValue("(dddddd)", r[0], r[1], r[2], v[0], v[1], v[2]);
}

static PyMethodDef methods[] = {
    {"usv_rk4", (PyCFunction)(void (*)(void))usv_rk4, METH_FASTCALL,
     "One RK4 step of the 3-DOF USV model (flexfollow.vehicles.usv)."},
    {"usv_autopilot", (PyCFunction)(void (*)(void))usv_autopilot, METH_FASTCALL,
     "USVAutopilot.command (flexfollow.vehicles.usv) on the autopilot's own state."},
    {"auv_rk4", (PyCFunction)(void (*)(void))auv_rk4, METH_FASTCALL,
     "One RK4 step of the reduced AUV model (flexfollow.vehicles.auv)."},
    {"multirotor_rk4", (PyCFunction)(void (*)(void))multirotor_rk4, METH_FASTCALL,
     "One RK4 step of the point-mass multirotor (flexfollow.vehicles.multirotor)."},
    {"simple_marine_rk4", (PyCFunction)(void (*)(void))simple_marine_rk4, METH_FASTCALL,
     "One RK4 step of the uSimMarine-like vehicle (flexfollow.vehicles.simple_marine)."},
    {"turn_margin", (PyCFunction)(void (*)(void))turn_margin, METH_FASTCALL,
     "The turn-rate check's worst margin of one set-point (flexfollow.safety)."},
    {"turn_recoverable", (PyCFunction)(void (*)(void))turn_recoverable, METH_FASTCALL,
     "SafetyFilter._turning's first test: the margin that decides (flexfollow.safety)."},
    {"own_prediction", (PyCFunction)(void (*)(void))own_prediction, METH_FASTCALL,
     "SafetyLayer.predict: the sent set-points replayed through the lag (flexfollow.safety)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "flexfollow._native",
    "Compiled RK4 steps of the built-in vehicle models (see flexfollow.sim.integrate).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__native(void)
{
    PyObject *m, *sizes, *math = PyImport_ImportModule("math");
    if (math == NULL) {
        return NULL;
    }
    Py_XDECREF(py_hypot);
    py_hypot = PyObject_GetAttrString(math, "hypot");
    Py_DECREF(math);
    if (py_hypot == NULL) {
        return NULL;
    }
    s_started = PyUnicode_InternFromString("_started");
    s_u_ref = PyUnicode_InternFromString("_u_ref");
    s_z_u = PyUnicode_InternFromString("_z_u");
    s_z_r = PyUnicode_InternFromString("_z_r");
    s_psi_target = PyUnicode_InternFromString("_psi_target");
    s_beta = PyUnicode_InternFromString("_beta");
    s_psi = PyUnicode_InternFromString("psi");
    s_rate = PyUnicode_InternFromString("rate");
    s_accel = PyUnicode_InternFromString("accel");
    s_k1 = PyUnicode_InternFromString("_k1");
    s_k2 = PyUnicode_InternFromString("_k2");
    s_k3 = PyUnicode_InternFromString("_k3");
    s_accel_max = PyUnicode_InternFromString("accel_max");
    s_omega = PyUnicode_InternFromString("omega");
    if (!s_started || !s_u_ref || !s_z_u || !s_z_r || !s_psi_target || !s_beta || !s_psi ||
        !s_rate || !s_accel || !s_k1 || !s_k2 || !s_k3 || !s_accel_max || !s_omega) {
        return NULL;
    }
    /* each kernel's number of constants: the Python side checks its arrays against it */
    sizes = Py_BuildValue("{sisisisisi}", "usv_rk4", (int)U_N_K, "auv_rk4", (int)A_N_K,
                          "multirotor_rk4", (int)M_N_K, "simple_marine_rk4", (int)S_N_K,
                          "usv_autopilot", (int)P_N_K);
    if (sizes == NULL) {
        return NULL;
    }
    m = PyModule_Create(&module);
    if (m == NULL) {
        Py_DECREF(sizes);
        return NULL;
    }
    if (PyModule_AddIntConstant(m, "ABI", ABI_VERSION) < 0 ||
        PyModule_AddObject(m, "CONSTANTS", sizes) < 0) {
        Py_DECREF(sizes);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
