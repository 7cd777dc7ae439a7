/*
 * Test model "typed3": an FMI 3.0 Co-Simulation FMU written directly against
 * the FMI 3.0 API (not through plant_fmu's glue), for the variable types and
 * shapes the glue does not offer: a Float64 array output whose size is a
 * structural parameter, Float32 and integer inputs and outputs, Float32,
 * Int32, Boolean, String and array parameters.
 *
 *     m*acc + c*vel + k*pos = F + F32 + F_int + F8 + Fv[1] + Fv[2],
 *     pos[i] = gains[i] * x   (i = 1..n),   vel32 = (float) v,   pos32 = (float) x,
 *     table[i, j] = i * gains[j] * x   (i = 1..2, j = 1..n, stored row by row)
 *
 * RK4 with `steps` equal sub-steps per doStep, the input held over the step.
 * modelDescription.xml (next to this file) describes the variables; the
 * tests compile this file and zip both (tests/_typed_fmu.py).
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define TOKEN "{6b1c2c5e-4c8e-4d1e-9a57-typed3000001}"
#define MAX_N 3

typedef enum { T_F64, T_F32, T_I8, T_I32, T_U64, T_BOOL, T_STR } Type;
typedef enum { M_INSTANTIATED, M_CONFIGURATION, M_INITIALIZATION, M_STEP, M_TERMINATED } Mode;

typedef struct {
    fmi3UInt64 n;
    fmi3Float64 m, c, gains[MAX_N];
    fmi3Float32 k;
    fmi3Int32 steps;
    fmi3Boolean frozen;
    char label[64];
    fmi3Float64 F, Fv[2], pos[MAX_N], table[2 * MAX_N], acc;
    fmi3Float32 F32, vel32, pos32;
    fmi3Int32 F_int;
    fmi3Int8 F8;
    fmi3Float64 x, v, time;
} Values;

typedef struct {
    Values val;
    Mode mode;
    fmi3String name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    const char *label_ptr;
} Instance;

typedef struct {
    fmi3ValueReference vr;
    Type type;
    size_t offset;
    int rows;         /* 0: a scalar; 1: n elements (n the structural parameter);
                         2: 2 x n elements; -2: 2 elements */
    int structural;   /* settable in configuration mode only */
    int settable;     /* parameter or input */
} Var;

#define V(field) offsetof(Values, field)
static const Var VARS[] = {
    {0, T_F64, V(time), 0, 0, 0},
    {1, T_U64, V(n), 0, 1, 1},
    {2, T_F64, V(m), 0, 0, 1},
    {3, T_F32, V(k), 0, 0, 1},
    {4, T_F64, V(c), 0, 0, 1},
    {5, T_F64, V(gains), 1, 0, 1},
    {6, T_I32, V(steps), 0, 0, 1},
    {7, T_BOOL, V(frozen), 0, 0, 1},
    {8, T_STR, V(label), 0, 0, 1},
    {10, T_F64, V(pos), 1, 0, 0},
    {14, T_F64, V(table), 2, 0, 0},
    {11, T_F32, V(vel32), 0, 0, 0},
    {12, T_F64, V(acc), 0, 0, 0},
    {13, T_F32, V(pos32), 0, 0, 0},
    {20, T_F64, V(F), 0, 0, 1},
    {21, T_F32, V(F32), 0, 0, 1},
    {22, T_I32, V(F_int), 0, 0, 1},
    {23, T_I8, V(F8), 0, 0, 1},
    {24, T_F64, V(Fv), -2, 0, 1},
};
#define N_VARS (sizeof(VARS) / sizeof(VARS[0]))

static const size_t SIZES[] = {sizeof(fmi3Float64), sizeof(fmi3Float32), sizeof(fmi3Int8),
                               sizeof(fmi3Int32), sizeof(fmi3UInt64), sizeof(fmi3Boolean), 0};

static void logf_(Instance *inst, fmi3Status st, const char *fmt, ...)
{
    char buf[256];
    va_list ap;
    if (!inst || !inst->log) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->log(inst->env, st, st == fmi3OK ? "logCalls" : "logStatusError", buf);
}

static void start_values(Values *s)
{
    memset(s, 0, sizeof *s);
    s->n = MAX_N;
    s->m = 1.0;
    s->k = 100.0f;
    s->c = 2.0;
    s->gains[0] = 1.0; s->gains[1] = 2.0; s->gains[2] = 3.0;
    s->steps = 10;
    s->frozen = fmi3False;
    strcpy(s->label, "typed");
}

static double force(const Values *s)
{
    return s->F + (double)s->F32 + (double)s->F_int + (double)s->F8 + s->Fv[0] + s->Fv[1];
}

static double accel(const Values *s, double x, double v)
{
    return (force(s) - s->c * v - (double)s->k * x) / s->m;
}

static void evaluate(Values *s)
{
    fmi3UInt64 i;
    for (i = 0; i < s->n; i++) {
        s->pos[i] = s->gains[i] * s->x;
        s->table[i] = s->pos[i];
        s->table[s->n + i] = 2 * s->pos[i];
    }
    s->vel32 = (fmi3Float32)s->v;
    s->pos32 = (fmi3Float32)s->x;
    s->acc = accel(s, s->x, s->v);
}

static const Var *find(fmi3ValueReference vr)
{
    size_t i;
    for (i = 0; i < N_VARS; i++)
        if (VARS[i].vr == vr) return &VARS[i];
    return NULL;
}

static fmi3Status access_values(Instance *inst, const fmi3ValueReference vrs[], size_t nvr,
                                void *values, size_t nValues, Type type, int set, const char *fn)
{
    size_t i, j, pos = 0;
    if (!inst) return fmi3Error;
    for (i = 0; i < nvr; i++) {
        const Var *var = find(vrs[i]);
        size_t count;
        if (!var || var->type != type) {
            logf_(inst, fmi3Error, "%s: value reference %u is not a variable of this type", fn,
                  (unsigned)vrs[i]);
            return fmi3Error;
        }
        if (set && !var->settable) {
            logf_(inst, fmi3Error, "%s: variable %u cannot be set", fn, (unsigned)vrs[i]);
            return fmi3Error;
        }
        if (set && var->structural && inst->mode != M_CONFIGURATION) {
            logf_(inst, fmi3Error, "%s: structural parameter %u can be set in configuration "
                  "mode only", fn, (unsigned)vrs[i]);
            return fmi3Error;
        }
        count = var->rows == -2 ? 2 : var->rows == 0 ? 1 : (size_t)var->rows * inst->val.n;
        if (pos + count > nValues) {
            logf_(inst, fmi3Error, "%s: nValues = %u is too small", fn, (unsigned)nValues);
            return fmi3Error;
        }
        for (j = 0; j < count; j++, pos++) {
            char *field = (char *)&inst->val + var->offset;
            if (type == T_STR) {
                if (set) {
                    const char *text = ((const fmi3String *)values)[pos];
                    if (!text || strlen(text) >= sizeof inst->val.label) {
                        logf_(inst, fmi3Error, "%s: string too long", fn);
                        return fmi3Error;
                    }
                    strcpy(field, text);
                } else {
                    ((fmi3String *)values)[pos] = field;
                }
            } else if (set) {
                memcpy(field + j * SIZES[type], (const char *)values + pos * SIZES[type],
                       SIZES[type]);
            } else {
                memcpy((char *)values + pos * SIZES[type], field + j * SIZES[type], SIZES[type]);
            }
        }
    }
    if (pos != nValues) {
        logf_(inst, fmi3Error, "%s: nValues = %u, expected %u", fn, (unsigned)nValues,
              (unsigned)pos);
        return fmi3Error;
    }
    if (set) {
        if (!isfinite(inst->val.F) || !isfinite(inst->val.F32) || !(inst->val.m > 0) ||
            inst->val.steps < 1) {
            logf_(inst, fmi3Error, "%s: value out of range", fn);
            return fmi3Error;
        }
        if (inst->mode == M_STEP || inst->mode == M_INITIALIZATION) evaluate(&inst->val);
    }
    return fmi3OK;
}

