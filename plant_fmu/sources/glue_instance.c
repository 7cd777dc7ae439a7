/*
 * The instance, for both FMI versions and both interfaces: its life cycle
 * (instantiate, initialise, terminate, reset, free), logging, the modes each
 * call is allowed in, and reading and setting variables through the access
 * table generated from the model's variable table.
 */
#define MODEL_GLUE /* the access table of model_variables.h: read here only */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "glue.h"

/* ------------------------------------------------------------------------ */
/* Logging and messages                                                     */

void glue_log(Instance *inst, Status status, int category, const char *fmt, ...)
{
    char buf[LOG_MESSAGE_MAX];
    const char *cat;
    va_list ap;
    if (!inst || !inst->logger) return;
    if (status < ST_DISCARD && !(inst->logging_on && (inst->log_mask & category))) return;
    cat = category == LOG_ERROR ? LOG_CATEGORY_NAMES[0]
        : category == LOG_DISCARD ? LOG_CATEGORY_NAMES[1] : LOG_CATEGORY_NAMES[2];
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    glue_emit_log(inst, status, cat, buf);
}

const char *glue_mode_name(int mode)
{
    switch (mode) {
    case M_INSTANTIATED: return "the instantiated state (before initialization mode)";
    case M_INIT: return "initialization mode";
    case M_STEP: return "step mode";
    case M_EVENT: return "event mode";
    case M_CONT: return "continuous-time mode";
    case M_STEP_FAILED: return "the step-failed state (after a discarded step)";
    case M_TERMINATED: return "the terminated state";
    case M_ERROR: return "the error state (call reset)";
    default: return "an unknown state";
    }
}

/* ------------------------------------------------------------------------ */
/* Life cycle                                                               */

void glue_refresh(Instance *inst)
{
    if (inst->mode == M_INIT) model_initialize(&inst->mv);
    model_evaluate(&inst->mv);
}

ModelStatus glue_check_step(const Instance *inst, const char **message)
{
#if MODEL_CHECKS_STEP
    return model_check_step(&inst->mv, inst->time, message);
#else
    (void)inst;
    (void)message;
    return MODEL_OK;
#endif
}

Instance *glue_instantiate(const char *name, const char *token, int interface, bool logging_on,
                           LoggerFn logger, LoggerEnv env)
{
    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    size_t len;
    if (!inst) return NULL;
    inst->magic = INSTANCE_MAGIC;
    inst->interface = interface;
    inst->logging_on = logging_on;
    inst->log_mask = LOG_ALL;
    inst->logger = logger;
    inst->env = env;
    if (!name || !*name) name = "?";
    len = strlen(name);
    inst->name = (char *)malloc(len + 1);
    if (!inst->name) {
        free(inst);
        return NULL;
    }
    memcpy(inst->name, name, len + 1);
    if (!token || strcmp(token, MODEL_TOKEN) != 0) {
        LOG_ERR(inst, "instantiate: token %s does not match this binary's %s "
                "(modelDescription.xml and binary are from different builds)",
                token ? token : "(null)", MODEL_TOKEN);
        free(inst->name);
        inst->magic = 0;
        free(inst);
        return NULL;
    }
    if ((MODEL_HAS_EVENTS && interface == IF_CS) || (MODEL_DISCRETE && interface == IF_ME)) {
        LOG_ERR(inst, MODEL_DISCRETE ? "instantiate: %s is a discrete-time unit and offers "
                "Co-Simulation only" : "instantiate: %s has events and offers Model Exchange only",
                MODEL_IDENTIFIER_STRING);
        free(inst->name);
        inst->magic = 0;
        free(inst);
        return NULL;
    }
    model_set_start_values(&inst->mv);
    model_evaluate(&inst->mv);
    inst->mode = M_INSTANTIATED;
    glue_log(inst, ST_OK, LOG_CALLS, "instantiated %s (%s)", MODEL_IDENTIFIER_STRING,
             interface == IF_CS ? "Co-Simulation" : "Model Exchange");
    return inst;
}

void glue_free(Instance *inst)
{
    if (!inst || inst->magic != INSTANCE_MAGIC) return;
    inst->magic = 0;
    free(inst->name);
    free(inst);
}

Status glue_set_debug_logging(Instance *inst, bool on, size_t n, const char *const cats[])
{
    int mask = 0;
    size_t i, j;
    CHECK_INSTANCE(inst);
    if (n > 0) CHECK_NOT_NULL(inst, cats, "setDebugLogging");
    for (i = 0; i < n; i++) {
        bool found = false;
        if (!cats[i]) {
            LOG_ERR(inst, "setDebugLogging: category %lu is a null pointer", (unsigned long)i);
            return ST_ERROR;
        }
        for (j = 0; j < sizeof LOG_CATEGORY_NAMES / sizeof *LOG_CATEGORY_NAMES; j++) {
            if (strcmp(cats[i], LOG_CATEGORY_NAMES[j]) == 0) {
                mask |= 1 << j;
                found = true;
            }
        }
        if (!found) {
            LOG_ERR(inst, "setDebugLogging: unknown log category \"%s\"", cats[i]);
            return ST_ERROR;
        }
    }
    inst->logging_on = on;
    inst->log_mask = n == 0 ? LOG_ALL : mask;
    return ST_OK;
}

