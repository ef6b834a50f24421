/*
 * The planner FMU's model (FMI 2.0 Co-Simulation; the entry points are fmi2_common.c's).
 *
 * The numerics are those of controller/planner/kernel.c (compiled into the same binary): every
 * control tick of a doStep is exactly one ebp_step. The tables the kernel reads (path table,
 * Phi_j, Gamma_j, optional full-dynamics tables) and the default settings are exported by
 * fmu/build.py into resources/ and loaded at fmi2Instantiate. The keys of resources/params.txt
 * and the tables are those of ebp_params_keys.h, generated from controller/planner/layout.py: the
 * loader accepts exactly those keys, each once. The value references are fmu_variables.h's,
 * generated from the same layout (fmu/variables.py).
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
 * same binary): every tick of a doStep is one ebt_step; the cold plan is made at
 * fmi2ExitInitializationMode with the budget input of that moment (a budget below the least
 * energy under policy refuse: fmi2Error).
 *
 * Plain C99. Allocation only at instantiation (through the host's allocateMemory).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_model.h"
#include "kernel.h"
#include "timing.h"
#include "ebp_params_keys.h"

struct ModelData {
    /* tables (owned), one per table field of ebp_params */
    struct {
#define TABLE_PTR(member, resource, count) double *member;
        EBP_PARAMS_TABLES(TABLE_PTR, p) EBP_PARAMS_OPTIONAL_TABLES(TABLE_PTR, p)
#undef TABLE_PTR
    } tab;
    /* settings: p is active, p_default as loaded from resources, p_backup before a set call */
    ebp_params p, p_default, p_backup;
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
    /* the optimal timing: re-planner, follower and their workspaces (allocated at instantiation) */
    ebt_planner tpl;
    ebt_follower tfo;
    double *twork, *tfwork;
    int64_t twork_n, tfwork_n;
};

static int optimal(const ModelData *m) { return m->p.timing == EBP_TIMING_OPTIMAL; }

/* ---- resources ------------------------------------------------------------------------ */