#define INST ((Instance *)instance)

/* ---- getters and setters ---------------------------------------------------- */

#define ACCESSORS(NAME, CTYPE, TYPE)                                                         \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             CTYPE values[], size_t nValues)                               \
    {                                                                                      \
        return access_values(INST, vr, nvr, values, nValues, TYPE, 0, "fmi3Get" #NAME);    \
    }                                                                                      \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const CTYPE values[], size_t nValues)                         \
    {                                                                                      \
        return access_values(INST, vr, nvr, (void *)values, nValues, TYPE, 1,              \
                             "fmi3Set" #NAME);                                             \
    }

ACCESSORS(Float64, fmi3Float64, T_F64)
ACCESSORS(Float32, fmi3Float32, T_F32)
ACCESSORS(Int8, fmi3Int8, T_I8)
ACCESSORS(Int32, fmi3Int32, T_I32)
ACCESSORS(UInt64, fmi3UInt64, T_U64)
ACCESSORS(Boolean, fmi3Boolean, T_BOOL)

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         fmi3String values[], size_t nValues)
{
    return access_values(INST, vr, nvr, values, nValues, T_STR, 0, "fmi3GetString");
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues)
{
    return access_values(INST, vr, nvr, (void *)values, nValues, T_STR, 1, "fmi3SetString");
}

