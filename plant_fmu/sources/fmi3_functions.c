/*
 * The FMI 3.0 entry points, Model Exchange and Co-Simulation (Scheduled
 * Execution is refused): each checks the instance pointer and the arguments
 * only FMI 3.0 has, translates FMI 3.0 types (fmi3Boolean is bool) and calls
 * the glue's operations (glue.h); the variable types this glue has no
 * variables of accept only empty calls. Also the two things that are FMI
 * 3.0's own: the call of its logger, and its type names.
 */
#define ERROR_STATUS fmi3Error

#include <stddef.h>

#include "glue.h"

#if FMI_VERSION != 3
#error "fmi3_functions.c is the FMI 3.0 glue; this build is for FMI 2.0 (use fmi2_functions.c)"
#endif

#define INST ((Instance *)instance)

void glue_emit_log(const Instance *inst, Status status, const char *category, const char *message)
{
    inst->logger(inst->env, (fmi3Status)status, category, message);
}

const char *glue_type_name(int kind)
{
    return kind == VAR_REAL ? "Float64" : kind == VAR_INTEGER ? "Int32" : "Boolean";
}

/* ------------------------------------------------------------------------ */
/* Common to both interfaces                                                */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return (fmi3Status)glue_set_debug_logging(INST, loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    (void)visible;
    return (fmi3Instance)glue_instantiate(instanceName, instantiationToken, IF_ME, loggingOn,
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
    return (fmi3Instance)glue_instantiate(instanceName, instantiationToken, IF_CS, loggingOn,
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

void fmi3FreeInstance(fmi3Instance instance) { glue_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    return (fmi3Status)glue_enter_initialization(INST, startTime, stopTimeDefined, stopTime,
                                                 "fmi3EnterInitializationMode");
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) { return (fmi3Status)glue_exit_initialization(INST); }
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return (fmi3Status)glue_enter_event_mode(INST); }
fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)glue_terminate(INST); }
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)glue_reset(INST); }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    return (fmi3Status)glue_get(INST, valueReferences, nValueReferences, values, nValues, VAR_REAL,
                                "fmi3GetFloat64");
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    return (fmi3Status)glue_set(INST, valueReferences, nValueReferences, values, nValues, VAR_REAL,
                                "fmi3SetFloat64");
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    return (fmi3Status)glue_get(INST, valueReferences, nValueReferences, values, nValues, VAR_INTEGER,
                                "fmi3GetInt32");
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    return (fmi3Status)glue_set(INST, valueReferences, nValueReferences, values, nValues, VAR_INTEGER,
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
    st = glue_check_access(INST, valueReferences, nValueReferences, values, nValues, VAR_BOOLEAN, "fmi3GetBoolean");
    if (st != ST_OK) return (fmi3Status)st;
    while (done < nValueReferences) {
        size_t i, n = nValueReferences - done < BOOL_CHUNK ? nValueReferences - done : BOOL_CHUNK;
        st = glue_get(INST, valueReferences + done, n, buf, n, VAR_BOOLEAN, "fmi3GetBoolean");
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
    return (fmi3Status)glue_set(INST, valueReferences, nValueReferences, buf, nValues, VAR_BOOLEAN,
                                "fmi3SetBoolean");
}

#define NO_SUCH_GETTER(NAME, CTYPE)                                                        \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             CTYPE values[], size_t nValues)                               \
    {                                                                                      \
        (void)values; (void)nValues;                                                       \
        return (fmi3Status)glue_no_such_type(INST, vr, nvr, #NAME, "fmi3Get" #NAME);       \
    }
#define NO_SUCH_SETTER(NAME, CTYPE)                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const CTYPE values[], size_t nValues)                         \
    {                                                                                      \
        (void)values; (void)nValues;                                                       \
        return (fmi3Status)glue_no_such_type(INST, vr, nvr, #NAME, "fmi3Set" #NAME);       \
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
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Binary", "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Binary", "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return (fmi3Status)glue_unsupported(INST, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return (fmi3Status)glue_unsupported(INST, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)glue_get_state(INST, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return (fmi3Status)glue_set_state(INST, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)glue_free_state(INST, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return (fmi3Status)glue_serialized_size(INST, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    return (fmi3Status)glue_serialize(INST, FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    return (fmi3Status)glue_deserialize(INST, serializedState, size, FMUState);
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return (fmi3Status)glue_unsupported(INST, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                    const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                    size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return (fmi3Status)glue_unsupported(INST, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return (fmi3Status)glue_unsupported(INST, "fmi3EnterConfigurationMode (no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return (fmi3Status)glue_unsupported(INST, "fmi3ExitConfigurationMode (no structural parameters)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)intervals; (void)qualifiers;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)counters; (void)resolutions; (void)qualifiers;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)shifts;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)intervals;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)shifts;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    return (fmi3Status)glue_no_such_type(INST, valueReferences, nValueReferences, "Clock", "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return (fmi3Status)glue_unsupported(INST, "fmi3EvaluateDiscreteStates (Scheduled Execution only)");
}

/* ------------------------------------------------------------------------ */
/* Model Exchange                                                           */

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
    st = glue_update_discrete(INST, &r, "fmi3UpdateDiscreteStates");
    if (st != ST_OK) return (fmi3Status)st;
    *discreteStatesNeedUpdate = r.need_update;
    *terminateSimulation = r.terminate;
    *nominalsOfContinuousStatesChanged = false;
    *valuesOfContinuousStatesChanged = r.values_changed;
    *nextEventTimeDefined = r.next_defined;
    *nextEventTime = r.next_defined ? r.next_time : 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { return (fmi3Status)glue_enter_continuous(INST); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    CHECK_NOT_NULL(INST, enterEventMode, "fmi3CompletedIntegratorStep");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi3CompletedIntegratorStep");
    return (fmi3Status)glue_completed_step(INST, enterEventMode, terminateSimulation);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { return (fmi3Status)glue_set_time(INST, time); }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    return (fmi3Status)glue_set_states(INST, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    return (fmi3Status)glue_get_state_vector(INST, derivatives, nContinuousStates, VEC_DERIVATIVES,
                                             "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    return (fmi3Status)glue_event_indicators(INST, eventIndicators, nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    return (fmi3Status)glue_get_state_vector(INST, continuousStates, nContinuousStates, VEC_STATES,
                                             "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    return (fmi3Status)glue_get_state_vector(INST, nominals, nContinuousStates, VEC_NOMINALS,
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

/* ------------------------------------------------------------------------ */
/* Co-Simulation                                                            */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    CHECK_INSTANCE(INST);
    LOG_ERR(INST, "fmi3EnterStepMode: not allowed in %s (this FMU has no event mode)", glue_mode_name(INST->mode));
    return fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return (fmi3Status)glue_unsupported(INST, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(INST);
    if (INST->interface != IF_CS) return (fmi3Status)glue_unsupported(INST, "fmi3DoStep (Model Exchange instance)");
    CHECK_NOT_NULL(INST, eventHandlingNeeded, "fmi3DoStep");
    CHECK_NOT_NULL(INST, terminateSimulation, "fmi3DoStep");
    CHECK_NOT_NULL(INST, earlyReturn, "fmi3DoStep");
    CHECK_NOT_NULL(INST, lastSuccessfulTime, "fmi3DoStep");
    st = glue_do_step(INST, currentCommunicationPoint, communicationStepSize);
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
    return (fmi3Status)glue_unsupported(INST, "fmi3ActivateModelPartition");
}
