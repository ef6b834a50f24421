/*
 * Plant FMU (FMI 2.0 Co-Simulation): n independent joints, each an inertia J with viscous
 * damping b, driven by a computed-torque tracking controller
 *     tau = J (qdd_d + kp (q_d - q) + kd (qd_d - qd)) + b qd,   J qdd = tau - b qd,
 * i.e. the unit-mass double integrator of thesis §3.2 when J = 1, b = 0. The setpoint inputs are
 * held over the communication step (ZOH) and the state is integrated with RK4 substeps. The
 * output `energy` integrates sum_i |qd_i tau_i| (the work the linearized model counts, eq. 3.21).
 *
 * Value references (generated header plant_config.h): parameters J 1, b 2, kp 3, kd 4, substeps 5,
 * q0[i] 400+i; inputs q_d[i] 100+i, qd_d[i] 200+i, qdd_d[i] 300+i; outputs q[i] 500+i,
 * qd[i] 600+i, tau[i] 700+i, energy 10, power 11.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "plant_config.h"

#define N PLANT_DIM

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackFreeMemory dealloc;
    fmi2ComponentEnvironment env;
    char name[128];
    int mode; /* 0 instantiated, 1 init, 2 step, 3 terminated */
    double J, b, kp, kd;
    fmi2Integer substeps;
    double q0[N], qd_in[N], qdd_in[N], q_in[N];
    double q[N], qd[N], tau[N], energy, power, time;
} plant;

static void plog(plant *c, fmi2Status st, const char *fmt, ...) {
    char msg[256];
    va_list ap;
    if (!c->logger) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->logger(c->env, c->name, st, st == fmi2Error ? "logStatusError" : "logStatusWarning", "%s", msg);
}

static void defaults(plant *c) {
    static const double q0[N] = PLANT_Q0;
    int i;
    c->J = 1.0; c->b = 0.0; c->kp = 400.0; c->kd = 40.0; c->substeps = 10;
    for (i = 0; i < N; ++i) {
        c->q0[i] = q0[i]; c->q_in[i] = q0[i]; c->qd_in[i] = 0.0; c->qdd_in[i] = 0.0;
        c->q[i] = q0[i]; c->qd[i] = 0.0; c->tau[i] = 0.0;
    }
    c->energy = c->power = c->time = 0.0;
}

/* derivatives of (q, qd, E) with the held setpoint; writes tau and the power */
static void deriv(const plant *c, double r, const double *q, const double *qd, double *dq, double *dqd,
                  double *tau, double *power) {
    int i;
    double p = 0.0;
    for (i = 0; i < N; ++i) {
        const double qr = c->q_in[i] + c->qd_in[i] * r + 0.5 * c->qdd_in[i] * r * r;
        const double vr = c->qd_in[i] + c->qdd_in[i] * r;
        const double a = c->qdd_in[i] + c->kp * (qr - q[i]) + c->kd * (vr - qd[i]);
        tau[i] = c->J * a + c->b * qd[i];
        dq[i] = qd[i];
        dqd[i] = (tau[i] - c->b * qd[i]) / c->J;
        p += fabs(qd[i] * tau[i]);
    }
    *power = p;
}

static void rk4(plant *c, double r, double h) {
    double k1q[N], k1v[N], k2q[N], k2v[N], k3q[N], k3v[N], k4q[N], k4v[N], tq[N], tv[N], tau[N];
    double p1, p2, p3, p4;
    int i;
    deriv(c, r, c->q, c->qd, k1q, k1v, tau, &p1);
    for (i = 0; i < N; ++i) { tq[i] = c->q[i] + 0.5 * h * k1q[i]; tv[i] = c->qd[i] + 0.5 * h * k1v[i]; }
    deriv(c, r + 0.5 * h, tq, tv, k2q, k2v, tau, &p2);
    for (i = 0; i < N; ++i) { tq[i] = c->q[i] + 0.5 * h * k2q[i]; tv[i] = c->qd[i] + 0.5 * h * k2v[i]; }
    deriv(c, r + 0.5 * h, tq, tv, k3q, k3v, tau, &p3);
    for (i = 0; i < N; ++i) { tq[i] = c->q[i] + h * k3q[i]; tv[i] = c->qd[i] + h * k3v[i]; }
    deriv(c, r + h, tq, tv, k4q, k4v, tau, &p4);
    for (i = 0; i < N; ++i) {
        c->q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        c->qd[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
    }
    c->energy += h / 6.0 * (p1 + 2.0 * p2 + 2.0 * p3 + p4);
    deriv(c, r + h, c->q, c->qd, k1q, k1v, c->tau, &c->power);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats; return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *f, fmi2Boolean visible, fmi2Boolean logging) {
    plant *c;
    (void)res; (void)visible; (void)logging;
    if (!f || !f->allocateMemory || !f->freeMemory) return NULL;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, PLANT_GUID) != 0) {
        if (f->logger) f->logger(f->componentEnvironment, name, fmi2Error, "logStatusError",
                                 "%s", "co-simulation only, and the GUID must match");
        return NULL;
    }
    c = (plant *)f->allocateMemory(1, sizeof(plant));
    if (!c) return NULL;
    c->logger = f->logger;
    c->dealloc = f->freeMemory;
    c->env = f->componentEnvironment;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "plant");
    defaults(c);
    return c;
}