Status glue_enter_initialization(Instance *inst, double start_time, bool stop_defined,
                                 double stop_time, const char *fname)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_INSTANTIATED, fname);
    if (!isfinite(start_time)) {
        LOG_ERR(inst, "%s: start time %g is not finite", fname, start_time);
        return ST_ERROR;
    }
    if (stop_defined && !(stop_time >= start_time)) {
        LOG_ERR(inst, "%s: stop time %g is before start time %g", fname, stop_time, start_time);
        return ST_ERROR;
    }
    inst->time = start_time;
    inst->mode = M_INIT;
    glue_refresh(inst);
    glue_log(inst, ST_OK, LOG_CALLS, "%s at t = %g", fname, start_time);
    return ST_OK;
}

Status glue_exit_initialization(Instance *inst)
{
    const char *message = "the model refused its initial point";
    double s[MODEL_STATE_ARRAY_SIZE];
    ModelStatus ms;
    int i;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_INIT, "exitInitializationMode");
    model_initialize(&inst->mv);
    model_evaluate(&inst->mv);
    model_get_states(&inst->mv, s);
    for (i = 0; i < MODEL_N_STATES; i++) {
        if (!isfinite(s[i])) {
            LOG_ERR(inst, "exitInitializationMode: initial state %d is not finite", i);
            inst->mode = M_ERROR;
            return ST_ERROR;
        }
    }
#if MODEL_CHECKS_INITIALIZATION
    ms = model_check_initialization(&inst->mv, &message);
#else
    ms = MODEL_OK;
#endif
    if (ms != MODEL_OK) {
        glue_log(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR,
                 "exitInitializationMode: %s", message);
        inst->mode = M_ERROR;
        return ms == MODEL_FATAL ? ST_FATAL : ST_ERROR;
    }
    inst->mode = inst->interface == IF_CS ? M_STEP : M_EVENT;
    glue_log(inst, ST_OK, LOG_CALLS, "initialization done at t = %g", inst->time);
    return ST_OK;
}

Status glue_terminate(Instance *inst)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_INIT | M_RUNNING | M_STEP_FAILED, "terminate");
    inst->mode = M_TERMINATED;
    glue_log(inst, ST_OK, LOG_CALLS, "terminated at t = %g", inst->time);
    return ST_OK;
}

Status glue_reset(Instance *inst)
{
    CHECK_INSTANCE(inst);
    inst->time = 0.0;
    memset(&inst->mv, 0, sizeof inst->mv);
    model_set_start_values(&inst->mv);
    model_evaluate(&inst->mv);
    inst->mode = M_INSTANTIATED;
    glue_log(inst, ST_OK, LOG_CALLS, "reset");
    return ST_OK;
}

/* ------------------------------------------------------------------------ */
/* Variable access                                                          */

static const ModelVariableInfo *lookup(unsigned vr)
{
    int row;
    if (vr > MODEL_MAX_VR) return NULL;
    row = MODEL_VR_INDEX[vr];
    return row < 0 ? NULL : &MODEL_VARIABLE_INFO[row];
}

static void *field_of(Instance *inst, const ModelVariableInfo *info)
{
    return (char *)&inst->mv + info->offset;
}

Status glue_check_access(Instance *inst, const unsigned vr[], size_t nvr, const void *values,
                         size_t nvalues, int kind, const char *fname)
{
    size_t i;
    if (nvr == 0) return ST_OK;
    CHECK_NOT_NULL(inst, vr, fname);
    CHECK_NOT_NULL(inst, values, fname);
    CHECK_COUNT(inst, nvalues, nvr, "the number of values", fname);
    for (i = 0; i < nvr; i++) {
        const ModelVariableInfo *info = lookup(vr[i]);
        if (!info) {
            LOG_ERR(inst, "%s: unknown value reference %u", fname, vr[i]);
            return ST_ERROR;
        }
        if (info->kind != kind) {
            LOG_ERR(inst, "%s: variable %s (value reference %u) is of type %s, not %s", fname,
                    info->name, vr[i], glue_type_name(info->kind), glue_type_name(kind));
            return ST_ERROR;
        }
    }
    return ST_OK;
}

Status glue_get(Instance *inst, const unsigned vr[], size_t nvr, void *values, size_t nvalues,
                int kind, const char *fname)
{
    size_t i;
    Status st;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_READABLE, fname);
    st = glue_check_access(inst, vr, nvr, values, nvalues, kind, fname);
    if (st != ST_OK || nvr == 0) return st;
    glue_refresh(inst);
