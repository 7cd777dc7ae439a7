/*
 * Integration of a Model Exchange FMU between two communication points, with
 * event location, calling the FMU's C functions directly.
 *
 * The method is Dormand and Prince's embedded Runge-Kutta pair of orders 5
 * and 4 (DOPRI5, the method of scipy.integrate.solve_ivp(method="RK45")) with
 * the usual step-size control: a step is accepted when the weighted RMS norm
 * of the local error estimate, sqrt(mean((e_i / (atol + rtol max(|y_i|,
 * |y_new_i|)))^2)), is at most 1, and the next step is scaled by
 * 0.9 err^(-1/5) within [0.2, 5]. After every accepted step the FMU's
 * CompletedIntegratorStep is called and its event indicators are compared
 * with their values at the previous accepted point. A change of domain (z > 0
 * to z <= 0 or back, FMI's definition of a state event) is located by
 * bisection on the length of the step, each trial a full DOPRI5 step from the
 * step's start, until the bracket is shorter than event_tol; the integration
 * stops at the right end of the bracket (where the indicator has changed
 * sign) with the FMU's time and states set there, for the caller's event mode.
 *
 * cosim_me_integrate does not enter event mode itself: it returns why it
 * stopped (COSIM_ME_STATUS_*), and the caller (cosim.plants.fmu) does the
 * event iteration and calls it again for the rest of the interval.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "cosim_layout.h"
#include "fmi_calls.h"

/* Dormand-Prince 5(4) */
static const double C[7] = {0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0};
static const double A[7][6] = {
    {0, 0, 0, 0, 0, 0},
    {1.0 / 5.0, 0, 0, 0, 0, 0},
    {3.0 / 40.0, 9.0 / 40.0, 0, 0, 0, 0},
    {44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0, 0, 0},
    {19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0, 0},
    {9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0},
    {35.0 / 384.0, 0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0},
};
/* 5th-order weights are A[6]; error weights b5 - b4 (the last: stage 7) */
static const double E[7] = {71.0 / 57600.0, 0, -71.0 / 16695.0, 71.0 / 1920.0,
                            -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0};

/* 0 to go on, 1 to stop (status Discard or worse, recorded) */
static int check(CosimMe *W, int status, int fn)
{
    if (status == FMI_OK) return 0;
    if (status == FMI_WARNING) {
        W->warnings += 1;
        return 0;
    }
    W->failed_fn = fn;
    W->failed_status = status;
    return 1;
}

/* set time and states, read the derivatives into k; 1 on a failed call */
static int derivatives(CosimMe *W, double t, const double y[], double k[])
{
    const size_t n = (size_t)W->n;
    if (check(W, ((FmiSetTime)W->fn[COSIM_ME_FUNCTION_SET_TIME])(W->component, t),
              COSIM_ME_FUNCTION_SET_TIME))
        return 1;
    if (check(W, ((FmiSetStates)W->fn[COSIM_ME_FUNCTION_SET_STATES])(W->component, y, n),
              COSIM_ME_FUNCTION_SET_STATES))
        return 1;
    W->evaluations += 1;
    return check(W, ((FmiGetArray)W->fn[COSIM_ME_FUNCTION_GET_DERIVATIVES])(W->component, k, n),
                 COSIM_ME_FUNCTION_GET_DERIVATIVES);
}

static int indicators(CosimMe *W, double z[])
{
    if (W->nz == 0) return 0;
    return check(W, ((FmiGetArray)W->fn[COSIM_ME_FUNCTION_GET_INDICATORS])(W->component, z,
                                                                      (size_t)W->nz),
                 COSIM_ME_FUNCTION_GET_INDICATORS);
}

/* whether an indicator changed its domain, z > 0 or z <= 0 (FMI's state event) */
static int crossed(const double z_ref[], const double z[], int nz)
{
    int i;
    for (i = 0; i < nz; i++)
        if ((z_ref[i] > 0.0) != (z[i] > 0.0)) return 1;
    return 0;
}

/* One DOPRI5 step of size h from (t, y) with K[0] = f(t, y): y_new, K[1..6]; the FMU is
 * left at (t_end, y_new), t_end being t + h as the caller rounds it. 1 on a failed call. */
static int dopri_step(CosimMe *W, double t, const double y[], double h, double t_end, double K[],
                      double ys[], double y_new[])
{
    const int n = W->n;
    int s, i, j;
    for (s = 1; s < 7; s++) {
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (j = 0; j < s; j++) acc += A[s][j] * K[j * n + i];
            ys[i] = y[i] + h * acc;
        }
        if (s == 6)
            for (i = 0; i < n; i++) y_new[i] = ys[i];
        if (derivatives(W, s < 5 ? t + C[s] * h : t_end, ys, K + s * n)) return 1;
    }
    return 0;
}

static double error_norm(const CosimMe *W, const double y[], const double y_new[],
                         const double K[], double h)
{
    const int n = W->n;
    double acc = 0.0;
    int i, s;
    for (i = 0; i < n; i++) {
        double e = 0.0, sc, r;
        for (s = 0; s < 7; s++) e += E[s] * K[s * n + i];
        sc = W->atol + W->rtol * fmax(fabs(y[i]), fabs(y_new[i]));
        r = h * e / sc;
        acc += r * r;
    }
    return sqrt(acc / (n > 1 ? n : 1));
}

