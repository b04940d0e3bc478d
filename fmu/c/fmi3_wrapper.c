/* The FMI 3.0 API (Model Exchange and Co-Simulation) over fmu_core.c. Hand-written once;
 * knows no physics. Scheduled Execution, clocks, configuration mode and event mode in
 * Co-Simulation are not provided (the model has none of them); those calls say so. */

#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_core.c"

#define INST ((Instance *)instance)

typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Api3;

static void emit3(const Instance *inst, int status, const char *category, const char *message) {
    Api3 api;
    memcpy(&api, &inst->api, sizeof api);
    if (api.log_message) api.log_message(api.environment, (fmi3Status)status, category, message);
}

static void *allocate3(size_t n, size_t size) { return calloc(n, size); }

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return (fmi3Status)core_set_debug_logging(INST, "fmi3SetDebugLogging", loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    Api3 api;
    (void)resourcePath;
    (void)visible;
    api.environment = instanceEnvironment;
    api.log_message = logMessage;
    return core_instantiate("fmi3InstantiateModelExchange", instanceName, instantiationToken, 0, loggingOn, emit3,
                            &api, sizeof api, allocate3, free);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Api3 api;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* doStep never returns early */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    api.environment = instanceEnvironment;
    api.log_message = logMessage;
    if (eventModeUsed) {
        Instance report;
        memset(&report, 0, sizeof report);
        report.emit = emit3;
        report.name = (char *)(instanceName ? instanceName : "?");
        memcpy(&report.api, &api, sizeof api);
        LOG_ERROR(&report, "fmi3InstantiateCoSimulation: eventModeUsed is not supported (hasEventMode = false)");
        return NULL;
    }
    return core_instantiate("fmi3InstantiateCoSimulation", instanceName, instantiationToken, 1, loggingOn, emit3,
                            &api, sizeof api, allocate3, free);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateScheduledExecution: Scheduled Execution is not provided");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { core_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    int status;
    (void)toleranceDefined;
    (void)tolerance;
    status = core_setup(INST, "fmi3EnterInitializationMode", startTime, stopTimeDefined, stopTime);
    if (status != ST_OK) return (fmi3Status)status;
    return (fmi3Status)core_enter_initialization(INST, "fmi3EnterInitializationMode");
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)core_exit_initialization(INST, "fmi3ExitInitializationMode");
}
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return (fmi3Status)core_enter_event_mode(INST, "fmi3EnterEventMode");
}
fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)core_terminate(INST, "fmi3Terminate"); }
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)core_reset(INST, "fmi3Reset"); }

/* ---- values: every variable is a scalar Float64 ---- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    const char *function = "fmi3GetFloat64";
    Instance *inst = INST;
    ENTER(S_READABLE, FOR_ANY)
    REQUIRE_SIZE(nValues, nValueReferences) /* scalars: one value per reference */
    return (fmi3Status)core_get_real(inst, function, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    const char *function = "fmi3SetFloat64";
    Instance *inst = INST;
    ENTER(S_INSTANTIATED | S_RUNNING, FOR_ANY)
    REQUIRE_SIZE(nValues, nValueReferences)
    return (fmi3Status)core_set_real(inst, function, valueReferences, nValueReferences, values);
}

/* The model has only Float64 variables: any reference to another type is unknown. */
#define NO_VARIABLES_OF_TYPE(function, type_name, value_type, const_)                                             \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                        const_ value_type values[], size_t nValues) {                                              \
        (void)values;                                                                                              \
        (void)nValues;                                                                                             \
        return (fmi3Status)core_no_variables(INST, #function, valueReferences, nValueReferences, type_name);      \
    }

NO_VARIABLES_OF_TYPE(fmi3GetFloat32, "Float32", fmi3Float32, )
NO_VARIABLES_OF_TYPE(fmi3GetInt8, "Int8", fmi3Int8, )
NO_VARIABLES_OF_TYPE(fmi3GetUInt8, "UInt8", fmi3UInt8, )
NO_VARIABLES_OF_TYPE(fmi3GetInt16, "Int16", fmi3Int16, )
NO_VARIABLES_OF_TYPE(fmi3GetUInt16, "UInt16", fmi3UInt16, )
NO_VARIABLES_OF_TYPE(fmi3GetInt32, "Int32", fmi3Int32, )
NO_VARIABLES_OF_TYPE(fmi3GetUInt32, "UInt32", fmi3UInt32, )
NO_VARIABLES_OF_TYPE(fmi3GetInt64, "Int64", fmi3Int64, )
NO_VARIABLES_OF_TYPE(fmi3GetUInt64, "UInt64", fmi3UInt64, )
NO_VARIABLES_OF_TYPE(fmi3GetBoolean, "Boolean", fmi3Boolean, )
NO_VARIABLES_OF_TYPE(fmi3GetString, "String", fmi3String, )
NO_VARIABLES_OF_TYPE(fmi3SetFloat32, "Float32", fmi3Float32, const)
NO_VARIABLES_OF_TYPE(fmi3SetInt8, "Int8", fmi3Int8, const)
NO_VARIABLES_OF_TYPE(fmi3SetUInt8, "UInt8", fmi3UInt8, const)
NO_VARIABLES_OF_TYPE(fmi3SetInt16, "Int16", fmi3Int16, const)
NO_VARIABLES_OF_TYPE(fmi3SetUInt16, "UInt16", fmi3UInt16, const)
NO_VARIABLES_OF_TYPE(fmi3SetInt32, "Int32", fmi3Int32, const)
NO_VARIABLES_OF_TYPE(fmi3SetUInt32, "UInt32", fmi3UInt32, const)
NO_VARIABLES_OF_TYPE(fmi3SetInt64, "Int64", fmi3Int64, const)
NO_VARIABLES_OF_TYPE(fmi3SetUInt64, "UInt64", fmi3UInt64, const)
NO_VARIABLES_OF_TYPE(fmi3SetBoolean, "Boolean", fmi3Boolean, const)
NO_VARIABLES_OF_TYPE(fmi3SetString, "String", fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)core_no_variables(INST, "fmi3GetBinary", valueReferences, nValueReferences, "Binary");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)core_no_variables(INST, "fmi3SetBinary", valueReferences, nValueReferences, "Binary");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)values;
    return (fmi3Status)core_no_variables(INST, "fmi3GetClock", valueReferences, nValueReferences, "Clock");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)values;
    return (fmi3Status)core_no_variables(INST, "fmi3SetClock", valueReferences, nValueReferences, "Clock");
}

/* Dependencies are in modelDescription.xml (providesPerElementDependencies = false). */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    return (fmi3Status)core_unsupported(INST, "fmi3GetNumberOfVariableDependencies", S_ANY, FOR_ANY, ST_ERROR,
                                        "not provided (providesPerElementDependencies = false): see the ModelStructure");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return (fmi3Status)core_unsupported(INST, "fmi3GetVariableDependencies", S_ANY, FOR_ANY, ST_ERROR,
                                        "not provided (providesPerElementDependencies = false): see the ModelStructure");
}

/* ---- FMU state ---- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)core_get_state(INST, "fmi3GetFMUState", FMUState);
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return (fmi3Status)core_set_state(INST, "fmi3SetFMUState", FMUState);
}
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)core_free_state(INST, "fmi3FreeFMUState", FMUState);
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return (fmi3Status)core_state_size(INST, "fmi3SerializedFMUStateSize", FMUState, size);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    return (fmi3Status)core_serialize(INST, "fmi3SerializeFMUState", FMUState, serializedState, size);
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    return (fmi3Status)core_deserialize(INST, "fmi3DeserializeFMUState", serializedState, size, FMUState);
}

/* ---- partial derivatives ---- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    const char *function = "fmi3GetDirectionalDerivative";
    Instance *inst = INST;
    ENTER(S_READABLE, FOR_ANY)
    REQUIRE_SIZE(nSeed, nKnowns)
    REQUIRE_SIZE(nSensitivity, nUnknowns)
    return (fmi3Status)core_directional_derivative(inst, function, unknowns, nUnknowns, knowns, nKnowns, seed,
                                                   sensitivity);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return (fmi3Status)core_unsupported(INST, "fmi3GetAdjointDerivative", S_READABLE, FOR_ANY, ST_ERROR,
                                        "not provided (providesAdjointDerivatives = false)");
}

/* ---- configuration mode, clocks: none in this model ---- */

