/*
 * FMI glue shared by every model in plant_fmu: one source for FMI 2.0 and
 * FMI 3.0 (FMI_VERSION, set in the generated model_variables.h), Model
 * Exchange and Co-Simulation; for discrete-time models (MODEL_DISCRETE)
 * Co-Simulation only, each doStep one model_do_step instead of RK4 steps.
 *
 * Layout:
 *   1. the instance, its modes, logging and argument checks;
 *   2. version-independent operations (core_*): variable access, the
 *      state machine, RK4 Co-Simulation steps, FMU state snapshots;
 *   3. thin FMI 2.0 or FMI 3.0 entry points that translate types and call 2.
 *
 * Every entry point checks its arguments and the calling sequence first and
 * returns an Error status with a message through the logger callback instead
 * of touching the instance. A rejected call changes nothing, so the instance
 * stays usable. Only a failure of the model itself (a refused initial point,
 * a diverged integration, a fault injected by a test model) puts the
 * instance into the error state, from which Reset recovers it.
 *
 * Error messages are always passed to the logger; other messages only when
 * debug logging is on for their category.
 */
#define MODEL_GLUE

#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef enum { VAR_REAL, VAR_INTEGER, VAR_BOOLEAN } VarKind;
typedef enum { CAUS_PARAMETER, CAUS_INPUT, CAUS_OUTPUT, CAUS_LOCAL, CAUS_INDEPENDENT } Causality;
typedef enum { VARY_FIXED, VARY_TUNABLE, VARY_DISCRETE, VARY_CONTINUOUS } Variability;

typedef struct {
    unsigned vr;
    int kind;
    int causality;
    int variability;
    int is_state;
    size_t offset;
    double min, max;
    const char *name;
} ModelVariableInfo;

#include "model.h"

#if FMI_VERSION == 2
#include "fmi2Functions.h"
#elif FMI_VERSION == 3
#include "fmi3Functions.h"
#else
#error "FMI_VERSION must be 2 or 3"
#endif

/* ------------------------------------------------------------------------ */
/* 1. Instance, modes, logging, checks                                      */

typedef enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4 } Status;

typedef enum { IF_ME = 0, IF_CS = 1 } Interface;

/* Modes of the FMI state machine, as bits so a call can name the set of
 * modes it is allowed in. */
enum {
    M_INSTANTIATED = 1 << 0,
    M_INIT = 1 << 1,
    M_STEP = 1 << 2,        /* CS: step mode (FMI 2: stepComplete) */
    M_EVENT = 1 << 3,       /* ME: event mode */
    M_CONT = 1 << 4,        /* ME: continuous-time mode */
    M_STEP_FAILED = 1 << 5, /* FMI 2 CS: after a discarded step */
    M_TERMINATED = 1 << 6,
    M_ERROR = 1 << 7
};
#define M_ANY 0xff
#define M_RUNNING (M_STEP | M_EVENT | M_CONT)
#define M_READABLE (M_INIT | M_RUNNING | M_STEP_FAILED | M_TERMINATED | M_ERROR)

enum { LOG_ERROR = 1 << 0, LOG_DISCARD = 1 << 1, LOG_CALLS = 1 << 2, LOG_ALL = 0x7 };
static const char *const LOG_CATEGORY_NAMES[] = {"logStatusError", "logStatusDiscard", "logCalls"};

#define INSTANCE_MAGIC 0x46505431u /* "FPT1" */
#define SNAPSHOT_MAGIC 0x46505453u /* "FPTS" */
#define SERIAL_VERSION 1u
#define TOKEN_LEN 64
/* A step that needs more RK4 sub-steps than this is refused (it would hang). */
#define MAX_SUBSTEPS_PER_STEP 100000000L

#if FMI_VERSION == 2
typedef fmi2CallbackLogger LoggerFn;
typedef fmi2ComponentEnvironment LoggerEnv;
#else
typedef fmi3LogMessageCallback LoggerFn;
typedef fmi3InstanceEnvironment LoggerEnv;
#endif

typedef struct {
    uint32_t magic;
    int interface;
    int mode;
    double time;
    ModelVariables mv;
    char *name;
    bool logging_on;
    int log_mask;
    LoggerFn logger;
    LoggerEnv env;
} Instance;

/* What an FMU state holds: everything that evolves, nothing of the host. */
typedef struct {
    uint32_t magic;
    int interface;
    int mode;
    double time;
    ModelVariables mv;
} Snapshot;

/* Serialised layout: header then the snapshot's fields, native byte order. */
typedef struct {
    uint32_t magic;
    uint32_t version;
    uint32_t payload_size;
    int32_t interface;
    int32_t mode;
    char token[TOKEN_LEN];
} SerialHeader;
#define SERIAL_SIZE (sizeof(SerialHeader) + sizeof(double) + sizeof(ModelVariables))

static void log_message(Instance *inst, Status status, int category, const char *fmt, ...)
{
    char buf[512];
    const char *cat;
    va_list ap;
    if (!inst || !inst->logger) return;
    if (status < ST_DISCARD && !(inst->logging_on && (inst->log_mask & category))) return;
    cat = category == LOG_ERROR ? LOG_CATEGORY_NAMES[0]
        : category == LOG_DISCARD ? LOG_CATEGORY_NAMES[1] : LOG_CATEGORY_NAMES[2];
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
#if FMI_VERSION == 2
    {
        /* The message goes in as the format string with '%' doubled, so a
         * logger that formats it (FMPy's proxy) and one that does not (a
         * plain ctypes callback) both see the text as written. */
        char esc[2 * sizeof buf];
        size_t i, j = 0;
        for (i = 0; buf[i] && j + 2 < sizeof esc; i++) {
            if (buf[i] == '%') esc[j++] = '%';
            esc[j++] = buf[i];
        }
        esc[j] = '\0';
        inst->logger(inst->env, inst->name, (fmi2Status)status, cat, esc);
    }
#else
    inst->logger(inst->env, (fmi3Status)status, cat, buf);
#endif
}

/* What the check macros return: ST_ERROR in the core, fmiXError in the
 * entry points (redefined before section 3). */
#define ERROR_STATUS ST_ERROR

#define LOG_ERR(inst, ...) log_message((inst), ST_ERROR, LOG_ERROR, __VA_ARGS__)

/* The instance pointer is the one thing that cannot be reported: without it
 * there is no logger. A freed or foreign pointer is caught by the magic. */
#define CHECK_INSTANCE(inst)                                                   \
    do {                                                                       \
        if (!(inst) || (inst)->magic != INSTANCE_MAGIC) return ERROR_STATUS;   \
    } while (0)

#define CHECK_MODE(inst, allowed, fname)                                       \
    do {                                                                       \
        if (!((inst)->mode & (allowed))) {                                     \
            LOG_ERR((inst), "%s: not allowed in %s", (fname),                  \
                    mode_name((inst)->mode));                                  \
            return ERROR_STATUS;                                               \
        }                                                                      \
    } while (0)

#define CHECK_NOT_NULL(inst, ptr, fname)                                       \
    do {                                                                       \
        if (!(ptr)) {                                                          \
            LOG_ERR((inst), "%s: argument %s is a null pointer", (fname), #ptr); \
            return ERROR_STATUS;                                               \
        }                                                                      \
    } while (0)

#define CHECK_COUNT(inst, got, expected, what, fname)                          \
    do {                                                                       \
        if ((size_t)(got) != (size_t)(expected)) {                             \
            LOG_ERR((inst), "%s: %s is %lu, expected %lu", (fname), (what),    \
                    (unsigned long)(got), (unsigned long)(expected));          \
            return ERROR_STATUS;                                               \
        }                                                                      \
    } while (0)

static const char *mode_name(int mode)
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

static const char *kind_name(int kind)
{
#if FMI_VERSION == 2
    return kind == VAR_REAL ? "Real" : kind == VAR_INTEGER ? "Integer" : "Boolean";
#else
    return kind == VAR_REAL ? "Float64" : kind == VAR_INTEGER ? "Int32" : "Boolean";
#endif
}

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

/* Bring dependent values (outputs, derivatives) up to date before a read. */
static void refresh(Instance *inst)
{
    if (inst->mode == M_INIT) model_initialize(&inst->mv);
    model_evaluate(&inst->mv);
}

/* ------------------------------------------------------------------------ */
/* 2. Version-independent operations                                        */

static Instance *core_instantiate(const char *name, const char *token, int interface,
                                  bool logging_on, LoggerFn logger, LoggerEnv env)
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
    log_message(inst, ST_OK, LOG_CALLS, "instantiated %s (%s)", MODEL_IDENTIFIER_STRING,
                interface == IF_CS ? "Co-Simulation" : "Model Exchange");
    return inst;
}

static void core_free(Instance *inst)
{
    if (!inst || inst->magic != INSTANCE_MAGIC) return;
    inst->magic = 0;
    free(inst->name);
    free(inst);
}

static Status core_set_debug_logging(Instance *inst, bool on, size_t n, const char *const cats[])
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

static Status core_enter_initialization(Instance *inst, double start_time, bool stop_defined,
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
    refresh(inst);
    log_message(inst, ST_OK, LOG_CALLS, "%s at t = %g", fname, start_time);
    return ST_OK;
}

/* The model's step check, or MODEL_OK for a model that has none. */
static ModelStatus check_step(const Instance *inst, const char **message)
{
#if MODEL_CHECKS_STEP
    return model_check_step(&inst->mv, inst->time, message);
#else
    (void)inst;
    (void)message;
    return MODEL_OK;
#endif
}

