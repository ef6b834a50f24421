/*
 * ebplan planner as an FMI 2.0 Co-Simulation slave.
 *
 * The numerics are those of controller/planner/kernel.c (compiled into the same binary): every
 * fmi2DoStep is exactly one ebp_step. The tables the kernel reads (path table, Phi_j, Gamma_j,
 * optional full-dynamics tables) and the default settings are exported by fmu/build.py into
 * resources/ and loaded at fmi2Instantiate from fmuResourceLocation (a file:// URI). The keys of
 * resources/params.txt and the tables are those of ebp_params_keys.h, generated from
 * controller/planner/layout.py: the loader accepts exactly those keys, each once.
 *
 * Timing: doStep(t_k, h) with h == dt (the period the lifted system was discretized at) reads the
 * budget input at t_k, computes the setpoint of tick k from z_k (and a prediction every
 * predict_every ticks) and advances z to z_{k+1}; the outputs at t_{k+1} are that setpoint, as
 * Planner.step() writes planner.out. A step h = n dt runs n ticks on the same inputs (the budget
 * is then n ticks old at the last of them); the outputs are those of the last tick, energy_step
 * the model energy of all n. A step that is not a whole number of ticks is rejected with
 * fmi2Error and a log message naming h, dt and the nearest valid steps: the lifted system only
 * exists at dt (canHandleVariableCommunicationStepSize is false for that reason).
 *
 * The optimal timing (ebp_params.timing = EBP_TIMING_OPTIMAL, controller/planner/timing.c in the
 * same binary): every tick of a doStep is one ebt_step; the cold plan is made at fmi2ExitInitializationMode with
 * the budget input of that moment (a budget below the least energy under policy refuse: fmi2Error).
 *
 * Plain C99. Allocation only at instantiation (through the host's allocateMemory).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "kernel.h"
#include "timing.h"
#include "ebp_params_keys.h"
#include "ebplan_fmu_config.h"

typedef enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED, M_ERROR } fmu_mode;

typedef struct {
    /* host */
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory alloc;
    fmi2CallbackFreeMemory dealloc;
    fmi2ComponentEnvironment env;
    char name[128];
    int logging_on;
    fmu_mode mode;
    /* tables (owned), one per table field of ebp_params */
    struct {
#define TABLE_PTR(member, resource, count) double *member;
        EBP_PARAMS_TABLES(TABLE_PTR, p) EBP_PARAMS_OPTIONAL_TABLES(TABLE_PTR, p)
#undef TABLE_PTR
    } tab;
    /* settings: p is active, p_default as loaded from resources */
    ebp_params p, p_default;
    double v0, v0_default, budget_default;
    /* inputs */
    double budget, v_override;
    fmi2Boolean v_reset;
    /* kernel state and output */
    ebp_state st;
    ebp_output out;
    double pred_J, pred_e, pred_dJ;
    double energy_step; /* model energy of the ticks of the last doStep */
    int32_t pred_m;
    int32_t last_status;
    double time, start_time;
    /* the optimal timing: re-planner, follower and their workspaces (allocated at instantiation) */
    ebt_planner tpl;
    ebt_follower tfo;
    double *twork, *tfwork;
    int64_t twork_n, tfwork_n;
} fmu_instance;

static int optimal(const fmu_instance *c) { return c->p.timing == EBP_TIMING_OPTIMAL; }

/* ---- logging -------------------------------------------------------------------------- */

static void logf_(fmu_instance *c, fmi2Status status, const char *category, const char *fmt, ...) {
    char msg[512];
    va_list ap;
    if (!c || !c->logger) return;
    if (status == fmi2OK && !c->logging_on) return; /* info only when logging is on */
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->logger(c->env, c->name, status, category, "%s", msg);
}

#define LOG_ERROR(c, ...) logf_((c), fmi2Error, "logStatusError", __VA_ARGS__)
#define LOG_WARN(c, ...) logf_((c), fmi2Warning, "logStatusWarning", __VA_ARGS__)
#define LOG_INFO(c, ...) logf_((c), fmi2OK, "logInfo", __VA_ARGS__)

