/*
 * One Co-Simulation step, for both FMI versions: the states integrated over
 * the communication step with equal RK4 sub-steps of at most max_substep,
 * the inputs held; for a discrete-time model (MODEL_DISCRETE) one
 * model_do_step instead.
 */
#include <math.h>
#include <string.h>

#include "glue.h"

/* A step that needs more RK4 sub-steps than this is refused (it would hang). */
#define MAX_SUBSTEPS_PER_STEP 100000000L

#if !MODEL_DISCRETE
static void rk4_derivatives(ModelVariables *mv, const double s[], double d[])
{
    model_set_states(mv, s);
    model_evaluate(mv);
    model_get_derivatives(mv, d);
}

/* Integrate the states over [t, t + h] with n equal RK4 sub-steps, inputs
 * held. Returns false if a state stops being finite. */
static bool rk4_integrate(ModelVariables *mv, double h, long n)
{
    double s[MODEL_STATE_ARRAY_SIZE], y[MODEL_STATE_ARRAY_SIZE];
    double k1[MODEL_STATE_ARRAY_SIZE], k2[MODEL_STATE_ARRAY_SIZE];
    double k3[MODEL_STATE_ARRAY_SIZE], k4[MODEL_STATE_ARRAY_SIZE];
    const double dt = h / (double)n;
    long step;
    int i;
    model_get_states(mv, s);
    for (step = 0; step < n; step++) {
        rk4_derivatives(mv, s, k1);
        for (i = 0; i < MODEL_N_STATES; i++) y[i] = s[i] + 0.5 * dt * k1[i];
        rk4_derivatives(mv, y, k2);
        for (i = 0; i < MODEL_N_STATES; i++) y[i] = s[i] + 0.5 * dt * k2[i];
        rk4_derivatives(mv, y, k3);
        for (i = 0; i < MODEL_N_STATES; i++) y[i] = s[i] + dt * k3[i];
        rk4_derivatives(mv, y, k4);
        for (i = 0; i < MODEL_N_STATES; i++)
            s[i] += dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
    model_set_states(mv, s);
    model_evaluate(mv);
    for (i = 0; i < MODEL_N_STATES; i++)
        if (!isfinite(s[i])) return false;
    return true;
}
#endif

/* The checks of a doStep call's arguments: ST_OK or an Error (logged). */
static Status check_step_arguments(Instance *inst, double t, double h)
{
    double tol;
    if (!isfinite(h) || !(h > 0.0)) {
        LOG_ERR(inst, "doStep: communication step size %g must be positive and finite", h);
        return ST_ERROR;
    }
    if (!isfinite(t)) {
        LOG_ERR(inst, "doStep: communication point %g is not finite", t);
        return ST_ERROR;
    }
    tol = 1e-9 * fmax(1.0, fabs(inst->time));
    if (fabs(t - inst->time) > tol) {
        LOG_ERR(inst, "doStep: communication point %.17g does not match the FMU time %.17g", t, inst->time);
        return ST_ERROR;
    }
    return ST_OK;
}

Status glue_do_step(Instance *inst, double t, double h)
{
    const char *message = "the model refused the step";
    ModelStatus ms;
    Status st;
#if !MODEL_DISCRETE
    double n_real;
    long n;
#endif
    ModelVariables saved;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_STEP, "doStep");
    st = check_step_arguments(inst, t, h);
    if (st != ST_OK) return st;
#if !MODEL_DISCRETE
    n_real = ceil(h / inst->mv.max_substep - 1e-9);
    if (n_real < 1.0) n_real = 1.0;
    if (!(n_real <= (double)MAX_SUBSTEPS_PER_STEP)) {
        LOG_ERR(inst, "doStep: step %g with max_substep %g needs more than %ld RK4 sub-steps",
                h, inst->mv.max_substep, MAX_SUBSTEPS_PER_STEP);
        return ST_ERROR;
    }
    n = (long)n_real;
#endif
    ms = glue_check_step(inst, &message);
    if (ms == MODEL_DISCARD) {
        glue_log(inst, ST_DISCARD, LOG_DISCARD, "doStep at t = %g: %s", inst->time, message);
        return ST_DISCARD;
    }
    if (ms != MODEL_OK) {
        glue_log(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR,
                 "doStep at t = %g: %s", inst->time, message);
        inst->mode = M_ERROR;
        return ms == MODEL_FATAL ? ST_FATAL : ST_ERROR;
    }
    memcpy(&saved, &inst->mv, sizeof saved);
#if MODEL_DISCRETE
    /* a discrete unit: the model's own step, from the current inputs */
    model_evaluate(&inst->mv);
    ms = model_do_step(&inst->mv, inst->time, h, &message);
    if (ms != MODEL_OK) {
        st = ms == MODEL_FATAL ? ST_FATAL : ms == MODEL_DISCARD ? ST_DISCARD : ST_ERROR;
        glue_log(inst, st, st == ST_DISCARD ? LOG_DISCARD : LOG_ERROR, "doStep at t = %g: %s",
                 inst->time, message);
        memcpy(&inst->mv, &saved, sizeof saved);
        if (st != ST_DISCARD) inst->mode = M_ERROR;
        return st;
    }
#else
    if (!rk4_integrate(&inst->mv, h, n)) {
        LOG_ERR(inst, "doStep at t = %g: the state is no longer finite (diverged); "
                "the state before the step is kept", inst->time);
        memcpy(&inst->mv, &saved, sizeof saved);
        inst->mode = M_ERROR;
        return ST_ERROR;
    }
#endif
    inst->time = t + h;
    return ST_OK;
}
