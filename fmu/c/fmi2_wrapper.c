/* The FMI 2.0 API (Model Exchange and Co-Simulation) over fmu_core.c. Hand-written once;
 * knows no physics. Each function names itself to the core, so messages name what was called. */

#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.c"

#define INST ((Instance *)c)

/* Pass each message as the format itself, '%' doubled, so that loggers that cannot read C
 * varargs (e.g. Python ctypes callbacks) receive the whole text too. */
static void emit2(const Instance *inst, int status, const char *category, const char *message) {
    fmi2CallbackFunctions cb;
    char escaped[1024];
    size_t i, j;
    memcpy(&cb, &inst->api, sizeof cb);
    if (!cb.logger) return;
    for (i = 0, j = 0; message[i] && j + 2 < sizeof escaped; i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    cb.logger(cb.componentEnvironment, inst->name ? inst->name : "?", (fmi2Status)status, category, escaped);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    return (fmi2Status)core_set_debug_logging(INST, "fmi2SetDebugLogging", loggingOn, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        Instance report;
        memset(&report, 0, sizeof report);
        report.emit = emit2;
        report.name = (char *)(instanceName ? instanceName : "?");
        memcpy(&report.api, functions, sizeof *functions);
        LOG_ERROR(&report, "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
        return NULL;
    }
    return core_instantiate("fmi2Instantiate", instanceName, fmuGUID, fmuType == fmi2CoSimulation, loggingOn, emit2,
                            functions, sizeof *functions, functions->allocateMemory, functions->freeMemory);
}

void fmi2FreeInstance(fmi2Component c) { core_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    return (fmi2Status)core_setup(INST, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return (fmi2Status)core_enter_initialization(INST, "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return (fmi2Status)core_exit_initialization(INST, "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)core_terminate(INST, "fmi2Terminate"); }
fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)core_reset(INST, "fmi2Reset"); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return (fmi2Status)core_get_real(INST, "fmi2GetReal", vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return (fmi2Status)core_set_real(INST, "fmi2SetReal", vr, nvr, value);
}

/* The model has only Real variables: any reference to another type is unknown. */
#define NO_VARIABLES_OF_TYPE(function, type_name, value_type, const_)                                        \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const_ value_type value[]) { \
        (void)value;                                                                                         \
        return (fmi2Status)core_no_variables(INST, #function, vr, nvr, type_name);                          \
    }

NO_VARIABLES_OF_TYPE(fmi2GetInteger, "Integer", fmi2Integer, )
NO_VARIABLES_OF_TYPE(fmi2GetBoolean, "Boolean", fmi2Boolean, )
NO_VARIABLES_OF_TYPE(fmi2GetString, "String", fmi2String, )
NO_VARIABLES_OF_TYPE(fmi2SetInteger, "Integer", fmi2Integer, const)
NO_VARIABLES_OF_TYPE(fmi2SetBoolean, "Boolean", fmi2Boolean, const)
NO_VARIABLES_OF_TYPE(fmi2SetString, "String", fmi2String, const)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return (fmi2Status)core_get_state(INST, "fmi2GetFMUstate", FMUstate);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    return (fmi2Status)core_set_state(INST, "fmi2SetFMUstate", FMUstate);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return (fmi2Status)core_free_state(INST, "fmi2FreeFMUstate", FMUstate);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    return (fmi2Status)core_state_size(INST, "fmi2SerializedFMUstateSize", FMUstate, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    return (fmi2Status)core_serialize(INST, "fmi2SerializeFMUstate", FMUstate, serializedState, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    return (fmi2Status)core_deserialize(INST, "fmi2DeSerializeFMUstate", serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    return (fmi2Status)core_directional_derivative(INST, "fmi2GetDirectionalDerivative", vUnknown_ref, nUnknown,
                                                   vKnown_ref, nKnown, dvKnown, dvUnknown);
}

/* ---- Model Exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return (fmi2Status)core_enter_event_mode(INST, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    const char *function = "fmi2NewDiscreteStates";
    Instance *inst = INST;
    if (core_event_update(inst, function) != ST_OK) return fmi2Error;
    REQUIRE_NOT_NULL(eventInfo)
    memset(eventInfo, 0, sizeof *eventInfo); /* nothing needed, nothing changed, no time event */
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return (fmi2Status)core_enter_continuous_time_mode(INST, "fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    const char *function = "fmi2CompletedIntegratorStep";
    Instance *inst = INST;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (core_completed_integrator_step(inst, function) != ST_OK) return fmi2Error;
    REQUIRE_NOT_NULL(enterEventMode)
    REQUIRE_NOT_NULL(terminateSimulation)
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { return (fmi2Status)core_set_time(INST, "fmi2SetTime", time); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return (fmi2Status)core_set_continuous_states(INST, "fmi2SetContinuousStates", x, nx);
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return (fmi2Status)core_get_derivatives(INST, "fmi2GetDerivatives", derivatives, nx);
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return (fmi2Status)core_get_event_indicators(INST, "fmi2GetEventIndicators", ni);
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return (fmi2Status)core_get_continuous_states(INST, "fmi2GetContinuousStates", x, nx);
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    return (fmi2Status)core_get_nominals(INST, "fmi2GetNominalsOfContinuousStates", x_nominal, nx);
}

/* ---- Co-Simulation ---- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    return (fmi2Status)core_do_step(INST, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return (fmi2Status)core_unsupported(INST, "fmi2CancelStep", S_STEP, FOR_CS, ST_ERROR,
                                        "doStep always completes synchronously; nothing to cancel");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2SetRealInputDerivatives", S_INSTANTIATED | S_INIT | S_STEP, FOR_CS,
                                        ST_ERROR, "not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetRealOutputDerivatives", S_STEP | S_TERMINATED | S_ERROR, FOR_CS,
                                        ST_ERROR, "not supported (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetStatus", S_STEP | S_TERMINATED | S_ERROR, FOR_CS, ST_DISCARD,
                                        "no asynchronous step is pending");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    const char *function = "fmi2GetRealStatus";
    Instance *inst = INST;
    ENTER(S_STEP | S_TERMINATED | S_ERROR, FOR_CS)
    REQUIRE_NOT_NULL(value)
    if (s != fmi2LastSuccessfulTime) {
        LOG_DISCARD(inst, "%s: status kind %d is not available", function, (int)s);
        return fmi2Discard;
    }
    *value = inst->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetIntegerStatus", S_STEP | S_TERMINATED | S_ERROR, FOR_CS,
                                        ST_DISCARD, "no integer status is available");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    const char *function = "fmi2GetBooleanStatus";
    Instance *inst = INST;
    ENTER(S_STEP | S_TERMINATED | S_ERROR, FOR_CS)
    REQUIRE_NOT_NULL(value)
    if (s != fmi2Terminated) {
        LOG_DISCARD(inst, "%s: status kind %d is not available", function, (int)s);
        return fmi2Discard;
    }
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return (fmi2Status)core_unsupported(INST, "fmi2GetStringStatus", S_STEP | S_TERMINATED | S_ERROR, FOR_CS,
                                        ST_DISCARD, "no string status is available");
}