/* ---- resources ------------------------------------------------------------------------ */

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

/* Reads resources/<name> of exactly count doubles (native little-endian float64). */
static double *load_f64(fmu_instance *c, const char *dir, const char *name, size_t count) {
    char file[4096 + 64];
    FILE *fh;
    long size;
    double *buf;
    snprintf(file, sizeof file, "%s/%s", dir, name);
    fh = fopen(file, "rb");
    if (!fh) { LOG_ERROR(c, "cannot open resource %s", file); return NULL; }
    if (fseek(fh, 0, SEEK_END) != 0 || (size = ftell(fh)) < 0 || fseek(fh, 0, SEEK_SET) != 0) {
        fclose(fh);
        LOG_ERROR(c, "cannot size resource %s", file);
        return NULL;
    }
    if ((size_t)size != count * sizeof(double)) {
        fclose(fh);
        LOG_ERROR(c, "resource %s has %ld bytes, expected %lu", file, size,
                  (unsigned long)(count * sizeof(double)));
        return NULL;
    }
    buf = (double *)c->alloc(count ? count : 1, sizeof(double));
    if (!buf) { fclose(fh); LOG_ERROR(c, "out of memory loading %s", file); return NULL; }
    if (fread(buf, sizeof(double), count, fh) != count) {
        fclose(fh);
        c->dealloc(buf);
        LOG_ERROR(c, "short read on %s", file);
        return NULL;
    }
    fclose(fh);
    return buf;
}

/* The keys of params.txt, in the order of ebp_params_keys.h: the block's, then the instance's. */
enum { N_KEYS = EBP_PARAMS_KEY_COUNT + EBP_FMU_META_KEY_COUNT };
#define KEY_IS_INT_int32_t 1
#define KEY_IS_INT_double 0
static const struct { const char *name; int is_int; } KEYS[N_KEYS] = {
#define KEY_ENTRY(key, member, ctype) {key, KEY_IS_INT_##ctype},
    EBP_PARAMS_KEYS(KEY_ENTRY) EBP_FMU_META_KEYS(KEY_ENTRY)
#undef KEY_ENTRY
};

static int key_index(const char *key) {
    int k;
    for (k = 0; k < N_KEYS; ++k)
        if (strcmp(key, KEYS[k].name) == 0) return k;
    return -1;
}

/* Parses val as the key's type (a decimal int32, or any strtod double such as a C99 hex float). */
static int parse_value(int k, const char *val, double *out) {
    char *end = NULL;
    if (KEYS[k].is_int) {
        const long i = strtol(val, &end, 10);
        if (end == val || *end != '\0' || i < INT32_MIN || i > INT32_MAX) return -1;
        *out = (double)i;
    } else {
        *out = strtod(val, &end);
        if (end == val || *end != '\0') return -1;
    }
    return 0;
}