/* types this model has no variables of */
#define NO_VARIABLES(NAME, CTYPE)                                                            \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             CTYPE values[], size_t nValues)                               \
    {                                                                                      \
        (void)values; (void)nValues;                                                       \
        (void)vr;                                                                          \
        if (!nvr) return fmi3OK;                                                           \
        logf_(INST, fmi3Error, "fmi3Get" #NAME ": this model has no such variables");      \
        return fmi3Error;                                                                  \
    }                                                                                      \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const CTYPE values[], size_t nValues)                         \
    {                                                                                      \
        (void)values; (void)nValues;                                                       \
        (void)vr;                                                                          \
        if (!nvr) return fmi3OK;                                                           \
        logf_(INST, fmi3Error, "fmi3Set" #NAME ": this model has no such variables");      \
        return fmi3Error;                                                                  \
    }

NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(Int64, fmi3Int64)

/* ---- life cycle -------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    (void)instance; (void)loggingOn; (void)nCategories; (void)categories;
    return fmi3OK;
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
    Instance *inst;
    (void)resourcePath; (void)visible; (void)loggingOn; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, TOKEN) != 0 || eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "typed3: wrong instantiation token, or event mode asked for");
        return NULL;
    }
    inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    inst->name = instanceName;
    inst->env = instanceEnvironment;
    inst->log = logMessage;
    start_values(&inst->val);
    inst->mode = M_INSTANTIATED;
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "typed3 offers Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return fmi3InstantiateModelExchange(instanceName, instantiationToken, resourcePath, visible,
                                        loggingOn, instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    if (!instance || INST->mode != M_INSTANTIATED) return fmi3Error;
    INST->mode = M_CONFIGURATION;
    return fmi3OK;
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    if (!instance || INST->mode != M_CONFIGURATION) return fmi3Error;
    INST->mode = M_INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!instance || INST->mode != M_INSTANTIATED) return fmi3Error;
    INST->val.time = startTime;
    INST->mode = M_INITIALIZATION;
    evaluate(&INST->val);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    if (!instance || INST->mode != M_INITIALIZATION) return fmi3Error;
    evaluate(&INST->val);
    INST->mode = M_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { (void)instance; return fmi3Error; }

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    if (!instance || INST->mode != M_STEP) return fmi3Error;
    INST->mode = M_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    if (!instance) return fmi3Error;
    start_values(&INST->val);
    INST->mode = M_INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Values *s;
    int i;
    double h;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!instance || INST->mode != M_STEP || !(communicationStepSize > 0)) return fmi3Error;
    s = &INST->val;
    h = communicationStepSize / s->steps;
    if (!s->frozen) {
        for (i = 0; i < s->steps; i++) {
            double x = s->x, v = s->v;
            double k1x = v, k1v = accel(s, x, v);
            double k2x = v + h / 2 * k1v, k2v = accel(s, x + h / 2 * k1x, v + h / 2 * k1v);
            double k3x = v + h / 2 * k2v, k3v = accel(s, x + h / 2 * k2x, v + h / 2 * k2v);
            double k4x = v + h * k3v, k4v = accel(s, x + h * k3x, v + h * k3v);
            s->x = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
            s->v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
        }
    }
    s->time = currentCommunicationPoint + communicationStepSize;
    evaluate(s);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = s->time;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) { (void)instance; return fmi3Error; }

/* ---- not offered by this model ------------------------------------------------ */

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)instance; (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return nvr ? fmi3Error : fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)instance; (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return nvr ? fmi3Error : fmi3OK;
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[])
{
    (void)instance; (void)vr; (void)values;
    return nvr ? fmi3Error : fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[])
{
    (void)instance; (void)vr; (void)values;
    return nvr ? fmi3Error : fmi3OK;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr,
                                               size_t *nDependencies)
{
    (void)instance; (void)vr; (void)nDependencies;
    return fmi3Error;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)instance; (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return fmi3Error;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state)
{ (void)instance; (void)state; return fmi3Error; }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state)
{ (void)instance; (void)state; return fmi3Error; }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state)
{ (void)instance; (void)state; return fmi3Error; }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size)
{ (void)instance; (void)state; (void)size; return fmi3Error; }
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state,
                                 fmi3Byte serializedState[], size_t size)
{ (void)instance; (void)state; (void)serializedState; (void)size; return fmi3Error; }
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *state)
{ (void)instance; (void)serializedState; (void)size; (void)state; return fmi3Error; }

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)instance; (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed;
    (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return fmi3Error;
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    return fmi3GetDirectionalDerivative(instance, unknowns, nUnknowns, knowns, nKnowns, seed,
                                        nSeed, sensitivity, nSensitivity);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{ (void)instance; (void)vr; (void)nvr; (void)intervals; (void)qualifiers; return fmi3Error; }
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)instance; (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return fmi3Error;
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[])
{ (void)instance; (void)vr; (void)nvr; (void)shifts; return fmi3Error; }
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{ (void)instance; (void)vr; (void)nvr; (void)counters; (void)resolutions; return fmi3Error; }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{ (void)instance; (void)vr; (void)nvr; (void)intervals; return fmi3Error; }
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{ (void)instance; (void)vr; (void)nvr; (void)counters; (void)resolutions; return fmi3Error; }
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[])
{ (void)instance; (void)vr; (void)nvr; (void)shifts; return fmi3Error; }
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{ (void)instance; (void)vr; (void)nvr; (void)counters; (void)resolutions; return fmi3Error; }

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { (void)instance; return fmi3Error; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    (void)instance; (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    return fmi3Error;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { (void)instance; return fmi3Error; }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)instance; (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode;
    (void)terminateSimulation;
    return fmi3Error;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{ (void)instance; (void)time; return fmi3Error; }
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 states[], size_t n)
{ (void)instance; (void)states; (void)n; return fmi3Error; }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 d[], size_t n)
{ (void)instance; (void)d; (void)n; return fmi3Error; }
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t n)
{ (void)instance; (void)z; (void)n; return fmi3Error; }
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 states[], size_t n)
{ (void)instance; (void)states; (void)n; return fmi3Error; }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t n)
{ (void)instance; (void)nominals; (void)n; return fmi3Error; }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n)
{ (void)instance; (void)n; return fmi3Error; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n)
{ (void)instance; (void)n; return fmi3Error; }

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)instance; (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{ (void)instance; (void)clockReference; (void)activationTime; return fmi3Error; }