#if MODEL_DISCRETE
    if (inst->mode != M_ERROR && inst->mode != M_TERMINATED) {
        const char *message = "the model failed";
        ModelStatus ms = model_output_status(&inst->mv, &message);
        if (ms != MODEL_OK) {
            glue_log(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR, "%s at t = %g: %s",
                     fname, inst->time, message);
            inst->mode = M_ERROR;
            return ms == MODEL_FATAL ? ST_FATAL : ST_ERROR;
        }
    }
#endif
    for (i = 0; i < nvr; i++) {
        const ModelVariableInfo *info = lookup(vr[i]);
        if (kind == VAR_REAL) {
            ((double *)values)[i] = info->causality == CAUS_INDEPENDENT
                ? inst->time : *(double *)field_of(inst, info);
        } else {
            ((int *)values)[i] = *(int *)field_of(inst, info);
        }
    }
    return ST_OK;
}

/* May variable `info` be set in the instance's current mode? NULL if so,
 * else why not. */
static const char *why_not_settable(const Instance *inst, const ModelVariableInfo *info)
{
    int allowed;
    switch (info->causality) {
    case CAUS_INDEPENDENT: return "it is the independent variable";
    case CAUS_OUTPUT: return "it is an output";
    case CAUS_LOCAL: return "it is a calculated local variable";
    case CAUS_INPUT: allowed = M_INSTANTIATED | M_INIT | M_RUNNING; break;
    default:
        allowed = info->variability == VARY_FIXED
            ? M_INSTANTIATED | M_INIT : M_INSTANTIATED | M_INIT | M_STEP | M_EVENT;
        if (!(inst->mode & allowed)) {
            return info->variability == VARY_FIXED
                ? "it is a fixed parameter and initialization is over"
                : "a tunable parameter can only be set before initialization, in step mode or in event mode";
        }
        return NULL;
    }
    return (inst->mode & allowed) ? NULL : "inputs cannot be set in this state";
}

Status glue_set(Instance *inst, const unsigned vr[], size_t nvr, const void *values, size_t nvalues,
                int kind, const char *fname)
{
    size_t i;
    Status st;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_INSTANTIATED | M_INIT | M_RUNNING, fname);
    st = glue_check_access(inst, vr, nvr, values, nvalues, kind, fname);
    if (st != ST_OK || nvr == 0) return st;
    for (i = 0; i < nvr; i++) {
        const ModelVariableInfo *info = lookup(vr[i]);
        const char *why = why_not_settable(inst, info);
        if (why) {
            LOG_ERR(inst, "%s: cannot set %s in %s: %s", fname, info->name,
                    glue_mode_name(inst->mode), why);
            return ST_ERROR;
        }
        if (kind == VAR_REAL) {
            double x = ((const double *)values)[i];
            if (!isfinite(x)) {
                LOG_ERR(inst, "%s: value %g for %s is not finite; nothing was set", fname, x, info->name);
                return ST_ERROR;
            }
            if (x < info->min || x > info->max) {
                LOG_ERR(inst, "%s: value %g for %s is outside [%g, %g]; nothing was set", fname, x,
                        info->name, info->min, info->max);
                return ST_ERROR;
            }
        } else if (kind == VAR_INTEGER) {
            int x = ((const int *)values)[i];
            if ((double)x < info->min || (double)x > info->max) {
                LOG_ERR(inst, "%s: value %d for %s is outside [%g, %g]; nothing was set", fname, x,
                        info->name, info->min, info->max);
                return ST_ERROR;
            }
        }
    }
    for (i = 0; i < nvr; i++) {
        const ModelVariableInfo *info = lookup(vr[i]);
        if (kind == VAR_REAL) *(double *)field_of(inst, info) = ((const double *)values)[i];
        else if (kind == VAR_INTEGER) *(int *)field_of(inst, info) = ((const int *)values)[i];
        else *(int *)field_of(inst, info) = ((const int *)values)[i] ? 1 : 0;
    }
    return ST_OK;
}

Status glue_no_such_type(Instance *inst, const unsigned vr[], size_t nvr, const char *type,
                         const char *fname)
{
    const ModelVariableInfo *info;
    CHECK_INSTANCE(inst);
    if (nvr == 0) return ST_OK;
    CHECK_NOT_NULL(inst, vr, fname);
    info = lookup(vr[0]);
    if (info) LOG_ERR(inst, "%s: variable %s is of type %s, not %s", fname, info->name,
                      glue_type_name(info->kind), type);
    else LOG_ERR(inst, "%s: unknown value reference %u", fname, vr[0]);
    return ST_ERROR;
}

Status glue_unsupported(Instance *inst, const char *fname)
{
    CHECK_INSTANCE(inst);
    LOG_ERR(inst, "%s: not supported by this FMU", fname);
    return ST_ERROR;
}