/* Reads resources/<name> of exactly count doubles (native little-endian float64). */
static double *load_f64(ModelInstance *c, const char *dir, const char *name, size_t count) {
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
static int read_params(ModelInstance *c, const char *file, ebp_params *p, ebp_fmu_meta *meta) {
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

static int load_resources(ModelInstance *c, ModelData *m, const char *dir) {
    char file[4096 + 64];
    const uint16_t one = 1;
    ebp_fmu_meta meta;
    ebp_params *p = &m->p_default;
    memset(p, 0, sizeof *p);
    memset(&meta, 0, sizeof meta);
    snprintf(file, sizeof file, "%s/params.txt", dir);
    if (read_params(c, file, p, &meta) != 0) return -1;
    if (meta.little_endian != 1 || *(const uint8_t *)&one != 1) {
        LOG_ERROR(c, "%s: the tables are little-endian float64 and so must be this host", file);
        return -1;
    }
    m->v0_default = meta.v0;
    m->budget_default = meta.budget;
    if (p->dim != EBP_FMU_DIM || p->dim < 1 || p->dim > EBP_MAX_DIM || p->grid_n < 2 || p->horizon_max < 1) {
        LOG_ERROR(c, "params.txt: inconsistent sizes (dim %d, FMU built for %d, grid %d, horizon %d)",
                  (int)p->dim, EBP_FMU_DIM, (int)p->grid_n, (int)p->horizon_max);
        return -1;
    }
    /* each table of exactly the size its layout rule gives (e.g. dyn: grid_n x EBP_DYN_ROWS x dim) */
#define LOAD(member, resource, count) \
    if (!(m->tab.member = load_f64(c, dir, resource, count))) return -1; \
    p->member = m->tab.member;
    EBP_PARAMS_TABLES(LOAD, p)
#undef LOAD
#define LOAD_OPTIONAL(member, resource, count) \
    if (meta.has_##member && !(m->tab.member = load_f64(c, dir, resource, count))) return -1; \
    p->member = m->tab.member;
    EBP_PARAMS_OPTIONAL_TABLES(LOAD_OPTIONAL, p)
#undef LOAD_OPTIONAL
    if (ebp_check_params(p) != 0) {
        LOG_ERROR(c, "the exported parameter block is rejected by ebp_check_params");
        return -1;
    }
    return 0;
}

static void free_tables(ModelInstance *c, ModelData *m) {
    if (m->twork) c->dealloc(m->twork);
    if (m->tfwork) c->dealloc(m->tfwork);
    m->twork = m->tfwork = NULL;
#define FREE_TABLE(member, resource, count) \
    if (m->tab.member) c->dealloc(m->tab.member); \
    m->tab.member = NULL;
    EBP_PARAMS_TABLES(FREE_TABLE, p) EBP_PARAMS_OPTIONAL_TABLES(FREE_TABLE, p)
#undef FREE_TABLE
}
/* ---- state ---------------------------------------------------------------------------- */

static double clamp_v(const ebp_params *p, double v) {
    return v < p->v_min ? p->v_min : (v > p->v_max ? p->v_max : v);
}

static double finite_or(double x, double fallback) { return isfinite(x) ? x : fallback; }

void model_set_defaults(ModelInstance *c) {
    ModelData *m = c->data;
    m->p = m->p_default;
    m->v0 = m->v0_default;
    m->budget = m->budget_default;
    m->v_override = m->v0_default;
    m->v_reset = fmi2False;
    memset(&m->st, 0, sizeof m->st);
    memset(&m->out, 0, sizeof m->out);
    m->pred_J = m->pred_e = m->pred_dJ = 0.0;
    m->pred_m = 0;
    m->last_status = 0;
}

/* Outputs before the first step: the setpoint at rest at z0 (no prediction yet). */
static void initial_outputs(ModelData *m) {
    double fp[EBP_MAX_DIM], fpp[EBP_MAX_DIM];
    int32_t i;
    const double s = m->st.z[0] < 0.0 ? 0.0 : m->st.z[0];
    ebp_path_eval(&m->p, s, m->out.q, fp, fpp);
    for (i = 0; i < m->p.dim; ++i) {
        m->out.qd[i] = fp[i] * m->st.z[1];
        m->out.qdd[i] = fpp[i] * m->st.z[1] * m->st.z[1] + fp[i] * m->st.z[2];
        m->out.q[i] = finite_or(m->out.q[i], 0.0);
    }
    m->out.s = m->st.z[0];
    m->out.sd = m->st.z[1];
    m->out.sdd = m->st.z[2];
    m->out.v = m->st.v;
    m->out.energy_tick = 0.0;
    m->energy_step = 0.0;
    m->out.status = EBP_OK;
    m->out.flags = 0;
}


/* ---- instance ------------------------------------------------------------------------- */

ModelData *model_instantiate(ModelInstance *c, const char *resource_dir) {
    ModelData *m;
    if (!resource_dir) {
        LOG_ERROR(c, "no fmuResourceLocation: the planner's tables are in resources/");
        return NULL;
    }
    m = (ModelData *)c->alloc(1, sizeof(ModelData));
    if (!m) return NULL;
    memset(m, 0, sizeof *m);
    if (load_resources(c, m, resource_dir) != 0) goto fail;
    if (m->p_default.timing == EBP_TIMING_OPTIMAL) {
        m->twork_n = ebt_work_doubles(&m->p_default);
        m->tfwork_n = ebt_follower_doubles(&m->p_default);
        m->twork = (double *)c->alloc((size_t)(m->twork_n > 0 ? m->twork_n : 1), sizeof(double));
        m->tfwork = (double *)c->alloc((size_t)(m->tfwork_n > 0 ? m->tfwork_n : 1), sizeof(double));
        if (!m->twork || !m->tfwork || m->twork_n <= 0 || m->tfwork_n <= 0) {
            LOG_ERROR(c, "optimal timing: no workspace (%ld + %ld doubles)", (long)m->twork_n, (long)m->tfwork_n);
            goto fail;
        }
    }
    LOG_INFO(c, "instantiated: dim %d, grid %d, horizon %d, dt %g", (int)m->p_default.dim,
             (int)m->p_default.grid_n, (int)m->p_default.horizon_max, m->p_default.dt);
    return m;
fail:
    free_tables(c, m);
    c->dealloc(m);
    return NULL;
}

void model_free(ModelInstance *c) {
    if (!c->data) return;
    free_tables(c, c->data);
    c->dealloc(c->data);
    c->data = NULL;
}

fmi2Status model_exit_initialization(ModelInstance *c) {
    ModelData *m = c->data;
    const double z0[3] = {0.0, 0.0, 0.0};
    if (ebp_check_params(&m->p) != 0) {
        LOG_ERROR(c, "inconsistent parameters (mu > 0 finite, v_min < v_max finite, predict_every >= 1, "
                     "armijo_sigma in (0, 1), armijo_delta >= 0, enums in range)");
        return fmi2Error;
    }
    if (!isfinite(m->v0) || ebp_reset(&m->p, &m->st, z0, clamp_v(&m->p, m->v0)) != 0) {
        LOG_ERROR(c, "v0 must be finite, got %g", m->v0);
        return fmi2Error;
    }
    if (optimal(m)) {
        ebt_result res;
        int32_t rc = ebt_init(&m->p, &m->tpl, m->twork, m->twork_n);
        if (rc == 0) rc = ebt_follower_init(&m->p, &m->tfo, m->tfwork, m->tfwork_n);
        if (rc == 0) rc = ebt_reset(&m->p, &m->tpl, &m->tfo, m->budget, &res);
        if (rc < 0) {
            if (rc == EBT_ERR_SHORT)
                LOG_ERROR(c, "optimal timing: the budget %g is below the least energy the path needs within the "
                             "limits, %g (policy refuse)", m->budget, res.energy_least);
            else
                LOG_ERROR(c, "optimal timing: the cold plan failed (status %d)", (int)rc);
            return fmi2Error;
        }
    }
    initial_outputs(m);
    return fmi2OK;
}

int model_terminated(const ModelInstance *c) {
    const ModelData *m = c->data;
    return optimal(m) ? m->tfo.finished != 0 : m->st.finished != 0;
}

/* ---- get / set (the common code checked type, state and range) -------------------------- */

static int vr_block(fmi2ValueReference vr, fmi2ValueReference base, int32_t dim) {
    return vr >= base && vr < base + (fmi2ValueReference)dim ? (int)(vr - base) : -1;
}

fmi2Status model_get_real(ModelInstance *c, fmi2ValueReference vr, fmi2Real *value) {
    const ModelData *m = c->data;
    int i;
    switch (vr) {
    case VR_MU: *value = m->p.mu; break;
    case VR_V_MIN: *value = m->p.v_min; break;
    case VR_V_MAX: *value = m->p.v_max; break;
    case VR_V0: *value = m->v0; break;
    case VR_ARMIJO_DELTA: *value = m->p.armijo_delta; break;
    case VR_ARMIJO_SIGMA: *value = m->p.armijo_sigma; break;
    case VR_DT: *value = m->p.dt; break;
    case VR_BUDGET: *value = m->budget; break;
    case VR_V_OVERRIDE: *value = m->v_override; break;
    case VR_S: *value = m->out.s; break;
    case VR_SD: *value = m->out.sd; break;
    case VR_SDD: *value = m->out.sdd; break;
    case VR_V: *value = m->out.v; break;
    case VR_ERROR: *value = m->pred_e; break;
    case VR_PREDICTED_ENERGY: *value = m->pred_J; break;
    case VR_DJ_DV: *value = m->pred_dJ; break;
    case VR_ENERGY_TICK: *value = m->out.energy_tick; break;
    case VR_ENERGY_STEP: *value = m->energy_step; break;
    default:
        if ((i = vr_block(vr, VR_Q_D_BASE, m->p.dim)) >= 0) *value = m->out.q[i];
        else if ((i = vr_block(vr, VR_QD_D_BASE, m->p.dim)) >= 0) *value = m->out.qd[i];
        else if ((i = vr_block(vr, VR_QDD_D_BASE, m->p.dim)) >= 0) *value = m->out.qdd[i];
        else {
            LOG_ERROR(c, "fmi2GetReal: unknown value reference %u", (unsigned)vr);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status model_get_integer(ModelInstance *c, fmi2ValueReference vr, fmi2Integer *value) {
    const ModelData *m = c->data;
    switch (vr) {
    case VR_UPDATE_RULE: *value = m->p.update_rule; break;
    case VR_ENERGY_SUM: *value = m->p.energy_sum; break;
    case VR_PREDICT_EVERY: *value = m->p.predict_every; break;
    case VR_DERIVATIVE: *value = m->p.derivative; break;
    case VR_ARMIJO_MAX_BACKTRACKS: *value = m->p.armijo_max_backtracks; break;
    case VR_STRIDE_NODES: *value = m->p.stride_nodes; break;
    case VR_DIM: *value = m->p.dim; break;
    case VR_STATUS: *value = m->out.status; break;
    case VR_FLAGS: *value = m->out.flags; break;
    case VR_HORIZON: *value = m->pred_m; break;
    case VR_TICK: *value = (fmi2Integer)(optimal(m) ? m->tfo.tick : m->st.tick); break;
    default: LOG_ERROR(c, "fmi2GetInteger: unknown value reference %u", (unsigned)vr); return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status model_get_boolean(ModelInstance *c, fmi2ValueReference vr, fmi2Boolean *value) {
    const ModelData *m = c->data;
    switch (vr) {
    case VR_ARMIJO: *value = m->p.armijo ? fmi2True : fmi2False; break;
    case VR_V_RESET: *value = m->v_reset; break;
    case VR_FINISHED: *value = model_terminated(c) ? fmi2True : fmi2False; break;
    default: LOG_ERROR(c, "fmi2GetBoolean: unknown value reference %u", (unsigned)vr); return fmi2Error;
    }
    return fmi2OK;
}

/* A set call changes the parameter block as a whole: between steps the new block must pass
 * ebp_check_params, or every value of the call is undone. */
void model_begin_set(ModelInstance *c) { c->data->p_backup = c->data->p; }

fmi2Status model_end_set(ModelInstance *c, int ok, const char *function) {
    ModelData *m = c->data;
    if (ok && c->mode == MODE_STEP && ebp_check_params(&m->p) != 0) {
        LOG_ERROR(c, "%s: the new parameter values are inconsistent; kept the previous ones", function);
        ok = 0;
    }
    if (!ok) m->p = m->p_backup;
    return ok ? fmi2OK : fmi2Error;
}

fmi2Status model_set_real(ModelInstance *c, fmi2ValueReference vr, fmi2Real x) {
    ModelData *m = c->data;
    switch (vr) {
    case VR_MU: m->p.mu = x; break;
    case VR_V_MIN: m->p.v_min = x; break;
    case VR_V_MAX: m->p.v_max = x; break;
    case VR_ARMIJO_DELTA: m->p.armijo_delta = x; break;
    case VR_ARMIJO_SIGMA: m->p.armijo_sigma = x; break;
    case VR_V0: m->v0 = x; break;
    case VR_BUDGET: m->budget = x; break; /* checked by the kernel: NaN/negative -> status -1 */
    case VR_V_OVERRIDE: m->v_override = x; break;
    default: LOG_ERROR(c, "fmi2SetReal: value reference %u is not settable", (unsigned)vr); return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status model_set_integer(ModelInstance *c, fmi2ValueReference vr, fmi2Integer x) {
    ModelData *m = c->data;
    switch (vr) { /* the enumerations' ranges are their variables' min/max (fmu_variables.h) */
    case VR_UPDATE_RULE: m->p.update_rule = x; break;
    case VR_ENERGY_SUM: m->p.energy_sum = x; break;
    case VR_DERIVATIVE: m->p.derivative = x; break;
    case VR_PREDICT_EVERY: m->p.predict_every = x; break;
    case VR_ARMIJO_MAX_BACKTRACKS: m->p.armijo_max_backtracks = x; break;
    case VR_STRIDE_NODES: m->p.stride_nodes = x; break;
    default: LOG_ERROR(c, "fmi2SetInteger: value reference %u is not settable", (unsigned)vr); return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status model_set_boolean(ModelInstance *c, fmi2ValueReference vr, fmi2Boolean x) {
    ModelData *m = c->data;
    switch (vr) {
    case VR_ARMIJO: m->p.armijo = x ? 1 : 0; break;
    case VR_V_RESET: m->v_reset = x ? fmi2True : fmi2False; break;
    default: LOG_ERROR(c, "fmi2SetBoolean: value reference %u is not settable", (unsigned)vr); return fmi2Error;
    }
    return fmi2OK;
}

/* ---- stepping ------------------------------------------------------------------------- */

fmi2Status model_do_step(ModelInstance *c, double t, double h) {
    ModelData *m = c->data;
    const double dt = m->p.dt;
    fmi2Status ret = fmi2OK;
    int32_t rc, n, k;
    const double ticks = isfinite(h) && h > 0.0 ? floor(h / dt + 0.5) : 0.0;
    /* a whole number of ticks, to the rounding of h = t_next - t of a master's time grid */
    if (!(ticks >= 1.0 && ticks <= 2147483647.0 && fabs(h - ticks * dt) <= 1e-6 * dt)) {
        const double below = floor(h / dt) * dt, above = ceil(h / dt) * dt;
        LOG_ERROR(c, "fmi2DoStep(t = %.9g s): communication step %.17g s is not a whole number of control "
                     "ticks of dt = %.17g s (%.6g ticks); the planner runs only at dt: use a step of n*dt, "
                     "e.g. %.9g s or %.9g s (fmpy: --output-interval)", t, h, dt,
                  h / dt, below > 0.0 ? below : dt, above > 0.0 ? above : dt);
        return fmi2Error;
    }
    n = (int32_t)ticks;
    if (m->v_reset) {
        if (isfinite(m->v_override)) {
            m->st.v = clamp_v(&m->p, m->v_override);
        } else {
            LOG_WARN(c, "t = %g: v_reset with a non-finite v_override ignored", t);
            ret = fmi2Warning;
        }
    }
    m->energy_step = 0.0;
    for (k = 0; k < n; ++k) {
        rc = optimal(m) ? ebt_step(&m->p, &m->tpl, &m->tfo, m->budget, &m->out)
                        : ebp_step(&m->p, &m->st, m->budget, &m->out);
        if (rc == EBP_PREDICTED) {
            m->pred_J = finite_or(m->out.pred.J, 0.0);
            m->pred_e = finite_or(m->out.pred.e, 0.0);
            m->pred_dJ = finite_or(m->out.pred.dJ, 0.0);
            m->pred_m = m->out.pred.m;
        }
        if (rc >= 0) m->energy_step += m->out.energy_tick;
        if (rc < 0 && rc != m->last_status)
            LOG_WARN(c, "t = %g: planner status %d (budget %g); holding a safe setpoint", t + k * dt, (int)rc,
                     m->budget);
        m->last_status = rc;
    }
    return ret;
}