#define NOT_PROVIDED(function, why) core_unsupported(INST, #function, S_ANY, FOR_ANY, ST_ERROR, why)

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return (fmi3Status)NOT_PROVIDED(fmi3EnterConfigurationMode, "the model has no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return (fmi3Status)NOT_PROVIDED(fmi3ExitConfigurationMode, "the model has no structural parameters");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return (fmi3Status)NOT_PROVIDED(fmi3GetIntervalDecimal, "the model has no clocks");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    return (fmi3Status)NOT_PROVIDED(fmi3GetIntervalFraction, "the model has no clocks");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return (fmi3Status)NOT_PROVIDED(fmi3GetShiftDecimal, "the model has no clocks");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return (fmi3Status)NOT_PROVIDED(fmi3GetShiftFraction, "the model has no clocks");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return (fmi3Status)NOT_PROVIDED(fmi3SetIntervalDecimal, "the model has no clocks");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return (fmi3Status)NOT_PROVIDED(fmi3SetIntervalFraction, "the model has no clocks");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return (fmi3Status)NOT_PROVIDED(fmi3SetShiftDecimal, "the model has no clocks");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return (fmi3Status)NOT_PROVIDED(fmi3SetShiftFraction, "the model has no clocks");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return (fmi3Status)core_event_update(INST, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    const char *function = "fmi3UpdateDiscreteStates";
    Instance *inst = INST;
    if (core_event_update(inst, function) != ST_OK) return fmi3Error;
    REQUIRE_NOT_NULL(discreteStatesNeedUpdate)
    REQUIRE_NOT_NULL(terminateSimulation)
    REQUIRE_NOT_NULL(nominalsOfContinuousStatesChanged)
    REQUIRE_NOT_NULL(valuesOfContinuousStatesChanged)
    REQUIRE_NOT_NULL(nextEventTimeDefined)
    REQUIRE_NOT_NULL(nextEventTime)
    *discreteStatesNeedUpdate = *terminateSimulation = *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
    return fmi3OK;
}

/* ---- Model Exchange ---- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return (fmi3Status)core_enter_continuous_time_mode(INST, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    const char *function = "fmi3CompletedIntegratorStep";
    Instance *inst = INST;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (core_completed_integrator_step(inst, function) != ST_OK) return fmi3Error;
    REQUIRE_NOT_NULL(enterEventMode)
    REQUIRE_NOT_NULL(terminateSimulation)
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    return (fmi3Status)core_set_time(INST, "fmi3SetTime", time);
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    return (fmi3Status)core_set_continuous_states(INST, "fmi3SetContinuousStates", continuousStates,
                                                  nContinuousStates);
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    return (fmi3Status)core_get_derivatives(INST, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates);
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    return (fmi3Status)core_get_event_indicators(INST, "fmi3GetEventIndicators", nEventIndicators);
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    return (fmi3Status)core_get_continuous_states(INST, "fmi3GetContinuousStates", continuousStates,
                                                  nContinuousStates);
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    return (fmi3Status)core_get_nominals(INST, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    const char *function = "fmi3GetNumberOfEventIndicators";
    Instance *inst = INST;
    ENTER(S_ANY, FOR_ANY)
    REQUIRE_NOT_NULL(nEventIndicators)
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    const char *function = "fmi3GetNumberOfContinuousStates";
    Instance *inst = INST;
    ENTER(S_ANY, FOR_ANY)
    REQUIRE_NOT_NULL(nContinuousStates)
#ifdef MODEL_DISCRETE
    *nContinuousStates = 0; /* the memory is discrete */
#else
    *nContinuousStates = NX;
#endif
    return fmi3OK;
}

/* ---- Co-Simulation ---- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return (fmi3Status)core_unsupported(INST, "fmi3EnterStepMode", S_ANY, FOR_CS, ST_ERROR,
                                        "event mode is not used in Co-Simulation (hasEventMode = false)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return (fmi3Status)core_unsupported(INST, "fmi3GetOutputDerivatives", S_STEP | S_TERMINATED | S_ERROR, FOR_CS,
                                        ST_ERROR, "not provided (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    const char *function = "fmi3DoStep";
    Instance *inst = INST;
    int status;
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(S_STEP, FOR_CS)
    REQUIRE_NOT_NULL(eventHandlingNeeded)
    REQUIRE_NOT_NULL(terminateSimulation)
    REQUIRE_NOT_NULL(earlyReturn)
    REQUIRE_NOT_NULL(lastSuccessfulTime)
    status = core_do_step(inst, function, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
    *lastSuccessfulTime = inst->s.time;
    return (fmi3Status)status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return (fmi3Status)NOT_PROVIDED(fmi3ActivateModelPartition, "Scheduled Execution is not provided");
}