/* Reads params.txt into the block p and meta: every key exactly once, no other key. */
static int read_params(fmu_instance *c, const char *file, ebp_params *p, ebp_fmu_meta *meta) {
    char line[512], key[128], val[256], unknown[128] = "";
    double values[N_KEYS];
    int seen[N_KEYS] = {0};
    int lineno = 0, unknown_line = 0, k, rest;
    FILE *fh = fopen(file, "r");
    if (!fh) { LOG_ERROR(c, "cannot open resource %s", file); return -1; }
    while (fgets(line, sizeof line, fh)) {
        ++lineno;
        if (line[0] == '#' || line[0] == '\n' || line[0] == '\r') continue;
        rest = 0;
        if (sscanf(line, "%127s %255s %n", key, val, &rest) != 2 || line[rest] != '\0') {
            fclose(fh);
            LOG_ERROR(c, "%s:%d: not a `key value` line", file, lineno);
            return -1;
        }
        if ((k = key_index(key)) < 0) {
            if (!unknown_line) { snprintf(unknown, sizeof unknown, "%s", key); unknown_line = lineno; }
            continue;
        }
        if (seen[k]) {
            fclose(fh);
            LOG_ERROR(c, "%s:%d: key %s given twice", file, lineno, key);
            return -1;
        }
        if (parse_value(k, val, &values[k]) != 0) {
            fclose(fh);
            LOG_ERROR(c, "%s:%d: cannot parse value %s of %s (%s)", file, lineno, val, key,
                      KEYS[k].is_int ? "int32" : "double");
            return -1;
        }
        seen[k] = 1;
    }
    fclose(fh);
    k = key_index("kernel_version"); /* first: a params.txt of another kernel has other keys */
    if (seen[k] && values[k] != (double)EBP_KERNEL_VERSION) {
        LOG_ERROR(c, "%s: kernel_version %g does not match the compiled kernel %d", file, values[k],
                  EBP_KERNEL_VERSION);
        return -1;
    }
    if (unknown_line) {
        LOG_ERROR(c, "%s:%d: unknown key %s (not a key of kernel version %d, see docs/kernel-abi.md)", file,
                  unknown_line, unknown, EBP_KERNEL_VERSION);
        return -1;
    }
    for (k = 0; k < N_KEYS; ++k) {
        if (!seen[k]) {
            LOG_ERROR(c, "%s: missing key %s", file, KEYS[k].name);
            return -1;
        }
    }
    k = 0;
#define ASSIGN(key, member, ctype) p->member = (ctype)values[k++];
    EBP_PARAMS_KEYS(ASSIGN)
#undef ASSIGN
#define ASSIGN(key, member, ctype) meta->member = (ctype)values[k++];
    EBP_FMU_META_KEYS(ASSIGN)
#undef ASSIGN
    return 0;
}

static int load_resources(fmu_instance *c, const char *dir) {
    char file[4096 + 64];
    const uint16_t one = 1;
    ebp_fmu_meta meta;
    ebp_params *p = &c->p_default;
    memset(p, 0, sizeof *p);
    memset(&meta, 0, sizeof meta);
    snprintf(file, sizeof file, "%s/params.txt", dir);
    if (read_params(c, file, p, &meta) != 0) return -1;
    if (meta.little_endian != 1 || *(const uint8_t *)&one != 1) {
        LOG_ERROR(c, "%s: the tables are little-endian float64 and so must be this host", file);
        return -1;
    }
    c->v0_default = meta.v0;
    c->budget_default = meta.budget;
    if (p->dim != EBP_FMU_DIM || p->dim < 1 || p->dim > EBP_MAX_DIM || p->grid_n < 2 || p->horizon_max < 1) {
        LOG_ERROR(c, "params.txt: inconsistent sizes (dim %d, FMU built for %d, grid %d, horizon %d)",
                  (int)p->dim, EBP_FMU_DIM, (int)p->grid_n, (int)p->horizon_max);
        return -1;
    }
    /* each table of exactly the size its layout rule gives (e.g. dyn: grid_n x EBP_DYN_ROWS x dim) */
#define LOAD(member, resource, count) \
    if (!(c->tab.member = load_f64(c, dir, resource, count))) return -1; \
    p->member = c->tab.member;
    EBP_PARAMS_TABLES(LOAD, p)
#undef LOAD
#define LOAD_OPTIONAL(member, resource, count) \
    if (meta.has_##member && !(c->tab.member = load_f64(c, dir, resource, count))) return -1; \
    p->member = c->tab.member;
    EBP_PARAMS_OPTIONAL_TABLES(LOAD_OPTIONAL, p)
#undef LOAD_OPTIONAL
    if (ebp_check_params(p) != 0) {
        LOG_ERROR(c, "the exported parameter block is rejected by ebp_check_params");
        return -1;
    }
    return 0;
}

static void free_tables(fmu_instance *c) {
    if (c->twork) c->dealloc(c->twork);
    if (c->tfwork) c->dealloc(c->tfwork);
    c->twork = c->tfwork = NULL;
#define FREE_TABLE(member, resource, count) \
    if (c->tab.member) c->dealloc(c->tab.member); \
    c->tab.member = NULL;
    EBP_PARAMS_TABLES(FREE_TABLE, p) EBP_PARAMS_OPTIONAL_TABLES(FREE_TABLE, p)
#undef FREE_TABLE
}

/* ---- state ---------------------------------------------------------------------------- */

static double clamp_v(const ebp_params *p, double v) {
    return v < p->v_min ? p->v_min : (v > p->v_max ? p->v_max : v);
}

static double finite_or(double x, double fallback) { return isfinite(x) ? x : fallback; }

static void set_defaults(fmu_instance *c) {
    c->p = c->p_default;
    c->v0 = c->v0_default;
    c->budget = c->budget_default;
    c->v_override = c->v0_default;
    c->v_reset = fmi2False;
    memset(&c->st, 0, sizeof c->st);
    memset(&c->out, 0, sizeof c->out);
    c->pred_J = c->pred_e = c->pred_dJ = 0.0;
    c->pred_m = 0;
    c->last_status = 0;
    c->time = c->start_time = 0.0;
}

/* Outputs before the first step: the setpoint at rest at z0 (no prediction yet). */
static void initial_outputs(fmu_instance *c) {
    double fp[EBP_MAX_DIM], fpp[EBP_MAX_DIM];
    int32_t i;
    const double s = c->st.z[0] < 0.0 ? 0.0 : c->st.z[0];
    ebp_path_eval(&c->p, s, c->out.q, fp, fpp);
    for (i = 0; i < c->p.dim; ++i) {
        c->out.qd[i] = fp[i] * c->st.z[1];
        c->out.qdd[i] = fpp[i] * c->st.z[1] * c->st.z[1] + fp[i] * c->st.z[2];
        c->out.q[i] = finite_or(c->out.q[i], 0.0);
    }
    c->out.s = c->st.z[0];
    c->out.sd = c->st.z[1];
    c->out.sdd = c->st.z[2];
    c->out.v = c->st.v;
    c->out.energy_tick = 0.0;
    c->energy_step = 0.0;
    c->out.status = EBP_OK;
    c->out.flags = 0;
}

/* ---- common functions ----------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    fmu_instance *c;
    char dir[4096];
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    c = (fmu_instance *)functions->allocateMemory(1, sizeof(fmu_instance));
    if (!c) return NULL;
    memset(c, 0, sizeof *c);
    c->logger = functions->logger;
    c->alloc = functions->allocateMemory;
    c->dealloc = functions->freeMemory;
    c->env = functions->componentEnvironment;
    c->logging_on = loggingOn ? 1 : 0;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : "ebplan");
    if (fmuType != fmi2CoSimulation) {
        LOG_ERROR(c, "this FMU supports Co-Simulation only");
        goto fail;
    }
    if (!fmuGUID || strcmp(fmuGUID, EBP_FMU_GUID) != 0) {
        LOG_ERROR(c, "GUID mismatch: got %s, this binary is %s", fmuGUID ? fmuGUID : "(null)",
                  EBP_FMU_GUID);
        goto fail;
    }
    if (uri_to_path(fmuResourceLocation, dir, sizeof dir) != 0) {
        LOG_ERROR(c, "unsupported fmuResourceLocation %s (need a file:// URI)",
                  fmuResourceLocation ? fmuResourceLocation : "(null)");
        goto fail;
    }
    if (load_resources(c, dir) != 0) goto fail;
    if (c->p_default.timing == EBP_TIMING_OPTIMAL) {
        c->twork_n = ebt_work_doubles(&c->p_default);
        c->tfwork_n = ebt_follower_doubles(&c->p_default);
        c->twork = (double *)c->alloc((size_t)(c->twork_n > 0 ? c->twork_n : 1), sizeof(double));
        c->tfwork = (double *)c->alloc((size_t)(c->tfwork_n > 0 ? c->tfwork_n : 1), sizeof(double));
        if (!c->twork || !c->tfwork || c->twork_n <= 0 || c->tfwork_n <= 0) {
            LOG_ERROR(c, "optimal timing: no workspace (%ld + %ld doubles)", (long)c->twork_n, (long)c->tfwork_n);
            goto fail;
        }
    }
    set_defaults(c);
    c->mode = M_INSTANTIATED;
    LOG_INFO(c, "instantiated: dim %d, grid %d, horizon %d, dt %g", (int)c->p.dim, (int)c->p.grid_n,
             (int)c->p.horizon_max, c->p.dt);
    return c;
fail:
    free_tables(c);
    functions->freeMemory(c);
    return NULL;
}

void fmi2FreeInstance(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    fmi2CallbackFreeMemory dealloc;
    if (!c) return;
    dealloc = c->dealloc;
    free_tables(c);
    dealloc(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!c) return fmi2Error;
    if (c->mode != M_INSTANTIATED) {
        LOG_ERROR(c, "fmi2SetupExperiment is only allowed after fmi2Instantiate");
        return fmi2Error;
    }
    c->start_time = c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!c) return fmi2Error;
    if (c->mode != M_INSTANTIATED) {
        LOG_ERROR(c, "fmi2EnterInitializationMode is only allowed after fmi2Instantiate");
        return fmi2Error;
    }
    c->mode = M_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    const double z0[3] = {0.0, 0.0, 0.0};
    if (!c) return fmi2Error;
    if (c->mode != M_INIT) {
        LOG_ERROR(c, "fmi2ExitInitializationMode outside initialization mode");
        return fmi2Error;
    }
    if (ebp_check_params(&c->p) != 0) {
        LOG_ERROR(c, "inconsistent parameters (mu > 0 finite, v_min < v_max finite, predict_every >= 1, "
                     "armijo_sigma in (0, 1), armijo_delta >= 0, enums in range)");
        c->mode = M_ERROR;
        return fmi2Error;
    }
    if (!isfinite(c->v0) || ebp_reset(&c->p, &c->st, z0, clamp_v(&c->p, c->v0)) != 0) {
        LOG_ERROR(c, "v0 must be finite, got %g", c->v0);
        c->mode = M_ERROR;
        return fmi2Error;
    }
    if (optimal(c)) {
        ebt_result res;
        int32_t rc = ebt_init(&c->p, &c->tpl, c->twork, c->twork_n);
        if (rc == 0) rc = ebt_follower_init(&c->p, &c->tfo, c->tfwork, c->tfwork_n);
        if (rc == 0) rc = ebt_reset(&c->p, &c->tpl, &c->tfo, c->budget, &res);
        if (rc < 0) {
            if (rc == EBT_ERR_SHORT)
                LOG_ERROR(c, "optimal timing: the budget %g is below the least energy the path needs within the "
                             "limits, %g (policy refuse)", c->budget, res.energy_least);
            else
                LOG_ERROR(c, "optimal timing: the cold plan failed (status %d)", (int)rc);
            c->mode = M_ERROR;
            return fmi2Error;
        }
    }
    initial_outputs(c);
    c->mode = M_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!c) return fmi2Error;
    if (c->mode != M_STEP && c->mode != M_ERROR) {
        LOG_ERROR(c, "fmi2Terminate outside step mode");
        return fmi2Error;
    }
    c->mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (!c) return fmi2Error;
    set_defaults(c);
    c->mode = M_INSTANTIATED;
    return fmi2OK;
}

/* ---- get / set ------------------------------------------------------------------------ */

static int vr_block(fmi2ValueReference vr, fmi2ValueReference base, int32_t dim) {
    return vr >= base && vr < base + (fmi2ValueReference)dim ? (int)(vr - base) : -1;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!c) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        double x;
        int i;
        switch (vr[k]) {
        case VR_MU: x = c->p.mu; break;
        case VR_V_MIN: x = c->p.v_min; break;
        case VR_V_MAX: x = c->p.v_max; break;
        case VR_V0: x = c->v0; break;
        case VR_ARMIJO_DELTA: x = c->p.armijo_delta; break;
        case VR_ARMIJO_SIGMA: x = c->p.armijo_sigma; break;
        case VR_DT: x = c->p.dt; break;
        case VR_BUDGET: x = c->budget; break;
        case VR_V_OVERRIDE: x = c->v_override; break;
        case VR_S: x = c->out.s; break;
        case VR_SD: x = c->out.sd; break;
        case VR_SDD: x = c->out.sdd; break;
        case VR_V: x = c->out.v; break;
        case VR_ERROR: x = c->pred_e; break;
        case VR_PREDICTED_ENERGY: x = c->pred_J; break;
        case VR_DJ_DV: x = c->pred_dJ; break;
        case VR_ENERGY_TICK: x = c->out.energy_tick; break;
        case VR_ENERGY_STEP: x = c->energy_step; break;
        default:
            if ((i = vr_block(vr[k], VR_Q_BASE, c->p.dim)) >= 0) x = c->out.q[i];
            else if ((i = vr_block(vr[k], VR_QD_BASE, c->p.dim)) >= 0) x = c->out.qd[i];
            else if ((i = vr_block(vr[k], VR_QDD_BASE, c->p.dim)) >= 0) x = c->out.qdd[i];
            else { LOG_ERROR(c, "fmi2GetReal: unknown value reference %u", (unsigned)vr[k]); return fmi2Error; }
        }
        value[k] = x;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!c) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        switch (vr[k]) {
        case VR_UPDATE_RULE: value[k] = c->p.update_rule; break;
        case VR_ENERGY_SUM: value[k] = c->p.energy_sum; break;
        case VR_PREDICT_EVERY: value[k] = c->p.predict_every; break;
        case VR_DERIVATIVE: value[k] = c->p.derivative; break;
        case VR_ARMIJO_MAX_BACKTRACKS: value[k] = c->p.armijo_max_backtracks; break;
        case VR_STRIDE_NODES: value[k] = c->p.stride_nodes; break;
        case VR_DIM: value[k] = c->p.dim; break;
        case VR_STATUS: value[k] = c->out.status; break;
        case VR_FLAGS: value[k] = c->out.flags; break;
        case VR_HORIZON: value[k] = c->pred_m; break;
        case VR_TICK: value[k] = (fmi2Integer)(optimal(c) ? c->tfo.tick : c->st.tick); break;
        default: LOG_ERROR(c, "fmi2GetInteger: unknown value reference %u", (unsigned)vr[k]); return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    size_t k;
    if (!c) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        switch (vr[k]) {
        case VR_ARMIJO: value[k] = c->p.armijo ? fmi2True : fmi2False; break;
        case VR_V_RESET: value[k] = c->v_reset; break;
        case VR_FINISHED: value[k] = (optimal(c) ? c->tfo.finished : c->st.finished) ? fmi2True : fmi2False; break;
        default: LOG_ERROR(c, "fmi2GetBoolean: unknown value reference %u", (unsigned)vr[k]); return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)vr;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(c, "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
}

/* Parameters may be set before initialization; tunable ones also between steps, where the new
 * block must pass ebp_check_params or nothing changes. */
static int settable_param(fmu_instance *c, fmi2ValueReference vr, int tunable) {
    if (c->mode == M_INSTANTIATED || c->mode == M_INIT) return 1;
    if (c->mode == M_STEP && tunable) return 1;
    LOG_ERROR(c, "value reference %u cannot be set in this state", (unsigned)vr);
    return 0;
}

static fmi2Status commit_params(fmu_instance *c, const ebp_params *backup, const char *fn) {
    if (c->mode == M_STEP && ebp_check_params(&c->p) != 0) {
        c->p = *backup;
        LOG_ERROR(c, "%s: the new parameter values are inconsistent; kept the previous ones", fn);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    ebp_params backup;
    size_t k;
    if (!c) return fmi2Error;
    backup = c->p;
    for (k = 0; k < nvr; ++k) {
        const double x = value[k];
        switch (vr[k]) {
        case VR_MU: if (!settable_param(c, vr[k], 1)) goto bad; c->p.mu = x; break;
        case VR_V_MIN: if (!settable_param(c, vr[k], 1)) goto bad; c->p.v_min = x; break;
        case VR_V_MAX: if (!settable_param(c, vr[k], 1)) goto bad; c->p.v_max = x; break;
        case VR_ARMIJO_DELTA: if (!settable_param(c, vr[k], 1)) goto bad; c->p.armijo_delta = x; break;
        case VR_ARMIJO_SIGMA: if (!settable_param(c, vr[k], 1)) goto bad; c->p.armijo_sigma = x; break;
        case VR_V0: if (!settable_param(c, vr[k], 0)) goto bad; c->v0 = x; break;
        case VR_BUDGET: c->budget = x; break; /* checked by the kernel: NaN/negative -> status -1 */
        case VR_V_OVERRIDE: c->v_override = x; break;
        default:
            LOG_ERROR(c, "fmi2SetReal: value reference %u is not settable", (unsigned)vr[k]);
            goto bad;
        }
    }
    return commit_params(c, &backup, "fmi2SetReal");
bad:
    c->p = backup;
    return fmi2Error;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    ebp_params backup;
    size_t k;
    if (!c) return fmi2Error;
    backup = c->p;
    for (k = 0; k < nvr; ++k) {
        const fmi2Integer x = value[k];
        if (!settable_param(c, vr[k], 1)) goto bad;
        switch (vr[k]) {
        case VR_UPDATE_RULE:
            if (x != EBP_UPDATE_FIXED_GAIN && x != EBP_UPDATE_NEWTON) {
                LOG_ERROR(c, "update_rule must be 0 (fixed-gain) or 1 (newton), got %d", (int)x);
                goto bad;
            }
            c->p.update_rule = x;
            break;
        case VR_ENERGY_SUM:
            if (x != EBP_SUM_PER_SAMPLE && x != EBP_SUM_INTEGRAL) {
                LOG_ERROR(c, "energy_sum must be 0 (per-sample) or 1 (integral), got %d", (int)x);
                goto bad;
            }
            c->p.energy_sum = x;
            break;
        case VR_DERIVATIVE:
            if (x != EBP_DERIV_TOTAL && x != EBP_DERIV_FIXED_HORIZON) {
                LOG_ERROR(c, "derivative must be 0 (total) or 1 (fixed-horizon), got %d", (int)x);
                goto bad;
            }
            c->p.derivative = x;
            break;
        case VR_PREDICT_EVERY: c->p.predict_every = x; break;
        case VR_ARMIJO_MAX_BACKTRACKS: c->p.armijo_max_backtracks = x; break;
        case VR_STRIDE_NODES: c->p.stride_nodes = x; break;
        default:
            LOG_ERROR(c, "fmi2SetInteger: value reference %u is not settable", (unsigned)vr[k]);
            goto bad;
        }
    }
    if (c->mode != M_STEP && (c->p.predict_every < 1 || c->p.stride_nodes < 0 || c->p.armijo_max_backtracks < 0)) {
        LOG_ERROR(c, "fmi2SetInteger: predict_every >= 1, stride_nodes >= 0, armijo_max_backtracks >= 0");
        goto bad;
    }
    return commit_params(c, &backup, "fmi2SetInteger");
bad:
    c->p = backup;
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    ebp_params backup;
    size_t k;
    if (!c) return fmi2Error;
    backup = c->p;
    for (k = 0; k < nvr; ++k) {
        switch (vr[k]) {
        case VR_ARMIJO: if (!settable_param(c, vr[k], 1)) goto bad; c->p.armijo = value[k] ? 1 : 0; break;
        case VR_V_RESET: c->v_reset = value[k] ? fmi2True : fmi2False; break;
        default:
            LOG_ERROR(c, "fmi2SetBoolean: value reference %u is not settable", (unsigned)vr[k]);
            goto bad;
        }
    }
    return commit_params(c, &backup, "fmi2SetBoolean");
bad:
    c->p = backup;
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    fmu_instance *c = (fmu_instance *)comp;
    (void)vr;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(c, "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

/* ---- unsupported optional features (capability flags are false) ----------------------- */

static fmi2Status unsupported(fmi2Component comp, const char *fn) {
    fmu_instance *c = (fmu_instance *)comp;
    if (c) LOG_ERROR(c, "%s is not supported by this FMU", fn);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b; (void)n; (void)s; return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

/* ---- stepping ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    fmu_instance *c = (fmu_instance *)comp;
    const double h = communicationStepSize, dt = c ? c->p.dt : 0.0;
    fmi2Status ret = fmi2OK;
    int32_t rc, n, k;
    double ticks;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (c->mode != M_STEP) {
        LOG_ERROR(c, "fmi2DoStep outside step mode");
        return fmi2Error;
    }
    ticks = isfinite(h) && h > 0.0 ? floor(h / dt + 0.5) : 0.0;
    /* a whole number of ticks, to the rounding of h = t_next - t of a master's time grid */
    if (!(ticks >= 1.0 && ticks <= 2147483647.0 && fabs(h - ticks * dt) <= 1e-6 * dt)) {
        const double below = floor(h / dt) * dt, above = ceil(h / dt) * dt;
        LOG_ERROR(c, "fmi2DoStep(t = %.9g s): communication step %.17g s is not a whole number of control "
                     "ticks of dt = %.17g s (%.6g ticks); the planner runs only at dt: use a step of n*dt, "
                     "e.g. %.9g s or %.9g s (fmpy: --output-interval)", currentCommunicationPoint, h, dt,
                  h / dt, below > 0.0 ? below : dt, above > 0.0 ? above : dt);
        return fmi2Error;
    }
    n = (int32_t)ticks;
    if (c->v_reset) {
        if (isfinite(c->v_override)) {
            c->st.v = clamp_v(&c->p, c->v_override);
        } else {
            LOG_WARN(c, "t = %g: v_reset with a non-finite v_override ignored", currentCommunicationPoint);
            ret = fmi2Warning;
        }
    }
    c->energy_step = 0.0;
    for (k = 0; k < n; ++k) {
        rc = optimal(c) ? ebt_step(&c->p, &c->tpl, &c->tfo, c->budget, &c->out)
                        : ebp_step(&c->p, &c->st, c->budget, &c->out);
        if (rc == EBP_PREDICTED) {
            c->pred_J = finite_or(c->out.pred.J, 0.0);
            c->pred_e = finite_or(c->out.pred.e, 0.0);
            c->pred_dJ = finite_or(c->out.pred.dJ, 0.0);
            c->pred_m = c->out.pred.m;
        }
        if (rc >= 0) c->energy_step += c->out.energy_tick;
        if (rc < 0 && rc != c->last_status)
            LOG_WARN(c, "t = %g: planner status %d (budget %g); holding a safe setpoint",
                     currentCommunicationPoint + k * dt, (int)rc, c->budget);
        c->last_status = rc;
    }
    c->time = currentCommunicationPoint + h;
    return ret;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard; /* doStep is synchronous: there is never a pending step */
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    fmu_instance *c = (fmu_instance *)comp;
    if (c && s == fmi2LastSuccessfulTime && value) { *value = c->time; return fmi2OK; }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    fmu_instance *c = (fmu_instance *)comp;
    if (c && s == fmi2Terminated && value) {
        *value = (optimal(c) ? c->tfo.finished : c->st.finished) ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}
