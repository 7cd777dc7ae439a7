/*
 * The FMI glue's own header: what its files share, and nothing a model sees
 * (a model includes only model.h).
 *
 * The glue is split by FMI version and interface:
 *   glue_instance.c        the instance: life cycle, logging, the calling
 *                          sequence, variable access (both versions);
 *   glue_fmu_state.c       FMU state snapshots and their serialisation;
 *   glue_cosimulation.c    one Co-Simulation step (RK4 sub-steps, or
 *                          model_do_step for a discrete-time model);
 *   glue_model_exchange.c  the Model Exchange calls both versions share;
 *   fmi2_functions.c       the FMI 2.0 entry points, and
 *   fmi3_functions.c       the FMI 3.0 entry points: they translate types,
 *                          call the operations above (glue_*), and supply the
 *                          two things that differ by version, the call of the
 *                          importer's logger (glue_emit_log) and the names of
 *                          the variable types (glue_type_name).
 * A build compiles the four shared files and the one file of its version
 * (FMI_VERSION, set in the generated model_variables.h).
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
#ifndef FPT_GLUE_H
#define FPT_GLUE_H

#include <float.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* What the generated access table (model_variables.h, with MODEL_GLUE
 * defined) says of each variable. */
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

/* The glue's functions are shared between its files but are not part of the
 * FMU's interface: kept out of the binary's exported symbols even where the
 * sources are rebuilt without -fvisibility=hidden. */
#if defined(__GNUC__) || defined(__clang__)
#define GLUE_INTERNAL __attribute__((visibility("hidden")))
#else
#define GLUE_INTERNAL
#endif

/* ------------------------------------------------------------------------ */
/* The instance and its modes                                               */

/* The statuses, numbered as fmi2Status and fmi3Status. */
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

/* Log categories (bits of Instance.log_mask) and their names, in bit order. */
enum { LOG_ERROR = 1 << 0, LOG_DISCARD = 1 << 1, LOG_CALLS = 1 << 2, LOG_ALL = 0x7 };
static const char *const LOG_CATEGORY_NAMES[] = {"logStatusError", "logStatusDiscard", "logCalls"};

#define INSTANCE_MAGIC 0x46505431u /* "FPT1" */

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

/* ------------------------------------------------------------------------ */
/* Logging and the argument checks                                          */

/* Format a message and pass it to the importer's logger: always for Discard
 * and worse, otherwise only if debug logging is on for `category`. */
GLUE_INTERNAL void glue_log(Instance *inst, Status status, int category, const char *fmt, ...)
#if defined(__GNUC__) || defined(__clang__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* The longest formatted message, with its terminating NUL (longer ones are cut). */
#define LOG_MESSAGE_MAX 512

#define LOG_ERR(inst, ...) glue_log((inst), ST_ERROR, LOG_ERROR, __VA_ARGS__)

/* What the check macros return: ST_ERROR in the shared files; an entry-point
 * file defines it as fmi2Error or fmi3Error before including this header. */
#ifndef ERROR_STATUS
#define ERROR_STATUS ST_ERROR
#endif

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
                    glue_mode_name((inst)->mode));                             \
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

/* The mode's name, for messages. */
GLUE_INTERNAL const char *glue_mode_name(int mode);

/* ------------------------------------------------------------------------ */
/* Supplied by the entry points of the FMI version (fmi2_functions.c or     */
/* fmi3_functions.c)                                                        */

/* Pass a formatted message to the instance's logger (not NULL). */
GLUE_INTERNAL void glue_emit_log(const Instance *inst, Status status, const char *category,
                                 const char *message);

/* The FMI name of a variable kind (VarKind), for messages. */
GLUE_INTERNAL const char *glue_type_name(int kind);

/* ------------------------------------------------------------------------ */
/* The instance (glue_instance.c)                                           */

/* A new instance in the instantiated state, or NULL (with a message if it
 * could be logged) for a wrong token or an interface the model does not
 * offer. */
GLUE_INTERNAL Instance *glue_instantiate(const char *name, const char *token, int interface,
                                         bool logging_on, LoggerFn logger, LoggerEnv env);
GLUE_INTERNAL void glue_free(Instance *inst);
GLUE_INTERNAL Status glue_set_debug_logging(Instance *inst, bool on, size_t n, const char *const cats[]);
GLUE_INTERNAL Status glue_enter_initialization(Instance *inst, double start_time, bool stop_defined,
                                               double stop_time, const char *fname);
GLUE_INTERNAL Status glue_exit_initialization(Instance *inst);
GLUE_INTERNAL Status glue_terminate(Instance *inst);
GLUE_INTERNAL Status glue_reset(Instance *inst);

/* Bring dependent values (outputs, derivatives) up to date before a read. */
GLUE_INTERNAL void glue_refresh(Instance *inst);

/* The model's step check, or MODEL_OK for a model that has none. */
GLUE_INTERNAL ModelStatus glue_check_step(const Instance *inst, const char **message);

/* Common checks of a get/set call; on success every vr is known and of `kind`. */
GLUE_INTERNAL Status glue_check_access(Instance *inst, const unsigned vr[], size_t nvr,
                                       const void *values, size_t nvalues, int kind, const char *fname);

/* values: double[] for Real, int[] (0/1 for Boolean) otherwise. */
GLUE_INTERNAL Status glue_get(Instance *inst, const unsigned vr[], size_t nvr, void *values,
                              size_t nvalues, int kind, const char *fname);

/* All values are checked before any is applied, so a rejected call changes nothing. */
GLUE_INTERNAL Status glue_set(Instance *inst, const unsigned vr[], size_t nvr, const void *values,
                              size_t nvalues, int kind, const char *fname);

/* Calls with a type this model has no variables of: only an empty call is fine. */
GLUE_INTERNAL Status glue_no_such_type(Instance *inst, const unsigned vr[], size_t nvr,
                                       const char *type, const char *fname);

/* A call this FMU does not support: an Error with a message. */
GLUE_INTERNAL Status glue_unsupported(Instance *inst, const char *fname);

/* ------------------------------------------------------------------------ */
/* FMU state (glue_fmu_state.c): snapshots are opaque pointers to the       */
/* importer                                                                 */

GLUE_INTERNAL Status glue_get_state(Instance *inst, void **state);
GLUE_INTERNAL Status glue_set_state(Instance *inst, void *state);
GLUE_INTERNAL Status glue_free_state(Instance *inst, void **state);
GLUE_INTERNAL Status glue_serialized_size(Instance *inst, void *state, size_t *size);
GLUE_INTERNAL Status glue_serialize(Instance *inst, void *state, unsigned char *buf, size_t size);
GLUE_INTERNAL Status glue_deserialize(Instance *inst, const unsigned char *buf, size_t size, void **state);

/* ------------------------------------------------------------------------ */
/* Co-Simulation (glue_cosimulation.c)                                      */

/* One Co-Simulation step from communication point t of size h. On Discard
 * the time is not advanced and the instance stays in step mode (FMI 2.0's
 * doStep then enters its step-failed state). */
GLUE_INTERNAL Status glue_do_step(Instance *inst, double t, double h);

/* ------------------------------------------------------------------------ */
/* Model Exchange (glue_model_exchange.c)                                   */

/* What one event update reports to the importer. */
typedef struct {
    bool need_update, terminate, values_changed, next_defined;
    double next_time;
} EventResult;

/* Which state vector glue_get_state_vector reads. */
typedef enum { VEC_STATES, VEC_DERIVATIVES, VEC_NOMINALS } StateVector;

GLUE_INTERNAL Status glue_set_time(Instance *inst, double t);
GLUE_INTERNAL Status glue_set_states(Instance *inst, const double x[], size_t nx);
GLUE_INTERNAL Status glue_get_state_vector(Instance *inst, double out[], size_t nx, StateVector which,
                                           const char *fname);
GLUE_INTERNAL Status glue_event_indicators(Instance *inst, double z[], size_t nz);
GLUE_INTERNAL Status glue_enter_event_mode(Instance *inst);
GLUE_INTERNAL Status glue_update_discrete(Instance *inst, EventResult *r, const char *fname);
GLUE_INTERNAL Status glue_enter_continuous(Instance *inst);
GLUE_INTERNAL Status glue_completed_step(Instance *inst, bool *enter_event, bool *terminate);

#endif /* FPT_GLUE_H */