static Status core_exit_initialization(Instance *inst)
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
        log_message(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR,
                    "exitInitializationMode: %s", message);
        inst->mode = M_ERROR;
        return ms == MODEL_FATAL ? ST_FATAL : ST_ERROR;
    }
    inst->mode = inst->interface == IF_CS ? M_STEP : M_EVENT;
    log_message(inst, ST_OK, LOG_CALLS, "initialization done at t = %g", inst->time);
    return ST_OK;
}

static Status core_terminate(Instance *inst)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_INIT | M_RUNNING | M_STEP_FAILED, "terminate");
    inst->mode = M_TERMINATED;
    log_message(inst, ST_OK, LOG_CALLS, "terminated at t = %g", inst->time);
    return ST_OK;
}

static Status core_reset(Instance *inst)
{
    CHECK_INSTANCE(inst);
    inst->time = 0.0;
    memset(&inst->mv, 0, sizeof inst->mv);
    model_set_start_values(&inst->mv);
    model_evaluate(&inst->mv);
    inst->mode = M_INSTANTIATED;
    log_message(inst, ST_OK, LOG_CALLS, "reset");
    return ST_OK;
}

/* Common checks of a get/set call; on success every vr is known. */
static Status check_access(Instance *inst, const unsigned vr[], size_t nvr, const void *values,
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
                    info->name, vr[i], kind_name(info->kind), kind_name(kind));
            return ST_ERROR;
        }
    }
    return ST_OK;
}

static Status core_get(Instance *inst, const unsigned vr[], size_t nvr, void *values,
                       size_t nvalues, int kind, const char *fname)
{
    size_t i;
    Status st;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_READABLE, fname);
    st = check_access(inst, vr, nvr, values, nvalues, kind, fname);
    if (st != ST_OK || nvr == 0) return st;
    refresh(inst);
#if MODEL_DISCRETE
    if (inst->mode != M_ERROR && inst->mode != M_TERMINATED) {
        const char *message = "the model failed";
        ModelStatus ms = model_output_status(&inst->mv, &message);
        if (ms != MODEL_OK) {
            log_message(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR, "%s at t = %g: %s",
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

/* May variable `info` be set in the instance's current mode? */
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

/* values: double[] for Real, int[] (0/1 for Boolean) otherwise. All values
 * are checked before any is applied, so a rejected call changes nothing. */
static Status core_set(Instance *inst, const unsigned vr[], size_t nvr, const void *values,
                       size_t nvalues, int kind, const char *fname)
{
    size_t i;
    Status st;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_INSTANTIATED | M_INIT | M_RUNNING, fname);
    st = check_access(inst, vr, nvr, values, nvalues, kind, fname);
    if (st != ST_OK || nvr == 0) return st;
    for (i = 0; i < nvr; i++) {
        const ModelVariableInfo *info = lookup(vr[i]);
        const char *why = why_not_settable(inst, info);
        if (why) {
            LOG_ERR(inst, "%s: cannot set %s in %s: %s", fname, info->name, mode_name(inst->mode), why);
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

/* Calls with a type this model has no variables of: only an empty call is fine. */
static Status core_no_such_type(Instance *inst, const unsigned vr[], size_t nvr, const char *type,
                                const char *fname)
{
    const ModelVariableInfo *info;
    CHECK_INSTANCE(inst);
    if (nvr == 0) return ST_OK;
    CHECK_NOT_NULL(inst, vr, fname);
    info = lookup(vr[0]);
    if (info) LOG_ERR(inst, "%s: variable %s is of type %s, not %s", fname, info->name,
                      kind_name(info->kind), type);
    else LOG_ERR(inst, "%s: unknown value reference %u", fname, vr[0]);
    return ST_ERROR;
}

static Status core_unsupported(Instance *inst, const char *fname)
{
    CHECK_INSTANCE(inst);
    LOG_ERR(inst, "%s: not supported by this FMU", fname);
    return ST_ERROR;
}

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

/* One Co-Simulation step. On Discard the time is not advanced. */
static Status core_do_step(Instance *inst, double t, double h)
{
    const char *message = "the model refused the step";
    ModelStatus ms;
    double tol;
#if !MODEL_DISCRETE
    double n_real;
    long n;
#endif
    ModelVariables saved;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_STEP, "doStep");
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
    ms = check_step(inst, &message);
    if (ms == MODEL_DISCARD) {
        log_message(inst, ST_DISCARD, LOG_DISCARD, "doStep at t = %g: %s", inst->time, message);
#if FMI_VERSION == 2
        inst->mode = M_STEP_FAILED;
#endif
        return ST_DISCARD;
    }
    if (ms != MODEL_OK) {
        log_message(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR,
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
        Status st = ms == MODEL_FATAL ? ST_FATAL : ms == MODEL_DISCARD ? ST_DISCARD : ST_ERROR;
        log_message(inst, st, st == ST_DISCARD ? LOG_DISCARD : LOG_ERROR, "doStep at t = %g: %s",
                    inst->time, message);
        memcpy(&inst->mv, &saved, sizeof saved);
#if FMI_VERSION == 2
        inst->mode = st == ST_DISCARD ? M_STEP_FAILED : M_ERROR;
#else
        if (st != ST_DISCARD) inst->mode = M_ERROR;
#endif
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

/* Model Exchange */

static Status core_set_time(Instance *inst, double t)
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

static Status core_set_states(Instance *inst, const double x[], size_t nx)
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

/* which: 0 states, 1 derivatives, 2 nominals */
static Status core_get_state_vector(Instance *inst, double out[], size_t nx, int which, const char *fname)
{
    size_t i;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, which == 2 ? M_ANY : M_READABLE, fname);
    CHECK_COUNT(inst, nx, MODEL_N_STATES, "the number of states", fname);
    if (nx == 0) return ST_OK;
    CHECK_NOT_NULL(inst, out, fname);
    if (which == 2) {
        for (i = 0; i < nx; i++) out[i] = 1.0;
        return ST_OK;
    }
    refresh(inst);
    if (which == 0) model_get_states(&inst->mv, out);
    else model_get_derivatives(&inst->mv, out);
    return ST_OK;
}

static Status core_event_indicators(Instance *inst, double z[], size_t nz)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_READABLE, "getEventIndicators");
    CHECK_COUNT(inst, nz, MODEL_N_EVENT_INDICATORS, "the number of event indicators",
                "getEventIndicators");
    if (nz == 0) return ST_OK;
    CHECK_NOT_NULL(inst, z, "getEventIndicators");
    refresh(inst);
    model_get_event_indicators(&inst->mv, z);
    return ST_OK;
}

static Status core_enter_event_mode(Instance *inst)
{
    CHECK_INSTANCE(inst);
    if (inst->interface != IF_ME) return core_unsupported(inst, "enterEventMode (Co-Simulation without event mode)");
    CHECK_MODE(inst, M_EVENT | M_CONT, "enterEventMode");
    inst->mode = M_EVENT;
    return ST_OK;
}

/* What one event update reports to the importer. */
typedef struct {
    bool need_update, terminate, values_changed, next_defined;
    double next_time;
} EventResult;

static Status core_update_discrete(Instance *inst, EventResult *r, const char *fname)
{
    memset(r, 0, sizeof *r);
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_EVENT, fname);
#if MODEL_HAS_EVENTS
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
            log_message(inst, st, st == ST_DISCARD ? LOG_DISCARD : LOG_ERROR,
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
        log_message(inst, ST_OK, LOG_CALLS, "%s at t = %g", fname, inst->time);
    }
#endif
    return ST_OK;
}

static Status core_enter_continuous(Instance *inst)
{
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_EVENT, "enterContinuousTimeMode");
    inst->mode = M_CONT;
    return ST_OK;
}

static Status core_completed_step(Instance *inst, bool *enter_event, bool *terminate)
{
    const char *message = "the model failed";
    ModelStatus ms;
    CHECK_INSTANCE(inst);
    CHECK_MODE(inst, M_CONT, "completedIntegratorStep");
    *enter_event = false;
    *terminate = false;
    ms = check_step(inst, &message);
    if (ms == MODEL_ERROR || ms == MODEL_FATAL) {
        log_message(inst, ms == MODEL_FATAL ? ST_FATAL : ST_ERROR, LOG_ERROR,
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

/* FMU state */

static Snapshot *as_snapshot(Instance *inst, void *ptr, const char *fname)
{
    Snapshot *snap = (Snapshot *)ptr;
    if (!snap) {
        LOG_ERR(inst, "%s: the FMU state is a null pointer", fname);
        return NULL;
    }
    if (snap->magic != SNAPSHOT_MAGIC) {
        LOG_ERR(inst, "%s: the FMU state was not made by this FMU or was freed", fname);
        return NULL;
    }
    return snap;
}

static Status core_get_state(Instance *inst, void **state)
{
    Snapshot *snap;
    CHECK_INSTANCE(inst);
    CHECK_NOT_NULL(inst, state, "getFMUState");
    if (*state) {
        snap = as_snapshot(inst, *state, "getFMUState");
        if (!snap) return ST_ERROR;
    } else {
        snap = (Snapshot *)calloc(1, sizeof(Snapshot));
        if (!snap) {
            LOG_ERR(inst, "getFMUState: out of memory");
            return ST_ERROR;
        }
    }
    snap->magic = SNAPSHOT_MAGIC;
    snap->interface = inst->interface;
    snap->mode = inst->mode;
    snap->time = inst->time;
    memcpy(&snap->mv, &inst->mv, sizeof snap->mv);
    *state = snap;
    return ST_OK;
}

static Status core_set_state(Instance *inst, void *state)
{
    Snapshot *snap;
    CHECK_INSTANCE(inst);
    snap = as_snapshot(inst, state, "setFMUState");
    if (!snap) return ST_ERROR;
    if (snap->interface != inst->interface) {
        LOG_ERR(inst, "setFMUState: the FMU state belongs to a %s instance",
                snap->interface == IF_CS ? "Co-Simulation" : "Model Exchange");
        return ST_ERROR;
    }
    inst->mode = snap->mode;
    inst->time = snap->time;
    memcpy(&inst->mv, &snap->mv, sizeof inst->mv);
    return ST_OK;
}

static Status core_free_state(Instance *inst, void **state)
{
    Snapshot *snap;
    CHECK_INSTANCE(inst);
    CHECK_NOT_NULL(inst, state, "freeFMUState");
    if (!*state) return ST_OK;
    snap = as_snapshot(inst, *state, "freeFMUState");
    if (!snap) return ST_ERROR;
    snap->magic = 0;
    free(snap);
    *state = NULL;
    return ST_OK;
}

static Status core_serialized_size(Instance *inst, void *state, size_t *size)
{
    CHECK_INSTANCE(inst);
    if (!as_snapshot(inst, state, "serializedFMUStateSize")) return ST_ERROR;
    CHECK_NOT_NULL(inst, size, "serializedFMUStateSize");
    *size = SERIAL_SIZE;
    return ST_OK;
}

static Status core_serialize(Instance *inst, void *state, unsigned char *buf, size_t size)
{
    Snapshot *snap;
    SerialHeader hdr;
    CHECK_INSTANCE(inst);
    snap = as_snapshot(inst, state, "serializeFMUState");
    if (!snap) return ST_ERROR;
    CHECK_NOT_NULL(inst, buf, "serializeFMUState");
    if (size < SERIAL_SIZE) {
        LOG_ERR(inst, "serializeFMUState: buffer of %lu bytes is smaller than the %lu needed",
                (unsigned long)size, (unsigned long)SERIAL_SIZE);
        return ST_ERROR;
    }
    memset(&hdr, 0, sizeof hdr);
    hdr.magic = SNAPSHOT_MAGIC;
    hdr.version = SERIAL_VERSION;
    hdr.payload_size = (uint32_t)(sizeof(double) + sizeof(ModelVariables));
    hdr.interface = snap->interface;
    hdr.mode = snap->mode;
    strncpy(hdr.token, MODEL_TOKEN, TOKEN_LEN - 1);
    memcpy(buf, &hdr, sizeof hdr);
    memcpy(buf + sizeof hdr, &snap->time, sizeof(double));
    memcpy(buf + sizeof hdr + sizeof(double), &snap->mv, sizeof(ModelVariables));
    return ST_OK;
}

static Status core_deserialize(Instance *inst, const unsigned char *buf, size_t size, void **state)
{
    SerialHeader hdr;
    Snapshot *snap;
    int mode_ok;
    CHECK_INSTANCE(inst);
    CHECK_NOT_NULL(inst, buf, "deserializeFMUState");
    CHECK_NOT_NULL(inst, state, "deserializeFMUState");
    if (size != SERIAL_SIZE) {
        LOG_ERR(inst, "deserializeFMUState: %lu bytes given, a serialised state of this FMU has %lu",
                (unsigned long)size, (unsigned long)SERIAL_SIZE);
        return ST_ERROR;
    }
    memcpy(&hdr, buf, sizeof hdr);
    hdr.token[TOKEN_LEN - 1] = '\0';
    mode_ok = hdr.mode > 0 && hdr.mode <= M_ERROR && (hdr.mode & (hdr.mode - 1)) == 0;
    if (hdr.magic != SNAPSHOT_MAGIC || hdr.version != SERIAL_VERSION
        || hdr.payload_size != sizeof(double) + sizeof(ModelVariables) || !mode_ok
        || (hdr.interface != IF_ME && hdr.interface != IF_CS)) {
        LOG_ERR(inst, "deserializeFMUState: the bytes are not a serialised state of this FMU");
        return ST_ERROR;
    }
    if (strcmp(hdr.token, MODEL_TOKEN) != 0) {
        LOG_ERR(inst, "deserializeFMUState: the state was serialised by another FMU (token %s)", hdr.token);
        return ST_ERROR;
    }
    if (*state) {
        snap = as_snapshot(inst, *state, "deserializeFMUState");
        if (!snap) return ST_ERROR;
    } else {
        snap = (Snapshot *)calloc(1, sizeof(Snapshot));
        if (!snap) {
            LOG_ERR(inst, "deserializeFMUState: out of memory");
            return ST_ERROR;
        }
    }
    snap->magic = SNAPSHOT_MAGIC;
    snap->interface = hdr.interface;
    snap->mode = hdr.mode;
    memcpy(&snap->time, buf + sizeof hdr, sizeof(double));
    memcpy(&snap->mv, buf + sizeof hdr + sizeof(double), sizeof(ModelVariables));
    *state = snap;
    return ST_OK;
}

/* ------------------------------------------------------------------------ */
/* 3. FMI entry points                                                      */

#undef ERROR_STATUS

#if FMI_VERSION == 2

#define ERROR_STATUS fmi2Error
#define INST ((Instance *)c)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    return (fmi2Status)core_set_debug_logging(INST, loggingOn != fmi2False, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Instance *inst;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName ? instanceName : "?",
                              fmi2Error, LOG_CATEGORY_NAMES[0],
                              "fmi2Instantiate: fmuType must be fmi2ModelExchange or fmi2CoSimulation");
        return NULL;
    }
    inst = core_instantiate(instanceName, fmuGUID, fmuType == fmi2CoSimulation ? IF_CS : IF_ME,
                            loggingOn != fmi2False, functions->logger,
                            functions->componentEnvironment);
    return (fmi2Component)inst;
}

void fmi2FreeInstance(fmi2Component c) { core_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    CHECK_INSTANCE(INST);
    CHECK_MODE(INST, M_INSTANTIATED, "fmi2SetupExperiment");
    if (!isfinite(startTime)) {
        LOG_ERR(INST, "fmi2SetupExperiment: start time %g is not finite", startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        LOG_ERR(INST, "fmi2SetupExperiment: stop time %g is before start time %g", stopTime, startTime);
        return fmi2Error;
    }
    INST->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK_INSTANCE(INST);
    return (fmi2Status)core_enter_initialization(INST, INST->time, false, 0.0,
                                                 "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return (fmi2Status)core_exit_initialization(INST); }
fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)core_terminate(INST); }
fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)core_reset(INST); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return (fmi2Status)core_get(INST, vr, nvr, value, nvr, VAR_REAL, "fmi2GetReal");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return (fmi2Status)core_get(INST, vr, nvr, value, nvr, VAR_INTEGER, "fmi2GetInteger");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return (fmi2Status)core_get(INST, vr, nvr, value, nvr, VAR_BOOLEAN, "fmi2GetBoolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)value;
    return (fmi2Status)core_no_such_type(INST, vr, nvr, "String", "fmi2GetString");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return (fmi2Status)core_set(INST, vr, nvr, value, nvr, VAR_REAL, "fmi2SetReal");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    return (fmi2Status)core_set(INST, vr, nvr, value, nvr, VAR_INTEGER, "fmi2SetInteger");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    return (fmi2Status)core_set(INST, vr, nvr, value, nvr, VAR_BOOLEAN, "fmi2SetBoolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)value;
    return (fmi2Status)core_no_such_type(INST, vr, nvr, "String", "fmi2SetString");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return (fmi2Status)core_get_state(INST, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    return (fmi2Status)core_set_state(INST, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return (fmi2Status)core_free_state(INST, FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    return (fmi2Status)core_serialized_size(INST, FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    return (fmi2Status)core_serialize(INST, FMUstate, (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    return (fmi2Status)core_deserialize(INST, (const unsigned char *)serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return (fmi2Status)core_unsupported(INST, "fmi2GetDirectionalDerivative");
}

/* Model Exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return (fmi2Status)core_enter_event_mode(INST); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    EventResult r;
    Status st;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, eventInfo, "fmi2NewDiscreteStates");
    st = core_update_discrete(INST, &r, "fmi2NewDiscreteStates");
    if (st != ST_OK) return (fmi2Status)st;
    eventInfo->newDiscreteStatesNeeded = r.need_update ? fmi2True : fmi2False;
    eventInfo->terminateSimulation = r.terminate ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = r.values_changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = r.next_defined ? fmi2True : fmi2False;
    eventInfo->nextEventTime = r.next_defined ? r.next_time : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return (fmi2Status)core_enter_continuous(INST); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    bool ev = false, term = false;
    Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, enterEventMode, "fmi2CompletedIntegratorStep");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi2CompletedIntegratorStep");
    st = core_completed_step(INST, &ev, &term);
    *enterEventMode = ev ? fmi2True : fmi2False;
    *terminateSimulation = term ? fmi2True : fmi2False;
    return (fmi2Status)st;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { return (fmi2Status)core_set_time(INST, time); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    return (fmi2Status)core_set_states(INST, x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    return (fmi2Status)core_get_state_vector(INST, derivatives, nx, 1, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    return (fmi2Status)core_event_indicators(INST, eventIndicators, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    return (fmi2Status)core_get_state_vector(INST, x, nx, 0, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    return (fmi2Status)core_get_state_vector(INST, x_nominal, nx, 2, "fmi2GetNominalsOfContinuousStates");
}

/* Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    if (INST->interface != IF_CS) return (fmi2Status)core_unsupported(INST, "fmi2DoStep (Model Exchange instance)");
    return (fmi2Status)core_do_step(INST, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return (fmi2Status)core_unsupported(INST, "fmi2CancelStep (doStep never runs asynchronously)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, value, "fmi2GetRealStatus");
    if (s != fmi2LastSuccessfulTime) return (fmi2Status)core_unsupported(INST, "fmi2GetRealStatus for this status kind");
    *value = INST->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, value, "fmi2GetBooleanStatus");
    if (s != fmi2Terminated) return (fmi2Status)core_unsupported(INST, "fmi2GetBooleanStatus for this status kind");
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetStringStatus");
}

#else /* FMI_VERSION == 3 */

#define ERROR_STATUS fmi3Error
#define INST ((Instance *)instance)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return (fmi3Status)core_set_debug_logging(INST, loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    (void)visible;
    return (fmi3Instance)core_instantiate(instanceName, instantiationToken, IF_ME, loggingOn,
                                          logMessage, instanceEnvironment);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, LOG_CATEGORY_NAMES[0],
                       "fmi3InstantiateCoSimulation: this FMU has no event mode and no intermediate variables");
        return NULL;
    }
    return (fmi3Instance)core_instantiate(instanceName, instantiationToken, IF_CS, loggingOn,
                                          logMessage, instanceEnvironment);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, LOG_CATEGORY_NAMES[0],
                   "fmi3InstantiateScheduledExecution: Scheduled Execution is not supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { core_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    return (fmi3Status)core_enter_initialization(INST, startTime, stopTimeDefined, stopTime,
                                                 "fmi3EnterInitializationMode");
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) { return (fmi3Status)core_exit_initialization(INST); }
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return (fmi3Status)core_enter_event_mode(INST); }
fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)core_terminate(INST); }
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)core_reset(INST); }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    return (fmi3Status)core_get(INST, valueReferences, nValueReferences, values, nValues, VAR_REAL,
                                "fmi3GetFloat64");
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    return (fmi3Status)core_set(INST, valueReferences, nValueReferences, values, nValues, VAR_REAL,
                                "fmi3SetFloat64");
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    return (fmi3Status)core_get(INST, valueReferences, nValueReferences, values, nValues, VAR_INTEGER,
                                "fmi3GetInt32");
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    return (fmi3Status)core_set(INST, valueReferences, nValueReferences, values, nValues, VAR_INTEGER,
                                "fmi3SetInt32");
}

/* fmi3Boolean is bool: convert through an int buffer of bounded size. */
#define BOOL_CHUNK 64

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    int buf[BOOL_CHUNK];
    size_t done = 0;
    Status st;
    CHECK_INSTANCE(INST);
    st = check_access(INST, valueReferences, nValueReferences, values, nValues, VAR_BOOLEAN, "fmi3GetBoolean");
    if (st != ST_OK) return (fmi3Status)st;
    while (done < nValueReferences) {
        size_t i, n = nValueReferences - done < BOOL_CHUNK ? nValueReferences - done : BOOL_CHUNK;
        st = core_get(INST, valueReferences + done, n, buf, n, VAR_BOOLEAN, "fmi3GetBoolean");
        if (st != ST_OK) return (fmi3Status)st;
        for (i = 0; i < n; i++) values[done + i] = buf[i] != 0;
        done += n;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    int buf[BOOL_CHUNK];
    size_t i;
    CHECK_INSTANCE(INST);
    if (nValueReferences > BOOL_CHUNK) {
        LOG_ERR(INST, "fmi3SetBoolean: at most %d values per call", BOOL_CHUNK);
        return fmi3Error;
    }
    if (nValueReferences > 0) CHECK_NOT_NULL(INST, values, "fmi3SetBoolean");
    for (i = 0; i < nValueReferences && i < nValues; i++) buf[i] = values[i] ? 1 : 0;
    return (fmi3Status)core_set(INST, valueReferences, nValueReferences, buf, nValues, VAR_BOOLEAN,
                                "fmi3SetBoolean");
}

#define NO_SUCH_GETTER(NAME, CTYPE)                                                        \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             CTYPE values[], size_t nValues)                               \
    {                                                                                      \
        (void)values; (void)nValues;                                                       \
        return (fmi3Status)core_no_such_type(INST, vr, nvr, #NAME, "fmi3Get" #NAME);       \
    }
#define NO_SUCH_SETTER(NAME, CTYPE)                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const CTYPE values[], size_t nValues)                         \
    {                                                                                      \
        (void)values; (void)nValues;                                                       \
        return (fmi3Status)core_no_such_type(INST, vr, nvr, #NAME, "fmi3Set" #NAME);       \
    }

NO_SUCH_GETTER(Float32, fmi3Float32)
NO_SUCH_GETTER(Int8, fmi3Int8)
NO_SUCH_GETTER(UInt8, fmi3UInt8)
NO_SUCH_GETTER(Int16, fmi3Int16)
NO_SUCH_GETTER(UInt16, fmi3UInt16)
NO_SUCH_GETTER(UInt32, fmi3UInt32)
NO_SUCH_GETTER(Int64, fmi3Int64)
NO_SUCH_GETTER(UInt64, fmi3UInt64)
NO_SUCH_GETTER(String, fmi3String)
NO_SUCH_SETTER(Float32, fmi3Float32)
NO_SUCH_SETTER(Int8, fmi3Int8)
NO_SUCH_SETTER(UInt8, fmi3UInt8)
NO_SUCH_SETTER(Int16, fmi3Int16)
NO_SUCH_SETTER(UInt16, fmi3UInt16)
NO_SUCH_SETTER(UInt32, fmi3UInt32)
NO_SUCH_SETTER(Int64, fmi3Int64)
NO_SUCH_SETTER(UInt64, fmi3UInt64)
NO_SUCH_SETTER(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Binary", "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Binary", "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return (fmi3Status)core_unsupported(INST, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return (fmi3Status)core_unsupported(INST, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)core_get_state(INST, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return (fmi3Status)core_set_state(INST, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)core_free_state(INST, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return (fmi3Status)core_serialized_size(INST, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    return (fmi3Status)core_serialize(INST, FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    return (fmi3Status)core_deserialize(INST, serializedState, size, FMUState);
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return (fmi3Status)core_unsupported(INST, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                    const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                    size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return (fmi3Status)core_unsupported(INST, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported(INST, "fmi3EnterConfigurationMode (no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported(INST, "fmi3ExitConfigurationMode (no structural parameters)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)intervals; (void)qualifiers;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)counters; (void)resolutions; (void)qualifiers;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)shifts;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)intervals;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)shifts;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    return (fmi3Status)core_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported(INST, "fmi3EvaluateDiscreteStates (Scheduled Execution only)");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    EventResult r;
    Status st;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, discreteStatesNeedUpdate, "fmi3UpdateDiscreteStates");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi3UpdateDiscreteStates");
    CHECK_NOT_NULL(INST, nominalsOfContinuousStatesChanged, "fmi3UpdateDiscreteStates");
    CHECK_NOT_NULL(INST, valuesOfContinuousStatesChanged, "fmi3UpdateDiscreteStates");
    CHECK_NOT_NULL(INST, nextEventTimeDefined, "fmi3UpdateDiscreteStates");
    CHECK_NOT_NULL(INST, nextEventTime, "fmi3UpdateDiscreteStates");
    st = core_update_discrete(INST, &r, "fmi3UpdateDiscreteStates");
    if (st != ST_OK) return (fmi3Status)st;
    *discreteStatesNeedUpdate = r.need_update;
    *terminateSimulation = r.terminate;
    *nominalsOfContinuousStatesChanged = false;
    *valuesOfContinuousStatesChanged = r.values_changed;
    *nextEventTimeDefined = r.next_defined;
    *nextEventTime = r.next_defined ? r.next_time : 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { return (fmi3Status)core_enter_continuous(INST); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, enterEventMode, "fmi3CompletedIntegratorStep");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi3CompletedIntegratorStep");
    return (fmi3Status)core_completed_step(INST, enterEventMode, terminateSimulation);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { return (fmi3Status)core_set_time(INST, time); }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    return (fmi3Status)core_set_states(INST, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    return (fmi3Status)core_get_state_vector(INST, derivatives, nContinuousStates, 1,
                                             "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    return (fmi3Status)core_event_indicators(INST, eventIndicators, nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    return (fmi3Status)core_get_state_vector(INST, continuousStates, nContinuousStates, 0,
                                             "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    return (fmi3Status)core_get_state_vector(INST, nominals, nContinuousStates, 2,
                                             "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, nEventIndicators, "fmi3GetNumberOfEventIndicators");
    *nEventIndicators = MODEL_N_EVENT_INDICATORS;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, nContinuousStates, "fmi3GetNumberOfContinuousStates");
    *nContinuousStates = MODEL_N_STATES;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    CHECK_INSTANCE(INST);
    LOG_ERR(INST, "fmi3EnterStepMode: not allowed in %s (this FMU has no event mode)", mode_name(INST->mode));
    return fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return (fmi3Status)core_unsupported(INST, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    if (INST->interface != IF_CS) return (fmi3Status)core_unsupported(INST, "fmi3DoStep (Model Exchange instance)");
    CHECK_NOT_NULL(INST, eventHandlingNeeded, "fmi3DoStep");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi3DoStep");
    CHECK_NOT_NULL(INST, earlyReturn, "fmi3DoStep");
    CHECK_NOT_NULL(INST, lastSuccessfulTime, "fmi3DoStep");
    st = core_do_step(INST, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    *lastSuccessfulTime = INST->time;
    return (fmi3Status)st;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return (fmi3Status)core_unsupported(INST, "fmi3ActivateModelPartition");
}

#endif /* FMI_VERSION */