void fmi2FreeInstance(fmi2Component c) { if (c) ((plant *)c)->dealloc(c); }

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean td, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean sd, fmi2Real t1) {
    plant *c = (plant *)comp;
    (void)td; (void)tol; (void)sd; (void)t1;
    c->time = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { ((plant *)c)->mode = 1; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    plant *c = (plant *)comp;
    int i;
    if (!(c->J > 0.0 && isfinite(c->J) && isfinite(c->b) && isfinite(c->kp) && isfinite(c->kd)) || c->substeps < 1) {
        plog(c, fmi2Error, "need J > 0, finite b, kp, kd and substeps >= 1");
        return fmi2Error;
    }
    for (i = 0; i < N; ++i) { c->q[i] = c->q0[i]; c->qd[i] = 0.0; }
    {
        double dq[N], dqd[N];
        deriv(c, 0.0, c->q, c->qd, dq, dqd, c->tau, &c->power);
    }
    c->mode = 2;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { ((plant *)c)->mode = 3; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { defaults((plant *)c); ((plant *)c)->mode = 0; return fmi2OK; }

static int blk(fmi2ValueReference vr, fmi2ValueReference base) {
    return vr >= base && vr < base + N ? (int)(vr - base) : -1;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    plant *c = (plant *)comp;
    size_t k;
    for (k = 0; k < n; ++k) {
        int i;
        switch (vr[k]) {
        case 1: v[k] = c->J; break;
        case 2: v[k] = c->b; break;
        case 3: v[k] = c->kp; break;
        case 4: v[k] = c->kd; break;
        case 10: v[k] = c->energy; break;
        case 11: v[k] = c->power; break;
        default:
            if ((i = blk(vr[k], 100)) >= 0) v[k] = c->q_in[i];
            else if ((i = blk(vr[k], 200)) >= 0) v[k] = c->qd_in[i];
            else if ((i = blk(vr[k], 300)) >= 0) v[k] = c->qdd_in[i];
            else if ((i = blk(vr[k], 400)) >= 0) v[k] = c->q0[i];
            else if ((i = blk(vr[k], 500)) >= 0) v[k] = c->q[i];
            else if ((i = blk(vr[k], 600)) >= 0) v[k] = c->qd[i];
            else if ((i = blk(vr[k], 700)) >= 0) v[k] = c->tau[i];
            else { plog(c, fmi2Error, "fmi2GetReal: unknown value reference %u", (unsigned)vr[k]); return fmi2Error; }
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    plant *c = (plant *)comp;
    size_t k;
    for (k = 0; k < n; ++k) {
        int i;
        const int params_ok = c->mode < 2;
        if (!isfinite(v[k])) { plog(c, fmi2Error, "non-finite value for %u", (unsigned)vr[k]); return fmi2Error; }
        if (vr[k] >= 1 && vr[k] <= 4 && !params_ok) { plog(c, fmi2Error, "fixed parameter %u", (unsigned)vr[k]); return fmi2Error; }
        switch (vr[k]) {
        case 1: c->J = v[k]; break;
        case 2: c->b = v[k]; break;
        case 3: c->kp = v[k]; break;
        case 4: c->kd = v[k]; break;
        default:
            if ((i = blk(vr[k], 100)) >= 0) c->q_in[i] = v[k];
            else if ((i = blk(vr[k], 200)) >= 0) c->qd_in[i] = v[k];
            else if ((i = blk(vr[k], 300)) >= 0) c->qdd_in[i] = v[k];
            else if ((i = blk(vr[k], 400)) >= 0 && params_ok) c->q0[i] = v[k];
            else { plog(c, fmi2Error, "fmi2SetReal: %u is not settable", (unsigned)vr[k]); return fmi2Error; }
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    plant *c = (plant *)comp;
    size_t k;
    for (k = 0; k < n; ++k) {
        if (vr[k] != 5) { plog(c, fmi2Error, "fmi2GetInteger: unknown %u", (unsigned)vr[k]); return fmi2Error; }
        v[k] = c->substeps;
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    plant *c = (plant *)comp;
    size_t k;
    for (k = 0; k < n; ++k) {
        if (vr[k] != 5 || c->mode >= 2) { plog(c, fmi2Error, "fmi2SetInteger: %u not settable", (unsigned)vr[k]); return fmi2Error; }
        c->substeps = v[k];
    }
    return fmi2OK;
}
static fmi2Status none(fmi2Component c, size_t n) {
    if (n == 0) return fmi2OK;
    plog((plant *)c, fmi2Error, "this FMU has no Boolean or String variables");
    return fmi2Error;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { (void)vr; (void)v; return none(c, n); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { (void)vr; (void)v; return none(c, n); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { (void)vr; (void)v; return none(c, n); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { (void)vr; (void)v; return none(c, n); }

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    plant *c = (plant *)comp;
    int k;
    (void)noSet;
    if (c->mode != 2) { plog(c, fmi2Error, "fmi2DoStep outside step mode"); return fmi2Error; }
    if (!(h > 0.0 && isfinite(h))) { plog(c, fmi2Error, "fmi2DoStep: step %g must be positive", h); return fmi2Error; }
    for (k = 0; k < c->substeps; ++k) rk4(c, (double)k * h / c->substeps, h / c->substeps);
    c->time = t + h;
    return fmi2OK;
}

static fmi2Status unsup(fmi2Component c) { plog((plant *)c, fmi2Error, "not supported"); return fmi2Error; }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsup(c); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsup(c); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsup(c); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; return unsup(c); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)s; (void)b; (void)n; return unsup(c); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)b; (void)n; (void)s; return unsup(c); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return unsup(c);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) { (void)vr; (void)n; (void)o; (void)v; return unsup(c); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) { (void)vr; (void)n; (void)o; (void)v; return unsup(c); }
fmi2Status fmi2CancelStep(fmi2Component c) { return unsup(c); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *v) {
    if (s == fmi2LastSuccessfulTime && v) { *v = ((plant *)comp)->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
