/*
 * The FMI 2.0 Co-Simulation entry points, written once for every ebplan FMU (the layout of the
 * Modelica Reference-FMUs' fmi2Functions.c): each fmi2* function checks its instance and state,
 * does what is common to every model, and calls the model's part declared in fmu_model.h.
 * Compiled into each FMU's binary beside its model file (planner_model.c, plant_model.c) and the
 * FMU's generated fmu_variables.h.
 *
 * Setters check each value reference against the generated variable table before the model sees
 * it: its type, whether it may be set now (a fixed parameter before the step mode only, a tunable
 * parameter also between steps, an input always) and its min/max. The optional features are not
 * supported (their capability flags are false in modelDescription.xml); fmi2GetStatus has nothing
 * pending (doStep is synchronous).
 *
 * Plain C99. Memory only through the host's allocateMemory / freeMemory.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"

/* ---- the variable table ----------------------------------------------------------------- */

typedef struct {
    fmi2ValueReference vr;
    int type, causality, variability;
    const char *name;
    int has_min;
    double min;
    int has_max;
    double max;
} fmu_variable;

static const fmu_variable VARIABLES[] = {
#define FMU_VARIABLE_ENTRY(vr, type, causality, variability, name, has_min, min, has_max, max) \
    {vr, type, causality, variability, name, has_min, min, has_max, max},
    FMU_VARIABLES(FMU_VARIABLE_ENTRY)
#undef FMU_VARIABLE_ENTRY
};
enum { N_VARIABLES = sizeof VARIABLES / sizeof VARIABLES[0] };

static const fmu_variable *variable_of(fmi2ValueReference vr) {
    size_t k;
    for (k = 0; k < N_VARIABLES; ++k)
        if (VARIABLES[k].vr == vr) return &VARIABLES[k];
    return NULL;
}

static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean"};

/* ---- logging ------------------------------------------------------------------------------ */

void fmu_log(ModelInstance *c, fmi2Status status, const char *fmt, ...) {
    char msg[512];
    va_list ap;
    const char *category = status == fmi2OK ? "logInfo" : (status == fmi2Warning ? "logStatusWarning" : "logStatusError");
    if (!c || !c->logger) return;
    if (status == fmi2OK && !c->logging_on) return; /* info only when logging is on */
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->logger(c->env, c->name, status, category, "%s", msg);
}

/* ---- resources ------------------------------------------------------------------------------ */