/* CompletedIntegratorStep; 1 on a failed call, *event and *terminate as the FMU says */
static int completed(CosimMe *W, int *event, int *terminate)
{
    int status;
    if (W->fmi3) {
        bool e = false, s = false;
        status = ((FmiCompleted3)W->fn[COSIM_ME_FUNCTION_COMPLETED])(W->component, true, &e, &s);
        *event = e;
        *terminate = s;
    } else {
        int e = 0, s = 0;
        status = ((FmiCompleted2)W->fn[COSIM_ME_FUNCTION_COMPLETED])(W->component, 1, &e, &s);
        *event = e != 0;
        *terminate = s != 0;
    }
    return check(W, status, COSIM_ME_FUNCTION_COMPLETED);
}

/* Integrate the FMU from t0 (states y, indicators z_ref at the last accepted point) towards
 * t1; returns a COSIM_ME_STATUS_* code, W->t the time reached. */
int cosim_me_integrate(CosimMe *W, double t0, double t1)
{
    const int n = W->n, nz = W->nz;
    double *y = W->y, *z_ref = W->z_ref, *K = W->scratch, *ys = K + 7 * n, *y_new = ys + n,
           *z = y_new + n;
    double t = t0, h, span;
    int64_t steps = 0;
    int rejected_last = 0, i;
    W->t = t;
    /* the start: an input set at t0 may have moved an indicator across zero */
    if (derivatives(W, t, y, K)) return COSIM_ME_STATUS_FMI_FAILED;
    if (indicators(W, z)) return COSIM_ME_STATUS_FMI_FAILED;
    if (crossed(z_ref, z, nz)) {
        for (i = 0; i < nz; i++) z_ref[i] = z[i];
        return COSIM_ME_STATUS_STATE_EVENT;
    }
    h = W->h;
    span = t1 - t0;
    if (!(h > 0.0)) h = span;
    while (t < t1) {
        const double h_min = 1e-14 * fmax(1.0, fabs(t));
        double hs = h, t_new, err, fac, h_next;
        int last = 0, status = COSIM_ME_STATUS_REACHED, event, terminate;
        if (steps >= W->max_steps) return COSIM_ME_STATUS_TOO_MANY_STEPS;
        if (t + hs >= t1 - h_min) {
            hs = t1 - t;
            last = 1;
        }
        t_new = last ? t1 : t + hs;
        if (dopri_step(W, t, y, hs, t_new, K, ys, y_new)) return COSIM_ME_STATUS_FMI_FAILED;
        err = error_norm(W, y, y_new, K, hs);
        if (!(err <= 1.0)) { /* also NaN */
            W->rejected += 1;
            fac = err == err ? 0.9 * pow(err, -0.2) : 0.2;
            h = hs * fmax(0.2, fmin(1.0, fac));
            rejected_last = 1;
            if (h < h_min) return COSIM_ME_STATUS_STEP_TOO_SMALL;
            continue;
        }
        steps += 1;
        W->steps += 1;
        fac = err > 0.0 ? 0.9 * pow(err, -0.2) : 5.0;
        h_next = hs * fmax(0.2, fmin(rejected_last ? 1.0 : 5.0, fac));
        rejected_last = 0;
        if (indicators(W, z)) return COSIM_ME_STATUS_FMI_FAILED;
        if (nz && crossed(z_ref, z, nz)) { /* bisection on the step length; K[0] stays valid */
            double lo = 0.0, hi = hs;
            while (hi - lo > W->event_tol) {
                const double mid = 0.5 * (lo + hi);
                if (dopri_step(W, t, y, mid, t + mid, K, ys, y_new))
                    return COSIM_ME_STATUS_FMI_FAILED;
                if (indicators(W, z)) return COSIM_ME_STATUS_FMI_FAILED;
                if (crossed(z_ref, z, nz)) hi = mid;
                else lo = mid;
            }
            if (dopri_step(W, t, y, hi, t + hi, K, ys, y_new)) return COSIM_ME_STATUS_FMI_FAILED;
            if (indicators(W, z)) return COSIM_ME_STATUS_FMI_FAILED;
            t_new = t + hi;
            status = COSIM_ME_STATUS_STATE_EVENT;
        }
        for (i = 0; i < n; i++) y[i] = y_new[i];
        for (i = 0; i < nz; i++) z_ref[i] = z[i];
        t = t_new;
        W->t = t;
        W->h = h_next;
        if (completed(W, &event, &terminate)) return COSIM_ME_STATUS_FMI_FAILED;
        if (terminate) return COSIM_ME_STATUS_TERMINATE;
        if (status == COSIM_ME_STATUS_STATE_EVENT) return COSIM_ME_STATUS_STATE_EVENT;
        if (event) return COSIM_ME_STATUS_STEP_EVENT;
        if (t >= t1) break;
        for (i = 0; i < n; i++) K[i] = K[6 * n + i]; /* FSAL: the last stage is f(t_new, y_new) */
        h = h_next;
    }
    return COSIM_ME_STATUS_REACHED;
}
