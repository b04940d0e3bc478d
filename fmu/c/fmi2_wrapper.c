/* Generic FMI 2.0 wrapper (Model Exchange and Co-Simulation) around CasADi-generated
 * model functions. Hand-written once; knows no physics.
 *
 * It owns: the FMI 2.0 state machine, argument checks, logging, value storage,
 * FMU state save/restore/serialization, directional derivatives and the
 * Co-Simulation solver (fixed-step RK4 with equal sub-steps).
 *
 * The model supplies, through the generated model_config.h (from the Python
 * variable table) and model_functions.c (CasADi's code generator):
 *   model_ode(x, u, p) -> dx, model_outputs(x, u, p) -> y,
 *   model_jacobian(x, u, p) -> d[dx; y]/d[x; u] (dense, column-major),
 *   model_validity(x, p) -> v (v > 0: the state is physical, e.g. det M > 0).
 */

#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_config.h"
#include "model_functions.h"

/* ---- states of the FMI 2.0 state machine, as bits ---- */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,
    S_EVENT = 1 << 2,
    S_CONTINUOUS = 1 << 3,
    S_STEP_COMPLETE = 1 << 4,
    S_TERMINATED = 1 << 5,
    S_ERROR = 1 << 6
};
#define S_ANY (S_INSTANTIATED | S_INIT | S_EVENT | S_CONTINUOUS | S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
#define S_RUNNING (S_INIT | S_EVENT | S_CONTINUOUS | S_STEP_COMPLETE)
#define S_READABLE (S_RUNNING | S_TERMINATED | S_ERROR)

#define SNAPSHOT_MAGIC 0x53524653u /* "SRFS" */
#define SNAPSHOT_VERSION 1u
#define TIME_TOLERANCE 1e-9

/* What an FMU state captures: everything that determines the future. */
typedef struct {
    uint32_t magic;
    uint32_t version;
    uint32_t size;
    int32_t machine_state;
    double time;
    double x[NX];
    double u[NU];
    double p[NP];
} Snapshot;

typedef struct {
    Snapshot s;
    double dx[NX];
    double y[NY];
    int dirty_dx; /* dx out of date */
    int dirty_y;  /* y out of date */
    fmi2Type type;
    char *name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging_on;
    double jac[JAC_ROWS * JAC_COLS];
    const casadi_real *arg[CASADI_SZ_ARG];
    casadi_real *res[CASADI_SZ_RES];
    casadi_int iw[CASADI_SZ_IW + 1];
    casadi_real w[CASADI_SZ_W + 1];
} Instance;

/* ---- logging ---- */

static void log_message(Instance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    char buffer[512], escaped[1024];
    size_t i, j;
    va_list args;
    if (!inst || !inst->cb.logger) return;
    if (status == fmi2OK && !inst->logging_on) return; /* errors are always reported */
    va_start(args, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, args);
    va_end(args);
    /* Pass the message as the format itself, '%' doubled, so that loggers that cannot read
     * variadic arguments (e.g. Python ctypes callbacks) receive the whole text too. */
    for (i = 0, j = 0; buffer[i] && j + 2 < sizeof escaped; i++) {
        if (buffer[i] == '%') escaped[j++] = '%';
        escaped[j++] = buffer[i];
    }
    escaped[j] = '\0';
    inst->cb.logger(inst->cb.componentEnvironment, inst->name ? inst->name : "?", status, category, escaped);
}

#define LOG_ERROR(inst, ...) log_message((inst), fmi2Error, "logStatusError", __VA_ARGS__)
#define LOG_DISCARD(inst, ...) log_message((inst), fmi2Discard, "logStatusDiscard", __VA_ARGS__)

/* Entry check of every function taking an instance: non-NULL, right interface, allowed state. */
static fmi2Status enter(Instance *inst, const char *function, int allowed, int needs_type, fmi2Type type) {
    if (!inst) return fmi2Error; /* nowhere to log to */
    if (needs_type && inst->type != type) {
        LOG_ERROR(inst, "%s: not available for a %s instance", function,
                  inst->type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
        return fmi2Error;
    }
    if (!(inst->s.machine_state & allowed)) {
        LOG_ERROR(inst, "%s: not allowed in the current state (state bit 0x%x)", function,
                  (unsigned)inst->s.machine_state);
        return fmi2Error;
    }
    log_message(inst, fmi2OK, "logCalls", "%s", function);
    return fmi2OK;
}

#define ENTER(function, allowed)                                                             \
    Instance *inst = (Instance *)c;                                                          \
    if (enter(inst, function, (allowed), 0, fmi2ModelExchange) != fmi2OK) return fmi2Error;
#define ENTER_ME(function, allowed)                                                          \
    Instance *inst = (Instance *)c;                                                          \
    if (enter(inst, function, (allowed), 1, fmi2ModelExchange) != fmi2OK) return fmi2Error;
#define ENTER_CS(function, allowed)                                                          \
    Instance *inst = (Instance *)c;                                                          \
    if (enter(inst, function, (allowed), 1, fmi2CoSimulation) != fmi2OK) return fmi2Error;
#define REQUIRE_NOT_NULL(function, pointer)                                                  \
    if (!(pointer)) {                                                                        \
        LOG_ERROR(inst, "%s: argument '%s' must not be NULL", function, #pointer);           \
        return fmi2Error;                                                                    \
    }
#define REQUIRE_SIZE(function, given, expected)                                              \
    if ((given) != (expected)) {                                                             \
        LOG_ERROR(inst, "%s: %s is %lu, expected %lu", function, #given,                     \
                  (unsigned long)(given), (unsigned long)(expected));                        \
        return fmi2Error;                                                                    \
    }

/* ---- model evaluation ---- */

static int call_model(Instance *inst, int (*f)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int),
                      const double *x, const double *u, double *out) {
    inst->arg[0] = x;
    inst->arg[1] = u;
    inst->arg[2] = inst->s.p;
    inst->res[0] = out;
    return f(inst->arg, inst->res, inst->iw, inst->w, 0);
}

static int all_finite(const double *v, size_t n) {
    size_t i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

static fmi2Status check_validity(Instance *inst, const char *function, const double *x) {
    double validity = 0.0;
    inst->arg[0] = x;
    inst->arg[1] = inst->s.p;
    inst->res[0] = &validity;
    if (model_validity(inst->arg, inst->res, inst->iw, inst->w, 0) != 0 || !(validity > 0.0)) {
        LOG_DISCARD(inst, "%s: non-physical state at t = %g: model validity (det M) = %g", function, inst->s.time,
                    validity);
        return fmi2Discard;
    }
    return fmi2OK;
}

/* Derivatives at (x, u) into dx; fmi2Discard with a message when non-finite. */
static fmi2Status derivatives_at(Instance *inst, const char *function, const double *x, const double *u, double *dx) {
    if (call_model(inst, model_ode, x, u, dx) != 0 || !all_finite(dx, NX)) {
        LOG_DISCARD(inst, "%s: derivatives are not finite at t = %g", function, inst->s.time);
        return fmi2Discard;
    }
    return fmi2OK;
}

static void mark_dirty(Instance *inst) { inst->dirty_dx = inst->dirty_y = 1; }

/* Bring dx (and, with outputs, y) up to date with the current state, inputs and parameters. */
static fmi2Status update(Instance *inst, const char *function, int outputs) {
    fmi2Status status;
    if (inst->dirty_dx && inst->dirty_y) { /* the state changed: is it physical? */
        if ((status = check_validity(inst, function, inst->s.x)) != fmi2OK) return status;
    }
    if (inst->dirty_dx && !outputs) {
        if ((status = derivatives_at(inst, function, inst->s.x, inst->s.u, inst->dx)) != fmi2OK) return status;
        inst->dirty_dx = 0;
    }
    if (inst->dirty_y && outputs) {
        if (call_model(inst, model_outputs, inst->s.x, inst->s.u, inst->y) != 0 || !all_finite(inst->y, NY)) {
            LOG_DISCARD(inst, "%s: outputs are not finite at t = %g", function, inst->s.time);
            return fmi2Discard;
        }
        inst->dirty_y = 0;
    }
    return fmi2OK;
}

static void set_start_values(Instance *inst) {
    memcpy(inst->s.x, START_X, sizeof inst->s.x);
    memcpy(inst->s.u, START_U, sizeof inst->s.u);
    memcpy(inst->s.p, START_P, sizeof inst->s.p);
    inst->s.time = 0.0;
    mark_dirty(inst);
}

/* ---- inquiry, instantiation, setup ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    ENTER("fmi2SetDebugLogging", S_ANY)
    if (nCategories > 0 && !categories) {
        LOG_ERROR(inst, "fmi2SetDebugLogging: argument 'categories' must not be NULL");
        return fmi2Error;
    }
    for (i = 0; i < nCategories; i++) {
        if (!categories[i] || (strcmp(categories[i], "logCalls") && strcmp(categories[i], "logStatusError") &&
                               strcmp(categories[i], "logStatusDiscard"))) {
            LOG_ERROR(inst, "fmi2SetDebugLogging: unknown log category '%s'", categories[i] ? categories[i] : "NULL");
            return fmi2Error;
        }
    }
    inst->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    Instance report; /* for logging before the instance exists */
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    memset(&report, 0, sizeof report);
    report.cb = *functions;
    report.name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !instanceName[0]) {
        LOG_ERROR(&report, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        LOG_ERROR(&report, "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        LOG_ERROR(&report, "fmi2Instantiate: wrong GUID '%s', expected '%s'", fmuGUID ? fmuGUID : "NULL",
                  INSTANTIATION_TOKEN);
        return NULL;
    }
    inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (!inst) return NULL;
    memset(inst, 0, sizeof *inst);
    inst->name = (char *)functions->allocateMemory(strlen(instanceName) + 1, 1);
    if (!inst->name) {
        functions->freeMemory(inst);
        return NULL;
    }
    strcpy(inst->name, instanceName);
    inst->cb = *functions;
    inst->type = fmuType;
    inst->logging_on = loggingOn;
    inst->s.magic = SNAPSHOT_MAGIC;
    inst->s.version = SNAPSHOT_VERSION;
    inst->s.size = (uint32_t)sizeof(Snapshot);
    inst->s.machine_state = S_INSTANTIATED;
    set_start_values(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return;
    inst->cb.freeMemory(inst->name);
    inst->cb.freeMemory(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER("fmi2SetupExperiment", S_INSTANTIATED)
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime) || (stopTimeDefined && (!isfinite(stopTime) || stopTime < startTime))) {
        LOG_ERROR(inst, "fmi2SetupExperiment: invalid time interval [%g, %g]", startTime, stopTime);
        return fmi2Error;
    }
    inst->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER("fmi2EnterInitializationMode", S_INSTANTIATED)
    inst->s.machine_state = S_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    fmi2Status status;
    ENTER("fmi2ExitInitializationMode", S_INIT)
    mark_dirty(inst);
    status = update(inst, "fmi2ExitInitializationMode", 0);
    if (status == fmi2OK) status = update(inst, "fmi2ExitInitializationMode", 1);
    if (status != fmi2OK) {
        LOG_ERROR(inst, "fmi2ExitInitializationMode: the initial state is not valid");
        return fmi2Error;
    }
    inst->s.machine_state = inst->type == fmi2ModelExchange ? S_EVENT : S_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER("fmi2Terminate", S_EVENT | S_CONTINUOUS | S_STEP_COMPLETE | S_ERROR)
    inst->s.machine_state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER("fmi2Reset", S_ANY)
    set_start_values(inst);
    inst->s.machine_state = S_INSTANTIATED;
    return fmi2OK;
}

/* ---- getting and setting values ---- */

static fmi2Status check_vrs(Instance *inst, const char *function, const fmi2ValueReference vr[], size_t nvr,
                            const void *values) {
    size_t i;
    if (nvr == 0) return fmi2OK;
    REQUIRE_NOT_NULL(function, vr)
    REQUIRE_NOT_NULL(function, values)
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARIABLES) {
            LOG_ERROR(inst, "%s: unknown value reference %u", function, (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    fmi2Status status;
    ENTER("fmi2GetReal", S_READABLE)
    if (check_vrs(inst, "fmi2GetReal", vr, nvr, value) != fmi2OK) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const int kind = VAR_KIND[vr[i]], index = VAR_INDEX[vr[i]];
        if (kind == KIND_DERIVATIVE || kind == KIND_OUTPUT) {
            status = update(inst, "fmi2GetReal", kind == KIND_OUTPUT);
            if (status != fmi2OK) return status;
        }
        switch (kind) {
        case KIND_STATE: value[i] = inst->s.x[index]; break;
        case KIND_DERIVATIVE: value[i] = inst->dx[index]; break;
        case KIND_INPUT: value[i] = inst->s.u[index]; break;
        case KIND_PARAMETER: value[i] = inst->s.p[index]; break;
        default: value[i] = inst->y[index]; break;
        }
    }
    return fmi2OK;
}

/* May variable vr be set now? States and fixed parameters before initialization ends,
 * the tunable ones also in event mode (ME) or between steps (CS), inputs whenever running. */
static int settable(const Instance *inst, fmi2ValueReference vr) {
    const int state = inst->s.machine_state, kind = VAR_KIND[vr];
    if (kind == KIND_INPUT) return state & (S_INSTANTIATED | S_RUNNING);
    if (kind == KIND_STATE) return state & (S_INSTANTIATED | S_INIT);
    if (kind == KIND_PARAMETER) {
        if (state & (S_INSTANTIATED | S_INIT)) return 1;
        return VAR_TUNABLE[vr] && (state & (S_EVENT | S_STEP_COMPLETE));
    }
    return 0; /* derivatives and outputs are calculated */
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i;
    ENTER("fmi2SetReal", S_INSTANTIATED | S_RUNNING)
    if (check_vrs(inst, "fmi2SetReal", vr, nvr, value) != fmi2OK) return fmi2Error;
    /* Check every value first, so that a rejected call changes nothing. */
    for (i = 0; i < nvr; i++) {
        const char *name = VAR_NAME[vr[i]];
        if (!settable(inst, vr[i])) {
            LOG_ERROR(inst, "fmi2SetReal: variable '%s' (vr %u) cannot be set in the current state", name,
                      (unsigned)vr[i]);
            return fmi2Error;
        }
        if (!isfinite(value[i])) {
            LOG_ERROR(inst, "fmi2SetReal: variable '%s': %g is not finite", name, value[i]);
            return fmi2Error;
        }
        if ((VAR_MINIMUM[vr[i]] == MINIMUM_POSITIVE && !(value[i] > 0.0)) ||
            (VAR_MINIMUM[vr[i]] == MINIMUM_NON_NEGATIVE && !(value[i] >= 0.0))) {
            LOG_ERROR(inst, "fmi2SetReal: variable '%s': %g is out of range; allowed: %s", name, value[i],
                      VAR_MINIMUM[vr[i]] == MINIMUM_POSITIVE ? "> 0" : ">= 0");
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; i++) {
        const int index = VAR_INDEX[vr[i]];
        switch (VAR_KIND[vr[i]]) {
        case KIND_STATE: inst->s.x[index] = value[i]; break;
        case KIND_INPUT: inst->s.u[index] = value[i]; break;
        default: inst->s.p[index] = value[i]; break;
        }
    }
    if (nvr) mark_dirty(inst);
    return fmi2OK;
}

/* The model has only Real variables: any reference to another type is unknown. */
#define NO_VARIABLES_OF_TYPE(function, type_name, value_type, const_)                                        \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const_ value_type value[]) { \
        ENTER(#function, S_INSTANTIATED | S_READABLE)                                                       \
        (void)value;                                                                                         \
        if (nvr == 0) return fmi2OK;                                                                         \
        REQUIRE_NOT_NULL(#function, vr)                                                                      \
        LOG_ERROR(inst, "%s: unknown value reference %u (the model has no %s variables)", #function,         \
                  (unsigned)vr[0], type_name);                                                               \
        return fmi2Error;                                                                                    \
    }

NO_VARIABLES_OF_TYPE(fmi2GetInteger, "Integer", fmi2Integer, )
NO_VARIABLES_OF_TYPE(fmi2GetBoolean, "Boolean", fmi2Boolean, )
NO_VARIABLES_OF_TYPE(fmi2GetString, "String", fmi2String, )
NO_VARIABLES_OF_TYPE(fmi2SetInteger, "Integer", fmi2Integer, const)
NO_VARIABLES_OF_TYPE(fmi2SetBoolean, "Boolean", fmi2Boolean, const)
NO_VARIABLES_OF_TYPE(fmi2SetString, "String", fmi2String, const)

/* ---- FMU state ---- */

static int snapshot_valid(const Snapshot *s) {
    return s->magic == SNAPSHOT_MAGIC && s->version == SNAPSHOT_VERSION && s->size == sizeof(Snapshot) &&
           (s->machine_state & S_ANY) && !(s->machine_state & ~S_ANY) && isfinite(s->time) &&
           all_finite(s->x, NX) && all_finite(s->u, NU) && all_finite(s->p, NP);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Snapshot *s;
    ENTER("fmi2GetFMUstate", S_ANY)
    REQUIRE_NOT_NULL("fmi2GetFMUstate", FMUstate)
    s = (Snapshot *)*FMUstate;
    if (s && s->magic != SNAPSHOT_MAGIC) {
        LOG_ERROR(inst, "fmi2GetFMUstate: *FMUstate is not an FMU state of this model");
        return fmi2Error;
    }
    if (!s) {
        s = (Snapshot *)inst->cb.allocateMemory(1, sizeof(Snapshot));
        if (!s) {
            LOG_ERROR(inst, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    *s = inst->s;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    const Snapshot *s = (const Snapshot *)FMUstate;
    ENTER("fmi2SetFMUstate", S_ANY)
    REQUIRE_NOT_NULL("fmi2SetFMUstate", FMUstate)
    if (!snapshot_valid(s)) {
        LOG_ERROR(inst, "fmi2SetFMUstate: FMUstate is not a valid FMU state of this model");
        return fmi2Error;
    }
    inst->s = *s;
    mark_dirty(inst);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER("fmi2FreeFMUstate", S_ANY)
    REQUIRE_NOT_NULL("fmi2FreeFMUstate", FMUstate)
    if (*FMUstate) {
        ((Snapshot *)*FMUstate)->magic = 0; /* a second free is then detected */
        inst->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", S_ANY)
    REQUIRE_NOT_NULL("fmi2SerializedFMUstateSize", FMUstate)
    REQUIRE_NOT_NULL("fmi2SerializedFMUstateSize", size)
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ENTER("fmi2SerializeFMUstate", S_ANY)
    REQUIRE_NOT_NULL("fmi2SerializeFMUstate", FMUstate)
    REQUIRE_NOT_NULL("fmi2SerializeFMUstate", serializedState)
    REQUIRE_SIZE("fmi2SerializeFMUstate", size, sizeof(Snapshot))
    if (!snapshot_valid((const Snapshot *)FMUstate)) {
        LOG_ERROR(inst, "fmi2SerializeFMUstate: FMUstate is not a valid FMU state of this model");
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Snapshot copy;
    ENTER("fmi2DeSerializeFMUstate", S_ANY)
    REQUIRE_NOT_NULL("fmi2DeSerializeFMUstate", serializedState)
    REQUIRE_NOT_NULL("fmi2DeSerializeFMUstate", FMUstate)
    REQUIRE_SIZE("fmi2DeSerializeFMUstate", size, sizeof(Snapshot))
    memcpy(&copy, serializedState, sizeof copy);
    if (!snapshot_valid(&copy)) {
        LOG_ERROR(inst, "fmi2DeSerializeFMUstate: the bytes are not a serialized state of this model");
        return fmi2Error;
    }
    if (*FMUstate && ((Snapshot *)*FMUstate)->magic != SNAPSHOT_MAGIC) {
        LOG_ERROR(inst, "fmi2DeSerializeFMUstate: *FMUstate is not an FMU state of this model");
        return fmi2Error;
    }
    if (!*FMUstate) {
        *FMUstate = inst->cb.allocateMemory(1, sizeof(Snapshot));
        if (!*FMUstate) {
            LOG_ERROR(inst, "fmi2DeSerializeFMUstate: out of memory");
            return fmi2Error;
        }
    }
    memcpy(*FMUstate, &copy, sizeof copy);
    return fmi2OK;
}

/* ---- directional derivatives: rows are derivatives and outputs, columns states and inputs ---- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    size_t i, j;
    ENTER("fmi2GetDirectionalDerivative", S_READABLE)
    if (nUnknown == 0) return fmi2OK;
    REQUIRE_NOT_NULL("fmi2GetDirectionalDerivative", vUnknown_ref)
    REQUIRE_NOT_NULL("fmi2GetDirectionalDerivative", dvUnknown)
    if (nKnown > 0) {
        REQUIRE_NOT_NULL("fmi2GetDirectionalDerivative", vKnown_ref)
        REQUIRE_NOT_NULL("fmi2GetDirectionalDerivative", dvKnown)
    }
    for (i = 0; i < nUnknown; i++) {
        const fmi2ValueReference v = vUnknown_ref[i];
        if (v >= N_VARIABLES || (VAR_KIND[v] != KIND_DERIVATIVE && VAR_KIND[v] != KIND_OUTPUT)) {
            LOG_ERROR(inst, "fmi2GetDirectionalDerivative: value reference %u is not a derivative or output",
                      (unsigned)v);
            return fmi2Error;
        }
    }
    for (j = 0; j < nKnown; j++) {
        const fmi2ValueReference v = vKnown_ref[j];
        if (v >= N_VARIABLES || (VAR_KIND[v] != KIND_STATE && VAR_KIND[v] != KIND_INPUT)) {
            LOG_ERROR(inst, "fmi2GetDirectionalDerivative: value reference %u is not a state or input", (unsigned)v);
            return fmi2Error;
        }
        if (!isfinite(dvKnown[j])) {
            LOG_ERROR(inst, "fmi2GetDirectionalDerivative: seed %g is not finite", dvKnown[j]);
            return fmi2Error;
        }
    }
    if (update(inst, "fmi2GetDirectionalDerivative", 0) != fmi2OK) return fmi2Discard;
    if (call_model(inst, model_jacobian, inst->s.x, inst->s.u, inst->jac) != 0 ||
        !all_finite(inst->jac, JAC_ROWS * JAC_COLS)) {
        LOG_DISCARD(inst, "fmi2GetDirectionalDerivative: the Jacobian is not finite");
        return fmi2Discard;
    }
    for (i = 0; i < nUnknown; i++) {
        const fmi2ValueReference v = vUnknown_ref[i];
        const int row = VAR_KIND[v] == KIND_DERIVATIVE ? VAR_INDEX[v] : NX + VAR_INDEX[v];
        double sum = 0.0;
        for (j = 0; j < nKnown; j++) {
            const fmi2ValueReference k = vKnown_ref[j];
            const int col = VAR_KIND[k] == KIND_STATE ? VAR_INDEX[k] : NX + VAR_INDEX[k];
            sum += inst->jac[row + col * JAC_ROWS] * dvKnown[j];
        }
        dvUnknown[i] = sum;
    }
    return fmi2OK;
}

/* ---- Model Exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENTER_ME("fmi2EnterEventMode", S_EVENT | S_CONTINUOUS)
    inst->s.machine_state = S_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    ENTER_ME("fmi2NewDiscreteStates", S_EVENT)
    REQUIRE_NOT_NULL("fmi2NewDiscreteStates", eventInfo)
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ENTER_ME("fmi2EnterContinuousTimeMode", S_EVENT)
    inst->s.machine_state = S_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    ENTER_ME("fmi2CompletedIntegratorStep", S_CONTINUOUS)
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE_NOT_NULL("fmi2CompletedIntegratorStep", enterEventMode)
    REQUIRE_NOT_NULL("fmi2CompletedIntegratorStep", terminateSimulation)
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ENTER_ME("fmi2SetTime", S_EVENT | S_CONTINUOUS)
    if (!isfinite(time)) {
        LOG_ERROR(inst, "fmi2SetTime: time %g is not finite", time);
        return fmi2Error;
    }
    inst->s.time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ENTER_ME("fmi2SetContinuousStates", S_CONTINUOUS)
    REQUIRE_NOT_NULL("fmi2SetContinuousStates", x)
    REQUIRE_SIZE("fmi2SetContinuousStates", nx, NX)
    if (!all_finite(x, NX)) {
        LOG_ERROR(inst, "fmi2SetContinuousStates: the states are not all finite");
        return fmi2Error;
    }
    memcpy(inst->s.x, x, sizeof inst->s.x);
    mark_dirty(inst);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    fmi2Status status;
    ENTER_ME("fmi2GetDerivatives", S_INIT | S_EVENT | S_CONTINUOUS | S_TERMINATED | S_ERROR)
    REQUIRE_NOT_NULL("fmi2GetDerivatives", derivatives)
    REQUIRE_SIZE("fmi2GetDerivatives", nx, NX)
    status = update(inst, "fmi2GetDerivatives", 0);
    if (status != fmi2OK) return status;
    memcpy(derivatives, inst->dx, sizeof inst->dx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ENTER_ME("fmi2GetEventIndicators", S_INIT | S_EVENT | S_CONTINUOUS | S_TERMINATED | S_ERROR)
    (void)eventIndicators;
    REQUIRE_SIZE("fmi2GetEventIndicators", ni, 0)
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENTER_ME("fmi2GetContinuousStates", S_INIT | S_EVENT | S_CONTINUOUS | S_TERMINATED | S_ERROR)
    REQUIRE_NOT_NULL("fmi2GetContinuousStates", x)
    REQUIRE_SIZE("fmi2GetContinuousStates", nx, NX)
    memcpy(x, inst->s.x, sizeof inst->s.x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    size_t i;
    ENTER_ME("fmi2GetNominalsOfContinuousStates", S_ANY)
    REQUIRE_NOT_NULL("fmi2GetNominalsOfContinuousStates", x_nominal)
    REQUIRE_SIZE("fmi2GetNominalsOfContinuousStates", nx, NX)
    for (i = 0; i < NX; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ---- Co-Simulation: fixed-step RK4, input held over the step ---- */

static fmi2Status rk4_step(Instance *inst, double h, double *x) {
    double k1[NX], k2[NX], k3[NX], k4[NX], xt[NX];
    int i;
    fmi2Status status;
    /* Physical at the step's start; the stages' states are checked for finite derivatives. */
    if ((status = check_validity(inst, "fmi2DoStep", x)) != fmi2OK) return status;
    if ((status = derivatives_at(inst, "fmi2DoStep", x, inst->s.u, k1)) != fmi2OK) return status;
    for (i = 0; i < NX; i++) xt[i] = x[i] + 0.5 * h * k1[i];
    if ((status = derivatives_at(inst, "fmi2DoStep", xt, inst->s.u, k2)) != fmi2OK) return status;
    for (i = 0; i < NX; i++) xt[i] = x[i] + 0.5 * h * k2[i];
    if ((status = derivatives_at(inst, "fmi2DoStep", xt, inst->s.u, k3)) != fmi2OK) return status;
    for (i = 0; i < NX; i++) xt[i] = x[i] + h * k3[i];
    if ((status = derivatives_at(inst, "fmi2DoStep", xt, inst->s.u, k4)) != fmi2OK) return status;
    for (i = 0; i < NX; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    double x[NX];
    double sub_step;
    long n, k;
    fmi2Status status;
    ENTER_CS("fmi2DoStep", S_STEP_COMPLETE)
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize) || !isfinite(currentCommunicationPoint)) {
        LOG_ERROR(inst, "fmi2DoStep: communication step size %g is not a positive finite number",
                  communicationStepSize);
        return fmi2Error;
    }
    if (fabs(currentCommunicationPoint - inst->s.time) > TIME_TOLERANCE * fmax(1.0, fabs(inst->s.time))) {
        LOG_ERROR(inst, "fmi2DoStep: communication point %.17g does not match the FMU's time %.17g",
                  currentCommunicationPoint, inst->s.time);
        return fmi2Error;
    }
    {
        const double steps = ceil(communicationStepSize / inst->s.p[SOLVER_STEP_INDEX] - 1e-9);
        if (!(steps <= 1e6)) {
            LOG_ERROR(inst, "fmi2DoStep: step %g needs more than 1e6 internal steps of %g s", communicationStepSize,
                      inst->s.p[SOLVER_STEP_INDEX]);
            return fmi2Error;
        }
        n = steps < 1.0 ? 1 : (long)steps;
    }
    sub_step = communicationStepSize / (double)n;
    memcpy(x, inst->s.x, sizeof x);
    for (k = 0; k < n; k++) {
        status = rk4_step(inst, sub_step, x);
        if (status == fmi2OK && !all_finite(x, NX)) {
            LOG_DISCARD(inst, "fmi2DoStep: the state became non-finite");
            status = fmi2Discard;
        }
        if (status != fmi2OK) return status; /* the FMU keeps its state at the communication point */
    }
    memcpy(inst->s.x, x, sizeof x);
    inst->s.time = currentCommunicationPoint + communicationStepSize;
    mark_dirty(inst); /* derivatives and outputs follow on demand */
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER_CS("fmi2CancelStep", S_STEP_COMPLETE)
    LOG_ERROR(inst, "fmi2CancelStep: doStep always completes synchronously; nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ENTER_CS("fmi2SetRealInputDerivatives", S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
    (void)vr; (void)nvr; (void)order; (void)value;
    LOG_ERROR(inst, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ENTER_CS("fmi2GetRealOutputDerivatives", S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
    (void)vr; (void)nvr; (void)order; (void)value;
    LOG_ERROR(inst, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ENTER_CS("fmi2GetStatus", S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
    (void)s; (void)value;
    LOG_DISCARD(inst, "fmi2GetStatus: no asynchronous step is pending");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ENTER_CS("fmi2GetRealStatus", S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
    REQUIRE_NOT_NULL("fmi2GetRealStatus", value)
    if (s != fmi2LastSuccessfulTime) {
        LOG_DISCARD(inst, "fmi2GetRealStatus: status kind %d is not available", (int)s);
        return fmi2Discard;
    }
    *value = inst->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    ENTER_CS("fmi2GetIntegerStatus", S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
    (void)s; (void)value;
    LOG_DISCARD(inst, "fmi2GetIntegerStatus: no integer status is available");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER_CS("fmi2GetBooleanStatus", S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
    REQUIRE_NOT_NULL("fmi2GetBooleanStatus", value)
    if (s != fmi2Terminated) {
        LOG_DISCARD(inst, "fmi2GetBooleanStatus: status kind %d is not available", (int)s);
        return fmi2Discard;
    }
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    ENTER_CS("fmi2GetStringStatus", S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
    (void)s; (void)value;
    LOG_DISCARD(inst, "fmi2GetStringStatus: no string status is available");
    return fmi2Discard;
}