static int hexval(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* file:///a/b%20c/ -> /a/b c/ (also file:/a, file://localhost/a and a plain path). */
static int uri_to_path(const char *uri, char *out, size_t n) {
    const char *s = uri;
    size_t k = 0;
    if (!uri) return -1;
    if (strncmp(s, "file://localhost/", 17) == 0) s += 16;
    else if (strncmp(s, "file:///", 8) == 0) s += 7;
    else if (strncmp(s, "file:/", 6) == 0) s += 5;
    else if (strncmp(s, "file:", 5) == 0) return -1;
    for (; *s; ++s) {
        char ch = *s;
        if (ch == '%' && hexval(s[1]) >= 0 && hexval(s[2]) >= 0) {
            ch = (char)(hexval(s[1]) * 16 + hexval(s[2]));
            s += 2;
        }
        if (k + 1 >= n) return -1;
        out[k++] = ch;
    }
    while (k > 1 && out[k - 1] == '/') --k;
    out[k] = '\0';
    return 0;
}

/* ---- instance and state machine --------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *c = (ModelInstance *)comp;
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance *c;
    char dir[4096];
    const char *resources = NULL;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    c = (ModelInstance *)functions->allocateMemory(1, sizeof(ModelInstance));
    if (!c) return NULL;
    memset(c, 0, sizeof *c);
    c->logger = functions->logger;
    c->alloc = functions->allocateMemory;
    c->dealloc = functions->freeMemory;
    c->env = functions->componentEnvironment;
    c->logging_on = loggingOn ? 1 : 0;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : FMU_MODEL_IDENTIFIER);
    if (fmuType != fmi2CoSimulation) {
        LOG_ERROR(c, "this FMU supports Co-Simulation only");
        goto fail;
    }
    if (!fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0) {
        LOG_ERROR(c, "GUID mismatch: got %s, this binary is %s", fmuGUID ? fmuGUID : "(null)", FMU_GUID);
        goto fail;
    }
    if (fmuResourceLocation) {
        if (uri_to_path(fmuResourceLocation, dir, sizeof dir) != 0) {
            LOG_ERROR(c, "unsupported fmuResourceLocation %s (need a file:// URI)", fmuResourceLocation);
            goto fail;
        }
        resources = dir;
    }
    c->data = model_instantiate(c, resources);
    if (!c->data) goto fail;
    model_set_defaults(c);
    c->mode = MODE_INSTANTIATED;
    return c;
fail:
    functions->freeMemory(c);
    return NULL;
}

void fmi2FreeInstance(fmi2Component comp) {
    ModelInstance *c = (ModelInstance *)comp;
    fmi2CallbackFreeMemory dealloc;
    if (!c) return;
    dealloc = c->dealloc;
    model_free(c);
    dealloc(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *c = (ModelInstance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!c) return fmi2Error;
    if (c->mode != MODE_INSTANTIATED) {
        LOG_ERROR(c, "fmi2SetupExperiment is only allowed after fmi2Instantiate");
        return fmi2Error;
    }
    c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    ModelInstance *c = (ModelInstance *)comp;
    if (!c) return fmi2Error;
    if (c->mode != MODE_INSTANTIATED) {
        LOG_ERROR(c, "fmi2EnterInitializationMode is only allowed after fmi2Instantiate");
        return fmi2Error;
    }
    c->mode = MODE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    ModelInstance *c = (ModelInstance *)comp;
    fmi2Status st;
    if (!c) return fmi2Error;
    if (c->mode != MODE_INIT) {
        LOG_ERROR(c, "fmi2ExitInitializationMode outside initialization mode");
        return fmi2Error;
    }
    st = model_exit_initialization(c);
    c->mode = st <= fmi2Warning ? MODE_STEP : MODE_ERROR;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ModelInstance *c = (ModelInstance *)comp;
    if (!c) return fmi2Error;
    if (c->mode != MODE_STEP && c->mode != MODE_ERROR) {
        LOG_ERROR(c, "fmi2Terminate outside step mode");
        return fmi2Error;
    }
    c->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    ModelInstance *c = (ModelInstance *)comp;
    if (!c) return fmi2Error;
    model_set_defaults(c);
    c->time = 0.0;
    c->mode = MODE_INSTANTIATED;
    return fmi2OK;
}

/* ---- get / set ---------------------------------------------------------------------------- */

#define GETTER(fn, ctype, model_get)                                                             \
    fmi2Status fn(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, ctype value[]) { \
        ModelInstance *c = (ModelInstance *)comp;                                                \
        size_t k;                                                                                \
        if (!c || (nvr > 0 && (!vr || !value))) return fmi2Error;                                \
        for (k = 0; k < nvr; ++k) {                                                              \
            const fmi2Status st = model_get(c, vr[k], &value[k]);                                \
            if (st > fmi2Warning) return st;                                                     \
        }                                                                                        \
        return fmi2OK;                                                                           \
    }
GETTER(fmi2GetReal, fmi2Real, model_get_real)
GETTER(fmi2GetInteger, fmi2Integer, model_get_integer)
GETTER(fmi2GetBoolean, fmi2Boolean, model_get_boolean)
#undef GETTER

/* May value reference vr be set to x now? Logs why not. */
static int settable(ModelInstance *c, fmi2ValueReference vr, int type, double x, const char *fn) {
    const fmu_variable *v = variable_of(vr);
    int now;
    if (!v) {
        LOG_ERROR(c, "%s: unknown value reference %u", fn, (unsigned)vr);
        return 0;
    }
    if (v->type != type) {
        LOG_ERROR(c, "%s: %s (value reference %u) is a %s variable", fn, v->name, (unsigned)vr, TYPE_NAMES[v->type]);
        return 0;
    }
    if (v->causality == FMU_INPUT) now = 1;
    else if (v->causality == FMU_PARAMETER && v->variability == FMU_TUNABLE)
        now = c->mode == MODE_INSTANTIATED || c->mode == MODE_INIT || c->mode == MODE_STEP;
    else if (v->causality == FMU_PARAMETER && v->variability == FMU_FIXED)
        now = c->mode == MODE_INSTANTIATED || c->mode == MODE_INIT;
    else {
        LOG_ERROR(c, "%s: %s (value reference %u) is not settable", fn, v->name, (unsigned)vr);
        return 0;
    }
    if (!now) {
        LOG_ERROR(c, "%s: %s cannot be set in this state (a fixed parameter: before fmi2ExitInitializationMode)",
                  fn, v->name);
        return 0;
    }
    if ((v->has_min && x < v->min) || (v->has_max && x > v->max)) {
        LOG_ERROR(c, "%s: %s = %.17g is outside its range [%g, %g]", fn, v->name, x, v->has_min ? v->min : -INFINITY,
                  v->has_max ? v->max : INFINITY);
        return 0;
    }
    return 1;
}

#define SETTER(fn, ctype, type, model_set)                                                              \
    fmi2Status fn(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const ctype value[]) { \
        ModelInstance *c = (ModelInstance *)comp;                                                       \
        size_t k;                                                                                       \
        if (!c || (nvr > 0 && (!vr || !value))) return fmi2Error;                                       \
        model_begin_set(c);                                                                             \
        for (k = 0; k < nvr; ++k) {                                                                     \
            if (!settable(c, vr[k], type, (double)value[k], #fn) || model_set(c, vr[k], value[k]) > fmi2Warning) { \
                model_end_set(c, 0, #fn);                                                               \
                return fmi2Error;                                                                       \
            }                                                                                           \
        }                                                                                               \
        return model_end_set(c, 1, #fn);                                                                \
    }
SETTER(fmi2SetReal, fmi2Real, FMU_REAL, model_set_real)
SETTER(fmi2SetInteger, fmi2Integer, FMU_INTEGER, model_set_integer)
SETTER(fmi2SetBoolean, fmi2Boolean, FMU_BOOLEAN, model_set_boolean)
#undef SETTER

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ModelInstance *c = (ModelInstance *)comp;
    (void)vr;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(c, "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ModelInstance *c = (ModelInstance *)comp;
    (void)vr;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(c, "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

/* ---- stepping ------------------------------------------------------------------------------ */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *c = (ModelInstance *)comp;
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (c->mode != MODE_STEP) {
        LOG_ERROR(c, "fmi2DoStep outside step mode");
        return fmi2Error;
    }
    st = model_do_step(c, currentCommunicationPoint, communicationStepSize);
    if (st <= fmi2Warning) c->time = currentCommunicationPoint + communicationStepSize;
    return st;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard; /* doStep is synchronous: there is never a pending step */
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *c = (ModelInstance *)comp;
    if (c && s == fmi2LastSuccessfulTime && value) {
        *value = c->time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    ModelInstance *c = (ModelInstance *)comp;
    if (c && s == fmi2Terminated && value) {
        *value = model_terminated(c) ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

/* ---- unsupported optional features (their capability flags are false) ------------------ */

static fmi2Status unsupported(fmi2Component comp, const char *fn) {
    ModelInstance *c = (ModelInstance *)comp;
    if (c) LOG_ERROR(c, "%s is not supported by this FMU", fn);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return unsupported(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s;
    (void)n;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s;
    (void)b;
    (void)n;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b;
    (void)n;
    (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }
