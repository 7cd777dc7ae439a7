/*
 * The FMI 2.0 entry points, Model Exchange and Co-Simulation: each checks
 * the instance pointer and the arguments only FMI 2.0 has, translates FMI
 * 2.0 types and calls the glue's operations (glue.h). Also the two things
 * that are FMI 2.0's own: the call of its logger, and its type names.
 */
#define ERROR_STATUS fmi2Error

#include <math.h>
#include <stddef.h>

#include "glue.h"

#if FMI_VERSION != 2
#error "fmi2_functions.c is the FMI 2.0 glue; this build is for FMI 3.0 (use fmi3_functions.c)"
#endif

#define INST ((Instance *)c)

void glue_emit_log(const Instance *inst, Status status, const char *category, const char *message)
{
    /* The message goes in as the format string with '%' doubled, so a
     * logger that formats it (FMPy's proxy) and one that does not (a
     * plain ctypes callback) both see the text as written. */
    char esc[2 * LOG_MESSAGE_MAX];
    size_t i, j = 0;
    for (i = 0; message[i] && j + 2 < sizeof esc; i++) {
        if (message[i] == '%') esc[j++] = '%';
        esc[j++] = message[i];
    }
    esc[j] = '\0';
    inst->logger(inst->env, inst->name, (fmi2Status)status, category, esc);
}

const char *glue_type_name(int kind)
{
    return kind == VAR_REAL ? "Real" : kind == VAR_INTEGER ? "Integer" : "Boolean";
}

/* ------------------------------------------------------------------------ */
/* Common to both interfaces                                                */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    return (fmi2Status)glue_set_debug_logging(INST, loggingOn != fmi2False, nCategories, categories);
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
    inst = glue_instantiate(instanceName, fmuGUID, fmuType == fmi2CoSimulation ? IF_CS : IF_ME,
                            loggingOn != fmi2False, functions->logger,
                            functions->componentEnvironment);
    return (fmi2Component)inst;
}

void fmi2FreeInstance(fmi2Component c) { glue_free(INST); }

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
    return (fmi2Status)glue_enter_initialization(INST, INST->time, false, 0.0,
                                                 "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return (fmi2Status)glue_exit_initialization(INST); }
fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)glue_terminate(INST); }
fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)glue_reset(INST); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return (fmi2Status)glue_get(INST, vr, nvr, value, nvr, VAR_REAL, "fmi2GetReal");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return (fmi2Status)glue_get(INST, vr, nvr, value, nvr, VAR_INTEGER, "fmi2GetInteger");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return (fmi2Status)glue_get(INST, vr, nvr, value, nvr, VAR_BOOLEAN, "fmi2GetBoolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)value;
    return (fmi2Status)glue_no_such_type(INST, vr, nvr, "String", "fmi2GetString");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return (fmi2Status)glue_set(INST, vr, nvr, value, nvr, VAR_REAL, "fmi2SetReal");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    return (fmi2Status)glue_set(INST, vr, nvr, value, nvr, VAR_INTEGER, "fmi2SetInteger");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    return (fmi2Status)glue_set(INST, vr, nvr, value, nvr, VAR_BOOLEAN, "fmi2SetBoolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)value;
    return (fmi2Status)glue_no_such_type(INST, vr, nvr, "String", "fmi2SetString");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return (fmi2Status)glue_get_state(INST, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    return (fmi2Status)glue_set_state(INST, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return (fmi2Status)glue_free_state(INST, FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    return (fmi2Status)glue_serialized_size(INST, FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    return (fmi2Status)glue_serialize(INST, FMUstate, (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    return (fmi2Status)glue_deserialize(INST, (const unsigned char *)serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return (fmi2Status)glue_unsupported(INST, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------------ */
/* Model Exchange                                                           */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return (fmi2Status)glue_enter_event_mode(INST); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    EventResult r;
    Status st;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, eventInfo, "fmi2NewDiscreteStates");
    st = glue_update_discrete(INST, &r, "fmi2NewDiscreteStates");
    if (st != ST_OK) return (fmi2Status)st;
    eventInfo->newDiscreteStatesNeeded = r.need_update ? fmi2True : fmi2False;
    eventInfo->terminateSimulation = r.terminate ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = r.values_changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = r.next_defined ? fmi2True : fmi2False;
    eventInfo->nextEventTime = r.next_defined ? r.next_time : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return (fmi2Status)glue_enter_continuous(INST); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    bool ev = false, term = false;
    Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, enterEventMode, "fmi2CompletedIntegratorStep");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi2CompletedIntegratorStep");
    st = glue_completed_step(INST, &ev, &term);
    *enterEventMode = ev ? fmi2True : fmi2False;
    *terminateSimulation = term ? fmi2True : fmi2False;
    return (fmi2Status)st;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { return (fmi2Status)glue_set_time(INST, time); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    return (fmi2Status)glue_set_states(INST, x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    return (fmi2Status)glue_get_state_vector(INST, derivatives, nx, VEC_DERIVATIVES, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    return (fmi2Status)glue_event_indicators(INST, eventIndicators, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    return (fmi2Status)glue_get_state_vector(INST, x, nx, VEC_STATES, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    return (fmi2Status)glue_get_state_vector(INST, x_nominal, nx, VEC_NOMINALS, "fmi2GetNominalsOfContinuousStates");
}

/* ------------------------------------------------------------------------ */
/* Co-Simulation                                                            */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)glue_unsupported(INST, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)glue_unsupported(INST, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    if (INST->interface != IF_CS) return (fmi2Status)glue_unsupported(INST, "fmi2DoStep (Model Exchange instance)");
    st = glue_do_step(INST, currentCommunicationPoint, communicationStepSize);
    /* FMI 2.0's state machine: a discarded step leaves the slave in stepFailed
     * (FMI 3.0 stays in step mode) */
    if (st == ST_DISCARD) INST->mode = M_STEP_FAILED;
    return (fmi2Status)st;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return (fmi2Status)glue_unsupported(INST, "fmi2CancelStep (doStep never runs asynchronously)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    return (fmi2Status)glue_unsupported(INST, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, value, "fmi2GetRealStatus");
    if (s != fmi2LastSuccessfulTime) return (fmi2Status)glue_unsupported(INST, "fmi2GetRealStatus for this status kind");
    *value = INST->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return (fmi2Status)glue_unsupported(INST, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, value, "fmi2GetBooleanStatus");
    if (s != fmi2Terminated) return (fmi2Status)glue_unsupported(INST, "fmi2GetBooleanStatus for this status kind");
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return (fmi2Status)glue_unsupported(INST, "fmi2GetStringStatus");
}
