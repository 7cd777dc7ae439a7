/*
 * Model Exchange, for both FMI versions: time and states set by the
 * importer's integrator, derivatives, nominals and event indicators read,
 * event mode and continuous-time mode, the event update of a model with
 * events (MODEL_HAS_EVENTS) and the step check after each integrator step.
 */
#include <math.h>
#include <string.h>

#include "glue.h"

Status glue_set_time(Instance *inst, double t)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_EVENT | M_CONT, "setTime");
    if (!isfinite(t)) {
        LOG_ERR(inst, "setTime: time %g is not finite", t);
        return ST_ERROR;
    }
    inst->time = t;
    return ST_OK;
}

Status glue_set_states(Instance *inst, const double x[], size_t nx)
{
    size_t i;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_EVENT | M_CONT, "setContinuousStates");
    CHECK_COUNT(inst, nx, MODEL_N_STATES, "the number of states", "setContinuousStates");
    if (nx == 0) return ST_OK;
    CHECK_NOT_NULL(inst, x, "setContinuousStates");
    for (i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            LOG_ERR(inst, "setContinuousStates: state %lu is %g; nothing was set", (unsigned long)i, x[i]);
            return ST_ERROR;
        }
    }
    model_set_states(&inst->mv, x);
    return ST_OK;
}

Status glue_get_state_vector(Instance *inst, double out[], size_t nx, StateVector which, const char *fname)
{
    size_t i;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, which == VEC_NOMINALS ? M_ANY : M_READABLE, fname);
    CHECK_COUNT(inst, nx, MODEL_N_STATES, "the number of states", fname);
    if (nx == 0) return ST_OK;
    CHECK_NOT_NULL(inst, out, fname);
    if (which == VEC_NOMINALS) {
        for (i = 0; i < nx; i++) out[i] = 1.0;
        return ST_OK;
    }
    glue_refresh(inst);
    if (which == VEC_STATES) model_get_states(&inst->mv, out);
    else model_get_derivatives(&inst->mv, out);
    return ST_OK;
}

Status glue_event_indicators(Instance *inst, double z[], size_t nz)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_READABLE, "getEventIndicators");
    CHECK_COUNT(inst, nz, MODEL_N_EVENT_INDICATORS, "the number of event indicators",
                "getEventIndicators");
    if (nz == 0) return ST_OK;
    CHECK_NOT_NULL(inst, z, "getEventIndicators");
    glue_refresh(inst);
    model_get_event_indicators(&inst->mv, z);
    return ST_OK;
}

Status glue_enter_event_mode(Instance *inst)
{
    CHECK_INSTANCE(inst);
    if (inst->interface != IF_ME) return glue_unsupported(inst, "enterEventMode (Co-Simulation without event mode)");
    CHECK_MODE(inst, M_EVENT | M_CONT, "enterEventMode");
    inst->mode = M_EVENT;
    return ST_OK;
}

#if MODEL_HAS_EVENTS
/* The model's event update at the instance's time, into *r. */
static Status event_update(Instance *inst, EventResult *r, const char *fname)
{
    const char *message = "the model refused the event";
    ModelEventInfo info;
    ModelStatus ms;
    ModelVariables saved;
    memset(&info, 0, sizeof info);
    memcpy(&saved, &inst->mv, sizeof saved);
    model_evaluate(&inst->mv);
    ms = model_event_update(&inst->mv, inst->time, &info, &message);
    if (ms != MODEL_OK) {
        Status st = ms == MODEL_FATAL ? ST_FATAL : ms == MODEL_DISCARD ? ST_DISCARD : ST_ERROR;
        glue_log(inst, st, st == ST_DISCARD ? LOG_DISCARD : LOG_ERROR,
                 "%s at t = %g: %s", fname, inst->time, message);
        if (st == ST_DISCARD) memcpy(&inst->mv, &saved, sizeof saved);
        else inst->mode = M_ERROR;
        return st;
    }
    model_evaluate(&inst->mv);
    if (info.next_event_time_defined && !(isfinite(info.next_event_time)
                                         && info.next_event_time > inst->time)) {
        LOG_ERR(inst, "%s at t = %g: the model's next time event %g is not after the "
                "current time", fname, inst->time, info.next_event_time);
        inst->mode = M_ERROR;
        return ST_ERROR;
    }
    r->need_update = info.discrete_states_need_update != 0;
    r->terminate = info.terminate != 0;
    r->values_changed = info.values_changed != 0;
    r->next_defined = info.next_event_time_defined != 0;
    r->next_time = info.next_event_time;
    glue_log(inst, ST_OK, LOG_CALLS, "%s at t = %g", fname, inst->time);
    return ST_OK;
}
#endif

Status glue_update_discrete(Instance *inst, EventResult *r, const char *fname)
{
    memset(r, 0, sizeof *r);
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_EVENT, fname);
#if MODEL_HAS_EVENTS
    return event_update(inst, r, fname);
#else
    return ST_OK;
#endif
}

Status glue_enter_continuous(Instance *inst)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_EVENT, "enterContinuousTimeMode");
    inst->mode = M_CONT;
    return ST_OK;
}

Status glue_completed_step(Instance *inst, bool *enter_event, bool *terminate)
{
    const char *message = "the model failed";
    ModelStatus ms;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_CONT, "completedIntegratorStep");
    *enter_event = false;
    *terminate = false;
    ms = glue_check_step(inst, &message);
    if (ms == MODEL_ERROR || ms == MODEL_FATAL) {
        glue_log(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR,
                 "completedIntegratorStep at t = %g: %s", inst->time, message);
        inst->mode = M_ERROR;
        return ms == MODEL_FATAL ? ST_FATAL : ST_ERROR;
    }
#if MODEL_HAS_EVENTS
    model_evaluate(&inst->mv);
    *enter_event = model_step_event(&inst->mv, inst->time) != 0;
#endif
    return ST_OK;
}
