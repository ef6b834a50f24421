/*
 * ebplan optimal timing: see timing.h for the problem and the API. Plain C99, no allocation,
 * no I/O, no clock. Compiled into the same library as kernel.c (and into the FMU).
 *
 * Algorithm (REPORT.md has the derivation and the measurements behind each choice):
 *
 *   Newton on the node values b with the energy price lambda, for the Lagrangian
 *       L_lam(b) = T(b) + mu * Phi(b) + lam * W_eps(b)
 *   - Phi: log barrier of the torque / acceleration / velocity limits, handled primal-dual
 *     (a dual z_j per constraint c_j(b) >= 0 with z_j c_j = mu): curvature z_j / c_j.
 *   - W_eps: |tau| smoothed as sqrt(tau^2 + eps^2) - eps, with the sign variable
 *     y = tau / sqrt(tau^2 + eps^2) carried as an independent (dual) variable as in
 *     Chan-Golub-Mulet's primal-dual method for total variation: the curvature becomes
 *     (1 - y tau/h) / h instead of eps^2 / h^3. The plain primal Newton on the smoothed |.|
 *     stalls at the kinks (measured: 114 iterations at one fixed price, steps of 1/64); this
 *     one takes full steps.
 *   - Every term couples only b_k and b_{k+1}: the Newton matrix is tridiagonal. One
 *     factorisation, two solves (H u = -grad L, H v = grad W) give the Newton step of the KKT
 *     system of "min T s.t. W = E" in (b, lam):
 *         dlam = (gW.u + W - E) / (gW.v),   db = u - v dlam
 *     (fast path). When that does not converge within fast_iter iterations (large budget
 *     changes), a nested search takes over: inner solves at a fixed price, outer safeguarded
 *     secant on log(lam) over the monotone W(lam).
 *   - Armijo backtracking on L_lam keeps the iteration a descent method; fraction-to-boundary
 *     keeps b > 0 and the limits strictly satisfied.
 *   - Friction (viscous nu sqrt(bm), smoothed Coulomb) is not convex in b: its exact value and
 *     gradient are used, its second derivative is dropped (Gauss-Newton) so H stays positive
 *     definite; the line search on the true L keeps descent.
 *   Cost per iteration: O(N n); measured 0.11-0.13 ms at N = 1000, n = 4 (bench.py, -O2).
 */
#include "timing.h"

#include "kernel.h" /* the shared table evaluation and safe setpoint */

#include <math.h>
#include <stddef.h>
#include <string.h>
#ifdef EBT_DEBUG
#include <stdio.h>
#define DBG(...) fprintf(stderr, __VA_ARGS__)
#else
#define DBG(...) ((void)0)
#endif

#define DEF(x, d) ((x) > 0 ? (x) : (d))
/* the parameter block of the current call (every entry point sets pl->params) */
#define P(pl) ((const ebp_params *)(pl)->params)
/* price range of the search before a budget is declared short, relative to the last price
 * that met its budget (the least energy is reported at this price) */
#define SEARCH_CAP 1e4
/* decrement (relative to T) at which a fixed-price solve of the price search is done */
#ifndef INNER_TOL
#define INNER_TOL 1e-9
#endif
static int is_lim(double x) { return x > 0.0 && isfinite(x); }

/* fraction of the segments' limits within which a stale plan is joined when the planner also plans
 * the follower's profile at the nodes (the join's own nodes are not planned: room for them;
 * measured on the tetis drop rows: 0.99 left 1.002 of the torque limit at the joins, 0.98 none) */
#ifndef SPLICE_FRAC_NODES
#define SPLICE_FRAC_NODES 0.98
#endif

/* segments before the end in which no re-plan starts when the planner plans the follower's profile
 * (node rows): the follower finishes the plan it has, planned to rest within the limits; a re-plan
 * there starts from a state the previous profile reaches with its piecewise-linear sdd, which the
 * partial first segment's constant sdd need not (measured: 1.005 of the torque limit at s = 0.997
 * on the tetis 1.5x drop row with 1.5 segments, within the limit with 4) */
#ifndef END_SEGMENTS_NODES
#define END_SEGMENTS_NODES 4.0
#endif

/* intervals over which the follower joins a newly loaded plan (its first midpoints) */
#ifndef SPLICE_INTERVALS
#define SPLICE_INTERVALS 8
#endif

/* phases of an anytime re-plan (ebt_planner.phase) */
enum { PH_NONE = 0, PH_FAST = 1, PH_SEARCH = 2, PH_SHORT_CHECK = 3, PH_PACE = 4, PH_STOP_SEARCH = 5, PH_HOLD = 6 };

/* ------------------------------------------------------------------ table sampling */
/* The path and dynamic tables are evaluated by kernel.c's cubic Hermite code (one
 * implementation for both timings, the FMU compiles the same files). */
static double path_slope(const ebp_params *p, double s, int32_t i) {
    ebp_hermite_basis hb;
    ebp_hermite_basis_at(p->grid_n, s, &hb, 0);
    return ebp_hermite(p->path, EBP_PATH_COLUMNS, p->dim, &hb, 1, i, NULL);
}

typedef struct {
    double fp, fpp, m, c, g, nu;
} sample_t;

static void sample(const ebp_params *p, double s, int32_t i, sample_t *o) {
    const int32_t n = p->dim;
    ebp_hermite_basis hb;
    ebp_hermite_basis_at(p->grid_n, s, &hb, 0);
    o->fp = ebp_hermite(p->path, EBP_PATH_COLUMNS, n, &hb, 1, i, NULL);
    o->fpp = ebp_hermite(p->path, EBP_PATH_COLUMNS, n, &hb, 2, i, NULL);
    if (p->dyn) {
        o->m = ebp_hermite(p->dyn, EBP_DYN_ROWS, n, &hb, 0, i, NULL);
        o->c = ebp_hermite(p->dyn, EBP_DYN_ROWS, n, &hb, 2, i, NULL);
        o->g = ebp_hermite(p->dyn, EBP_DYN_ROWS, n, &hb, 4, i, NULL);
        o->nu = ebp_hermite(p->dyn, EBP_DYN_ROWS, n, &hb, 6, i, NULL);
    } else {
        o->m = o->c = o->g = o->nu = 0.0;
    }
}

/* Segment coefficients of joint i at midpoint s with length ds (the grid's and the partial
 * first segment's share this code). */
static void seg_coef(const ebp_params *p, double s, double ds, int32_t i, double *al, double *be,
                     double *ga, double *nu, double *fp, double *fpp, double *wa, double *wl,
                     double *lal, double *lbe, double *lga, double *lnu) {
    sample_t q;
    double m, c, g, v;
    sample(p, s, i, &q);
    *fp = q.fp;
    *fpp = q.fpp;
    if (p->energy_model == EBP_ENERGY_LINEARIZED) {
        m = q.fp; c = q.fpp; g = 0.0; v = 0.0;
        *wa = fabs(q.fp);
        *wl = 0.0;
    } else {
        m = q.m; c = q.c; g = q.g; v = q.nu;
        if (p->regeneration) {
            *wa = 0.5 * (1.0 - p->regen_efficiency) * fabs(q.fp);
            *wl = 0.5 * (1.0 + p->regen_efficiency) * q.fp;
        } else {
            *wa = fabs(q.fp);
            *wl = 0.0;
        }
    }
    *al = -m / (2 * ds) + 0.5 * c;
    *be = m / (2 * ds) + 0.5 * c;
    *ga = g;
    *nu = v;
    /* torque-limit torque: always the dynamic torque */
    *lal = -q.m / (2 * ds) + 0.5 * q.c;
    *lbe = q.m / (2 * ds) + 0.5 * q.c;
    *lga = q.g;
    *lnu = q.nu;
}

/* ------------------------------------------------------------------ sizes and init */
static void node_rows_init(ebt_planner *pl);

#define NARR_SEG_MODEL 8
#define NARR_SEG_LIM 4
#define NARR_SEG_DUAL 5
#define NARR_SEG_CACHE 4
#define NARR_NODE 14
#define NARR_NODE_ROWS 16 /* per node and joint: nfp .. nkl */
#define NARR_NODE_BAND 3  /* per node: od2, l1, l2 */

int64_t ebt_work_doubles(const ebp_params *p) {
    int64_t N, n;
    if (!p || p->dim < 1 || p->dim > EBP_MAX_DIM || p->opt.nodes < 8) return 0;
    N = p->opt.nodes;
    n = p->dim;
    return N * n * (NARR_SEG_MODEL + NARR_SEG_LIM + NARR_SEG_DUAL + NARR_SEG_CACHE)
           + (N + 1) * (NARR_NODE + NARR_NODE_BAND) + (N + 1) * n * NARR_NODE_ROWS;
}

int32_t ebt_check_params(const ebp_params *p) {
    int32_t i;
    if (!p || p->dim < 1 || p->dim > EBP_MAX_DIM || !p->path || p->grid_n < 2) return EBT_ERR_PARAMS;
    if (p->opt.nodes < 8 || p->opt.nodes > 1000000) return EBT_ERR_PARAMS;
    if (!(p->dt > 0.0) || !isfinite(p->dt) || p->predict_every < 1) return EBT_ERR_PARAMS;
    if (p->energy_model != EBP_ENERGY_LINEARIZED && p->energy_model != EBP_ENERGY_DYNAMIC)
        return EBT_ERR_PARAMS;
    if (p->energy_model == EBP_ENERGY_DYNAMIC && !p->dyn) return EBT_ERR_PARAMS;
    if (!(p->regen_efficiency >= 0.0 && p->regen_efficiency <= 1.0)) return EBT_ERR_PARAMS;
    if (p->coulomb && !(p->coulomb_velocity > 0.0 && isfinite(p->coulomb_velocity))) return EBT_ERR_PARAMS;
    if (p->opt.short_budget < EBT_POLICY_REFUSE || p->opt.short_budget > EBT_POLICY_FINISH) return EBT_ERR_PARAMS;
    if (p->opt.follower < EBT_FOLLOW_SMOOTH || p->opt.follower > EBT_FOLLOW_SWITCH_STEP) return EBT_ERR_PARAMS;
    if (p->opt.iter_budget < 0 || p->opt.fast_iter < 0 || p->opt.cold_iter < 0) return EBT_ERR_PARAMS;
    if (!(p->opt.tol_energy >= 0.0 && p->opt.tol_energy < 0.1)) return EBT_ERR_PARAMS;
    if (!(p->opt.mu_rel >= 0.0 && p->opt.mu_rel < 1.0) || !(p->opt.eps_rel >= 0.0 && p->opt.eps_rel < 1.0))
        return EBT_ERR_PARAMS;
    if (!(p->opt.lambda_cap >= 0.0 && isfinite(p->opt.lambda_cap))) return EBT_ERR_PARAMS;
    if (!(p->opt.end_deadband >= 0.0 && p->opt.end_deadband < 0.5)) return EBT_ERR_PARAMS;
    if (!(p->opt.tau_margin >= 0.0 && p->opt.tau_margin < 0.5)) return EBT_ERR_PARAMS;
    if (!(p->opt.kin_margin >= 0.0 && p->opt.kin_margin < 0.5)) return EBT_ERR_PARAMS;
    for (i = 0; i < p->dim; ++i) {
        if (isnan(p->opt.tau_max[i]) || isnan(p->opt.vel_max[i]) || isnan(p->opt.acc_max[i])
            || isnan(p->opt.jerk_max[i]))
            return EBT_ERR_PARAMS;
        if (is_lim(p->opt.tau_max[i]) && !p->dyn) return EBT_ERR_PARAMS; /* the limit torque needs dyn */
    }
    return 0;
}

/* Clears every run-time part of the planner (the iterate, its duals, the Newton and search
 * state, the prices, the node s of a partial first segment, the last result), keeping what
 * ebt_init sampled from the parameter block: after it, a plan does not depend on what ran
 * before (ebt_reset; issue 23: a second closed loop on the same planner ended differently). */
static void planner_clear(ebt_planner *pl) {
    const size_t seg = (size_t)pl->N * pl->n, node = (size_t)pl->N + 1;
    double *const seg_state[] = {pl->y, pl->zt0, pl->zt1, pl->za0, pl->za1, pl->tau, pl->hh, pl->dtl, pl->dta};
    double *const node_state[] = {pl->b,  pl->zv, pl->dg, pl->od, pl->r1,  pl->gw, pl->ge, pl->u,
                                  pl->v,  pl->db, pl->bt, pl->od2, pl->l1, pl->l2};
    double *const row_state[] = {pl->zn0, pl->zn1, pl->zj0, pl->zj1, pl->ntl, pl->njl, pl->zk0, pl->zk1, pl->nkl};
    size_t q;
    int32_t k;
    for (q = 0; q < sizeof(seg_state) / sizeof(seg_state[0]); ++q) memset(seg_state[q], 0, seg * sizeof(double));
    for (q = 0; q < sizeof(node_state) / sizeof(node_state[0]); ++q) memset(node_state[q], 0, node * sizeof(double));
    for (q = 0; q < sizeof(row_state) / sizeof(row_state[0]); ++q)
        memset(row_state[q], 0, node * (size_t)pl->n * sizeof(double));
    for (k = 0; k <= pl->N; ++k) pl->s[k] = k * pl->h;
    pl->ks = 0;
    pl->ke = pl->N;
    pl->ke_target = pl->N;
    pl->have_plan = 0;
    pl->start_relaxed = 0;
    pl->phase = PH_NONE;
    pl->job_fast = pl->job_inner = pl->job_k = pl->job_tries = pl->job_flags = pl->job_its = 0;
    pl->s_start = 0.0;
    pl->lam = pl->lam_ok = pl->lam_fin = 0.0;
    pl->budget0 = 0.0;
    pl->job_cap = pl->job_lam_cap = pl->job_lo = pl->job_hi = 0.0;
    pl->job_l1 = pl->job_w1 = pl->job_l2 = pl->job_w2 = pl->job_least = 0.0;
    memset(pl->eps, 0, sizeof(pl->eps));
#define CLEAR_FIRST(name) memset(pl->f_##name, 0, sizeof(pl->f_##name))
    CLEAR_FIRST(al); CLEAR_FIRST(be); CLEAR_FIRST(ga); CLEAR_FIRST(nu); CLEAR_FIRST(fp); CLEAR_FIRST(fpp);
    CLEAR_FIRST(wa); CLEAR_FIRST(wl); CLEAR_FIRST(lal); CLEAR_FIRST(lbe); CLEAR_FIRST(lga); CLEAR_FIRST(lnu);
    CLEAR_FIRST(tm); CLEAR_FIRST(am);
#undef CLEAR_FIRST
    memset(pl->fn_tm, 0, sizeof(pl->fn_tm));
    memset(pl->fn_jm, 0, sizeof(pl->fn_jm));
    memset(pl->fs_jm, 0, sizeof(pl->fs_jm));
    pl->sdd0 = 0.0;
    memset(&pl->ns, 0, sizeof(pl->ns));
    memset(&pl->result, 0, sizeof(pl->result));
}

int32_t ebt_init(const ebp_params *p, ebt_planner *pl, double *work, int64_t work_len) {
    int32_t k, i, n, N;
    double *w;
    const int64_t need = ebt_work_doubles(p);
    if (!pl || !need || ebt_check_params(p) != 0) return EBT_ERR_PARAMS;
    if (!work || work_len < need) return EBT_ERR_WORKSPACE;
    memset(pl, 0, sizeof(*pl));
    pl->params = p;
    n = pl->n = p->dim;
    N = pl->N = p->opt.nodes;
    pl->h = 1.0 / (double)N;
    pl->ke_target = N;
    for (i = 0; i < n; ++i) {
        pl->tm[i] = (1.0 - p->opt.tau_margin) * p->opt.tau_max[i];
        pl->am[i] = (1.0 - p->opt.kin_margin) * p->opt.acc_max[i];
        if (is_lim(p->opt.tau_max[i])) pl->has_tlim = 1;
        if (is_lim(p->opt.acc_max[i])) pl->has_alim = 1;
        if (is_lim(p->opt.vel_max[i])) pl->has_vlim = 1;
        pl->jm[i] = (1.0 - p->opt.kin_margin) * p->opt.jerk_max[i];
        if (is_lim(p->opt.jerk_max[i])) pl->has_jlim = 1;
    }
    pl->has_nrows = pl->has_tlim || pl->has_jlim;
    w = work;
#define TAKE(ptr, len) do { (ptr) = w; w += (len); } while (0)
    TAKE(pl->al, N * n); TAKE(pl->be, N * n); TAKE(pl->ga, N * n); TAKE(pl->nu, N * n);
    TAKE(pl->fp, N * n); TAKE(pl->fpp, N * n); TAKE(pl->wa, N * n); TAKE(pl->wl, N * n);
    TAKE(pl->lal, N * n); TAKE(pl->lbe, N * n); TAKE(pl->lga, N * n); TAKE(pl->lnu, N * n);
    TAKE(pl->y, N * n); TAKE(pl->zt0, N * n); TAKE(pl->zt1, N * n); TAKE(pl->za0, N * n);
    TAKE(pl->za1, N * n);
    TAKE(pl->tau, N * n); TAKE(pl->hh, N * n); TAKE(pl->dtl, N * n); TAKE(pl->dta, N * n);
    TAKE(pl->bv, N + 1); TAKE(pl->cfloor, N + 1); TAKE(pl->s, N + 1); TAKE(pl->b, N + 1); TAKE(pl->zv, N + 1);
    TAKE(pl->dg, N + 1); TAKE(pl->od, N + 1); TAKE(pl->r1, N + 1); TAKE(pl->gw, N + 1);
    TAKE(pl->ge, N + 1); TAKE(pl->u, N + 1); TAKE(pl->v, N + 1); TAKE(pl->db, N + 1);
    TAKE(pl->bt, N + 1);
    TAKE(pl->nfp, (N + 1) * n); TAKE(pl->nfpp, (N + 1) * n); TAKE(pl->nfppp, (N + 1) * n);
    TAKE(pl->nm, (N + 1) * n); TAKE(pl->nc, (N + 1) * n); TAKE(pl->ng, (N + 1) * n); TAKE(pl->nnu, (N + 1) * n);
    TAKE(pl->zn0, (N + 1) * n); TAKE(pl->zn1, (N + 1) * n); TAKE(pl->zj0, (N + 1) * n); TAKE(pl->zj1, (N + 1) * n);
    TAKE(pl->ntl, (N + 1) * n); TAKE(pl->njl, (N + 1) * n);
    TAKE(pl->zk0, (N + 1) * n); TAKE(pl->zk1, (N + 1) * n); TAKE(pl->nkl, (N + 1) * n);
    TAKE(pl->od2, N + 1); TAKE(pl->l1, N + 1); TAKE(pl->l2, N + 1);
#undef TAKE
    memset(work, 0, (size_t)need * sizeof(double));
    /* the model torque is the limit torque for the dynamic model */
    pl->lim_same = p->energy_model == EBP_ENERGY_DYNAMIC;
    for (k = 0; k < N; ++k) {
        const double sm = (k + 0.5) * pl->h;
        for (i = 0; i < n; ++i) {
            const size_t o = (size_t)k * n + i;
            seg_coef(p, sm, pl->h, i, &pl->al[o], &pl->be[o], &pl->ga[o], &pl->nu[o], &pl->fp[o],
                     &pl->fpp[o], &pl->wa[o], &pl->wl[o], &pl->lal[o], &pl->lbe[o], &pl->lga[o],
                     &pl->lnu[o]);
        }
    }
    /* cumulative quasi-static floor: sum over segments of h * sum_i cost(g_i) (b = a = 0) */
    pl->cfloor[0] = 0.0;
    for (k = 0; k < N; ++k) {
        double e = 0.0;
        for (i = 0; i < n; ++i) {
            const size_t o = (size_t)k * n + i;
            e += pl->wa[o] * fabs(pl->ga[o]) + pl->wl[o] * pl->ga[o];
        }
        pl->cfloor[k + 1] = pl->cfloor[k] + pl->h * e;
    }
    for (k = 0; k <= N; ++k) {
        double bmax = INFINITY;
        pl->s[k] = k * pl->h;
        for (i = 0; i < n; ++i) {
            if (is_lim(p->opt.vel_max[i])) {
                const double fpv = fabs(path_slope(p, pl->s[k], i));
                if (fpv > 0) {
                    const double vm = (1.0 - p->opt.kin_margin) * p->opt.vel_max[i];
                    const double bb = (vm / fpv) * (vm / fpv);
                    if (bb < bmax) bmax = bb;
                }
            }
        }
        pl->bv[k] = bmax;
    }
    if (pl->has_nrows) node_rows_init(pl);
    planner_clear(pl);
    return 0;
}

/* ------------------------------------------------------------------ segment access */
typedef struct {
    const double *al, *be, *ga, *nu, *fp, *fpp, *wa, *wl, *lal, *lbe, *lga, *lnu;
    const double *tm, *am;  /* torque / acceleration limits of this segment */
    double ds;
} seg_t;

static void seg_get(const ebt_planner *pl, int32_t k, seg_t *sg) {
    if (k == pl->ks) {
        sg->al = pl->f_al; sg->be = pl->f_be; sg->ga = pl->f_ga; sg->nu = pl->f_nu;
        sg->fp = pl->f_fp; sg->fpp = pl->f_fpp; sg->wa = pl->f_wa; sg->wl = pl->f_wl;
        sg->lal = pl->f_lal; sg->lbe = pl->f_lbe; sg->lga = pl->f_lga; sg->lnu = pl->f_lnu;
        sg->tm = pl->f_tm; sg->am = pl->f_am;
        sg->ds = pl->s[k + 1] - pl->s[k];
    } else {
        const size_t o = (size_t)k * pl->n;
        sg->al = pl->al + o; sg->be = pl->be + o; sg->ga = pl->ga + o; sg->nu = pl->nu + o;
        sg->fp = pl->fp + o; sg->fpp = pl->fpp + o; sg->wa = pl->wa + o; sg->wl = pl->wl + o;
        sg->lal = pl->lal + o; sg->lbe = pl->lbe + o; sg->lga = pl->lga + o; sg->lnu = pl->lnu + o;
        sg->tm = pl->tm; sg->am = pl->am;
        sg->ds = pl->h;
    }
}

/* Friction part of the torque as a function of bm: value and d/dbm. */
static double fric(const ebt_planner *pl, double nu, double fp, int32_t i, double bm, double *d) {
    const double r = sqrt(bm > 1e-14 ? bm : 1e-14);
    double v = nu * r, dv = nu / (2 * r);
    if (P(pl)->coulomb && P(pl)->coulomb[i] != 0.0) {
        const double th = tanh(fp * r / P(pl)->coulomb_velocity);
        v += P(pl)->coulomb[i] * th;
        dv += P(pl)->coulomb[i] * (1 - th * th) * fp / (P(pl)->coulomb_velocity * 2 * r);
    }
    *d = dv;
    return v;
}

static int has_fric(const ebt_planner *pl) {
    return P(pl)->energy_model == EBP_ENERGY_DYNAMIC || P(pl)->coulomb != NULL;
}

/* ------------------------------------------------------------------ node rows */
/*
 * The follower (below) runs s_dd linear in s between the segment midpoints (the knots), so at
 * a node s_k it executes neither segment's constant acceleration but
 *     S_k = (1 - th) a_{k-1} + th a_k,   th = (dl / 2) / w,   w = (dl + h_k) / 2,
 *     B_k = (b_{k-1} + b_k) / 2 + (dl / 2) (a_{k-1} + S_k)            (sd^2 there),
 *     sl_k = (a_k - a_{k-1}) / w                                       (d s_dd / ds),
 * with dl, h_k the lengths of the segments left and right of the node (on the uniform grid
 * S = (a_{k-1} + a_k) / 2, B = (b_{k-1} + 6 b_k + b_{k+1}) / 8). Each is linear in
 * (b_{k-1}, b_k, b_{k+1}). The node rows plan what the follower executes (issue 21):
 *   torque  tau_i = m_i S + c_i B + g_i (+ friction at B)             |tau_i| <= tm_i
 *   jerk    j_i = sqrt(B) (f'''_i B + 3 f''_i S + f'_i sl)           |j_i| <= jm_i
 *           (q''' = f''' sd^3 + 3 f'' sd sdd + f' sddd with sddd = sd dsdd/ds; issue 24)
 * and, at the end node, the torque of the follower's final deceleration (S = -b_{ke-1} / (2 dl),
 * B = 0). The jerk row is not linear in b: its exact value and gradient are used with
 * Gauss-Newton curvature (as friction), the line search on the true merit keeps it feasible.
 * Each row couples three nodes: with node rows the Newton matrix is pentadiagonal.
 */
enum { ROW_TORQUE = 0, ROW_JERK = 1, ROW_JERK2 = 2, ROW_KINDS = 3 };

/* The dual and value arrays of a row kind (ROW_JERK: the start of a node's follower interval, and
 * the start and stop rows; ROW_JERK2: the interval's end). */
static double *row_z0(const ebt_planner *pl, int32_t kind) {
    return kind == ROW_TORQUE ? pl->zn0 : (kind == ROW_JERK ? pl->zj0 : pl->zk0);
}
static double *row_z1(const ebt_planner *pl, int32_t kind) {
    return kind == ROW_TORQUE ? pl->zn1 : (kind == ROW_JERK ? pl->zj1 : pl->zk1);
}
static double *row_val(const ebt_planner *pl, int32_t kind) {
    return kind == ROW_TORQUE ? pl->ntl : (kind == ROW_JERK ? pl->njl : pl->nkl);
}

typedef struct {
    double S[3], B[3], sl[3]; /* coefficients on b_{k-1}, b_k, b_{k+1} */
} nodegeo_t;

/* The geometry of a node between segments of lengths dl and hr (hr <= 0: the end node). */
static void node_geo_len(double dl, double hr, nodegeo_t *g) {
    int32_t t;
    for (t = 0; t < 3; ++t) g->S[t] = g->B[t] = g->sl[t] = 0.0;
    if (!(hr > 0.0)) {
        /* the final deceleration from the last knot to rest: s_dd = -b_{ke-1} / (2 dl), sd = 0 */
        g->S[0] = -1.0 / (2.0 * dl);
        return;
    }
    {
        const double w = 0.5 * (dl + hr), th = 0.5 * dl / w;
        const double al[3] = {-1.0 / (2.0 * dl), 1.0 / (2.0 * dl), 0.0};
        const double ar[3] = {0.0, -1.0 / (2.0 * hr), 1.0 / (2.0 * hr)};
        for (t = 0; t < 3; ++t) {
            g->S[t] = (1.0 - th) * al[t] + th * ar[t];
            g->B[t] = 0.5 * dl * (al[t] + g->S[t]) + (t < 2 ? 0.5 : 0.0);
            g->sl[t] = (ar[t] - al[t]) / w;
        }
    }
}

static void node_geo(const ebt_planner *pl, int32_t k, nodegeo_t *g) {
    node_geo_len(pl->s[k] - pl->s[k - 1], k < pl->ke ? pl->s[k + 1] - pl->s[k] : 0.0, g);
}

static double dot3(const double *c, const double *b3) { return c[0] * b3[0] + c[1] * b3[1] + c[2] * b3[2]; }

/* Value and gradient (on the three b3) of one node row of joint i at grid node k with geometry g. */
static double node_eval(const ebt_planner *pl, int32_t k, int32_t i, int32_t kind, const nodegeo_t *gp,
                        const double b3[3], int end, double gr[3]) {
    const size_t o = (size_t)k * pl->n + i;
    const nodegeo_t g = *gp;
    int32_t t;
    double S, B;
    S = dot3(g.S, b3);
    B = dot3(g.B, b3);
    if (kind == ROW_TORQUE) {
        double d = 0.0, tau = pl->nm[o] * S + pl->nc[o] * B + pl->ng[o];
        if (!end && (pl->nnu[o] != 0.0 || P(pl)->coulomb)) tau += fric(pl, pl->nnu[o], pl->nfp[o], i, B, &d);
        for (t = 0; t < 3; ++t) gr[t] = pl->nm[o] * g.S[t] + (pl->nc[o] + d) * g.B[t];
        return tau;
    }
    {
        const double Bp = B > 1e-14 ? B : 1e-14, r = sqrt(Bp);
        const double L = pl->nfppp[o] * B + 3.0 * pl->nfpp[o] * S + pl->nfp[o] * dot3(g.sl, b3);
        for (t = 0; t < 3; ++t) {
            const double dL = pl->nfppp[o] * g.B[t] + 3.0 * pl->nfpp[o] * g.S[t] + pl->nfp[o] * g.sl[t];
            gr[t] = r * dL + (B > 1e-14 ? L / (2.0 * r) * g.B[t] : 0.0);
        }
        return r * L;
    }
}

/* Value and gradient (on b_{k-1}, b_k, b_{k+1}) of one node row of joint i at profile b. */
static double node_row(const ebt_planner *pl, const double *b, int32_t k, int32_t i, int32_t kind, double gr[3]) {
    nodegeo_t g;
    if (kind == ROW_JERK && (k == pl->ks || k == pl->ke)) {
        /* the steps in sdd the follower takes where the plan cannot be C1 (issue 24): at a plan
         * switch and the start from rest, sdd0 to the first segment's acceleration (start row);
         * at rest, the final deceleration to 0 (stop row). Within one tick: |f' dsdd| <= jm dt. */
        const size_t o = (size_t)k * pl->n + i;
        gr[0] = gr[1] = gr[2] = 0.0;
        if (k == pl->ks) {
            const double ds = pl->s[k + 1] - pl->s[k];
            gr[2] = pl->nfp[o] / (2.0 * ds);
            return pl->nfp[o] * ((b[k + 1] - b[k]) / (2.0 * ds) - pl->sdd0);
        }
        {
            const double dl = pl->s[k] - pl->s[k - 1];
            gr[0] = pl->nfp[o] / (2.0 * dl);
            return pl->nfp[o] * b[k - 1] / (2.0 * dl);
        }
    }
    {
        const double b3[3] = {b[k - 1], b[k], k < pl->ke ? b[k + 1] : 0.0};
        node_geo(pl, k, &g);
        if (kind != ROW_TORQUE) {
            /* the jerk at the ends of the node's follower interval [m_k-1, m_k] (sdd linear from a_k-1
             * to a_k; sd^2 from the one midpoint value to the other): near rest sd changes by a
             * large factor across one interval, so its middle alone misses the peak (measured:
             * 1.9x the limit at the start) */
            int32_t t;
            for (t = 0; t < 3; ++t) {
                const double al = t == 0 ? -1.0 : (t == 1 ? 1.0 : 0.0), ar = t == 1 ? -1.0 : (t == 2 ? 1.0 : 0.0);
                const double dl = pl->s[k] - pl->s[k - 1], hr = pl->s[k + 1] - pl->s[k];
                g.S[t] = kind == ROW_JERK ? al / (2.0 * dl) : ar / (2.0 * hr);
                g.B[t] = kind == ROW_JERK ? (t < 2 ? 0.5 : 0.0) : (t > 0 ? 0.5 : 0.0);
            }
        }
        return node_eval(pl, k, i, kind, &g, b3, k >= pl->ke, gr);
    }
}

/* The limit of a node row (the first free node's rows may be widened: relax_start). */
static double node_lim(const ebt_planner *pl, int32_t k, int32_t i, int32_t kind) {
    if (kind == ROW_TORQUE) return k == pl->ks + 1 ? pl->fn_tm[i] : pl->tm[i];
    if (kind == ROW_JERK && k == pl->ks) return pl->fs_jm[i];
    if (kind == ROW_JERK && k == pl->ke) return pl->jm[i] * P(pl)->dt;
    return k == pl->ks + 1 ? pl->fn_jm[i] : pl->jm[i];
}

/* Whether joint i has rows of this kind at node k (k = ks: the start's step row, jerk only). */
static int node_has(const ebt_planner *pl, int32_t k, int32_t i, int32_t kind) {
    const ebp_params *p = P(pl);
    if (kind == ROW_TORQUE) return pl->has_tlim && is_lim(p->opt.tau_max[i]) && k > pl->ks;
    if (kind == ROW_JERK2 && !(k > pl->ks && k < pl->ke)) return 0;
    return pl->has_jlim && is_lim(p->opt.jerk_max[i]);
}

/* Adds q g g^T (and the gradient scale gb g) of one row to the free nodes of the banded matrix. */
static void node_add(ebt_planner *pl, int32_t k, const double g[3], double gb, double q) {
    int32_t t, u;
    for (t = 0; t < 3; ++t) {
        const int32_t j = k - 1 + t;
        if (j <= pl->ks || j >= pl->ke) continue;
        pl->r1[j] += gb * g[t];
        pl->dg[j] += q * g[t] * g[t];
        for (u = t + 1; u < 3; ++u) {
            const int32_t jj = k - 1 + u;
            if (jj >= pl->ke) continue;
            if (u == t + 1) pl->od[j] += q * g[t] * g[u];
            else pl->od2[j] += q * g[t] * g[u];
        }
    }
}

/* Barrier terms of the node rows: merit (log of the normalised slacks; INFINITY when one is
 * not strictly inside), assembly (gradient, curvature, cached values), duals, ratio test. */
static double node_phi(const ebt_planner *pl, const double *b) {
    double phi = 0.0, g[3];
    int32_t k, i, kind;
    for (k = pl->ks; k <= pl->ke; ++k) {
        double prod = 1.0;
        for (i = 0; i < pl->n; ++i)
            for (kind = 0; kind < ROW_KINDS; ++kind) {
                if (!node_has(pl, k, i, kind)) continue;
                {
                    const double v = node_row(pl, b, k, i, kind, g), L = node_lim(pl, k, i, kind);
                    const double c0 = 1.0 - v / L, c1 = 1.0 + v / L;
                    if (!(c0 > 0.0 && c1 > 0.0)) return INFINITY;
                    prod *= c0 * c1;
                }
            }
        if (prod != 1.0) phi -= log(prod);
    }
    return phi;
}

static void node_assemble(ebt_planner *pl, double mu) {
    double g[3];
    int32_t k, i, kind;
    for (k = pl->ks; k <= pl->ke; ++k)
        for (i = 0; i < pl->n; ++i)
            for (kind = 0; kind < ROW_KINDS; ++kind) {
                const size_t o = (size_t)k * pl->n + i;
                double v, L, c0, c1, *z0, *z1;
                if (!node_has(pl, k, i, kind)) continue;
                v = node_row(pl, pl->b, k, i, kind, g);
                L = node_lim(pl, k, i, kind);
                c0 = L - v;
                c1 = L + v;
                z0 = row_z0(pl, kind);
                z1 = row_z1(pl, kind);
                row_val(pl, kind)[o] = v;
                node_add(pl, k, g, mu * (1.0 / c0 - 1.0 / c1), z0[o] / c0 + z1[o] / c1);
            }
}

/* Largest step along db keeping the linearised node rows within 99 % of their slack. */
static double node_ratio(const ebt_planner *pl, const double *db, double a) {
    double g[3];
    int32_t k, i, kind;
    for (k = pl->ks; k <= pl->ke; ++k)
        for (i = 0; i < pl->n; ++i)
            for (kind = 0; kind < ROW_KINDS; ++kind) {
                const size_t o = (size_t)k * pl->n + i;
                double v, L, dv;
                if (!node_has(pl, k, i, kind)) continue;
                (void)node_row(pl, pl->b, k, i, kind, g);
                v = row_val(pl, kind)[o];
                L = node_lim(pl, k, i, kind);
                dv = (k > pl->ks ? g[0] * db[k - 1] : 0.0) + g[1] * db[k] + (k < pl->ke ? g[2] * db[k + 1] : 0.0);
                if (dv > 0.0) { const double t = 0.99 * (L - v) / dv; if (t < a) a = t; }
                if (dv < 0.0) { const double t = -0.99 * (L + v) / dv; if (t < a) a = t; }
            }
    return a;
}

/* Duals of the node rows after a step a db (linearised complementarity z c = mu, as the
 * segment rows), or (init) z = mu / c at the current b. */
static void node_duals(ebt_planner *pl, const double *db, double a, double mu, int init) {
    double g[3];
    int32_t k, i, kind;
    for (k = pl->ks; k <= pl->ke; ++k)
        for (i = 0; i < pl->n; ++i)
            for (kind = 0; kind < ROW_KINDS; ++kind) {
                const size_t o = (size_t)k * pl->n + i;
                double v, L, c0, c1, *z0, *z1;
                if (!node_has(pl, k, i, kind)) continue;
                z0 = row_z0(pl, kind);
                z1 = row_z1(pl, kind);
                L = node_lim(pl, k, i, kind);
                if (init) {
                    v = node_row(pl, pl->b, k, i, kind, g);
                    row_val(pl, kind)[o] = v;
                    z0[o] = mu / (L - v);
                    z1[o] = mu / (L + v);
                    continue;
                }
                (void)node_row(pl, pl->b, k, i, kind, g); /* the gradient (at the accepted point) */
                v = row_val(pl, kind)[o];
                c0 = L - v;
                c1 = L + v;
                {
                    const double dv = a * ((k > pl->ks ? g[0] * db[k - 1] : 0.0) + g[1] * db[k]
                                           + (k < pl->ke ? g[2] * db[k + 1] : 0.0));
                    double y0 = z0[o], y1 = z1[o];
                    const double dz0 = (mu - y0 * c0 + y0 * dv) / c0, dz1 = (mu - y1 * c1 - y1 * dv) / c1;
                    y0 += (dz0 < 0 && -0.99 * y0 / dz0 < 1.0) ? -0.99 * y0 : dz0;
                    y1 += (dz1 < 0 && -0.99 * y1 / dz1 < 1.0) ? -0.99 * y1 : dz1;
                    z0[o] = y0;
                    z1[o] = y1;
                }
            }
}

/* Pentadiagonal LDL^T solve on the free nodes ks+1..ke-1 (the node rows couple b_{k-1} with
 * b_{k+1}) for the two right-hand sides of tri_solve: u = -H^-1 r1, v = H^-1 gw. */
static int penta_solve(ebt_planner *pl) {
    const int32_t a = pl->ks + 1, z = pl->ke - 1;
    double *D = pl->bt, *l1 = pl->l1, *l2 = pl->l2, *u = pl->u, *v = pl->v;
    int32_t j;
    if (z < a) return 0;
    for (j = a; j <= z; ++j) {
        double d = pl->dg[j], e = j < z ? pl->od[j] : 0.0;
        u[j] = -pl->r1[j];
        v[j] = pl->gw[j];
        if (j - 1 >= a) {
            d -= l1[j - 1] * l1[j - 1] * D[j - 1];
            u[j] -= l1[j - 1] * u[j - 1];
            v[j] -= l1[j - 1] * v[j - 1];
        }
        if (j - 2 >= a) {
            d -= l2[j - 2] * l2[j - 2] * D[j - 2];
            u[j] -= l2[j - 2] * u[j - 2];
            v[j] -= l2[j - 2] * v[j - 2];
        }
        if (!(d > 0.0) || !isfinite(d)) {
            DBG("penta_solve: pivot %d (ks %d ke %d) d=%g dg=%g b=%g %g %g\n", j, pl->ks, pl->ke, d, pl->dg[j],
                pl->b[j - 1], pl->b[j], pl->b[j + 1]);
            return -1;
        }
        D[j] = d;
        if (j - 1 >= a) e -= l2[j - 1] * l1[j - 1] * D[j - 1];
        l1[j] = e / d;
        l2[j] = j + 1 < z ? pl->od2[j] / d : 0.0;
    }
    for (j = a; j <= z; ++j) { u[j] /= D[j]; v[j] /= D[j]; }
    for (j = z - 1; j >= a; --j) {
        u[j] -= l1[j] * u[j + 1];
        v[j] -= l1[j] * v[j + 1];
        if (j + 2 <= z) { u[j] -= l2[j] * u[j + 2]; v[j] -= l2[j] * v[j + 2]; }
    }
    return 0;
}

/* Samples the path and the dynamic tables at the nodes for the node rows (ebt_init). */
static void node_rows_init(ebt_planner *pl) {
    const ebp_params *p = P(pl);
    int32_t k, i;
    for (k = 0; k <= pl->N; ++k) {
        ebp_hermite_basis hb;
        ebp_hermite_basis_at(p->grid_n, k * pl->h, &hb, 1);
        for (i = 0; i < pl->n; ++i) {
            const size_t o = (size_t)k * pl->n + i;
            sample_t q;
            sample(p, k * pl->h, i, &q);
            pl->nfp[o] = q.fp;
            pl->nfpp[o] = q.fpp;
            (void)ebp_hermite(p->path, EBP_PATH_COLUMNS, p->dim, &hb, 2, i, &pl->nfppp[o]);
            pl->nm[o] = q.m;
            pl->nc[o] = q.c;
            pl->ng[o] = q.g;
            pl->nnu[o] = q.nu;
        }
    }
}

/* ------------------------------------------------------------------ evaluation */
typedef struct {
    double T, We, Wt;       /* time, smoothed and true energy */
    double phi;             /* barrier sum (merit only) */
    int feasible;
} evals_t;

/* Merit L = T + mu Phi + lam W_eps of the profile b (no derivatives). Phi uses one log per
 * segment (product of the normalised slacks) to keep the line search cheap. */
static double merit(const ebt_planner *pl, const double *b, double lam, double mu, evals_t *ev) {
    const int32_t n = pl->n;
    const ebp_params *p = P(pl);
    double T = 0.0, We = 0.0, Wt = 0.0, phi = 0.0;
    int32_t k, i;
    const int fr = has_fric(pl);
    ev->feasible = 0;
    for (k = pl->ks; k < pl->ke; ++k) {
        seg_t sg;
        const double bL = b[k], bR = b[k + 1];
        const double R = sqrt(bL) + sqrt(bR), bm = 0.5 * (bL + bR);
        double prod = 1.0;
        if (!(R > 0.0)) return INFINITY;
        seg_get(pl, k, &sg);
        T += 2 * sg.ds / R;
        for (i = 0; i < n; ++i) {
            double d, tau = sg.al[i] * bL + sg.be[i] * bR + sg.ga[i];
            if (fr && (sg.nu[i] != 0.0 || p->coulomb)) tau += fric(pl, sg.nu[i], sg.fp[i], i, bm, &d);
            if (sg.wa[i] != 0.0) {
                const double e = pl->eps[i];
                const double hv = sqrt(tau * tau + e * e);
                We += sg.ds * (sg.wa[i] * (hv - e) + sg.wl[i] * tau);
                Wt += sg.ds * (sg.wa[i] * fabs(tau) + sg.wl[i] * tau);
            } else if (sg.wl[i] != 0.0) {
                We += sg.ds * sg.wl[i] * tau;
                Wt += sg.ds * sg.wl[i] * tau;
            }
            if (p->copper && p->energy_model == EBP_ENERGY_DYNAMIC) {
                const double cu = sg.ds * p->copper[i] * tau * tau / sqrt(bm > 1e-14 ? bm : 1e-14);
                We += cu;
                Wt += cu;
            }
            if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
                double tl = tau;
                if (!pl->lim_same) {
                    tl = sg.lal[i] * bL + sg.lbe[i] * bR + sg.lga[i];
                    if (sg.lnu[i] != 0.0 || p->coulomb) tl += fric(pl, sg.lnu[i], sg.fp[i], i, bm, &d);
                }
                {
                    const double c0 = 1.0 - tl / sg.tm[i], c1 = 1.0 + tl / sg.tm[i];
                    if (!(c0 > 0.0 && c1 > 0.0)) return INFINITY;
                    prod *= c0 * c1;
                }
            }
            if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
                const double qa = (-sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i]) * bL
                                  + (sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i]) * bR;
                const double c0 = 1.0 - qa / sg.am[i], c1 = 1.0 + qa / sg.am[i];
                if (!(c0 > 0.0 && c1 > 0.0)) return INFINITY;
                prod *= c0 * c1;
            }
        }
        if (prod != 1.0) phi -= log(prod);
        if (k > pl->ks && pl->bv[k] < INFINITY) {
            const double c = 1.0 - bL / pl->bv[k];
            if (!(c > 0.0)) return INFINITY;
            phi -= log(c);
        }
        if (k > pl->ks && !(bL > 0.0)) return INFINITY;
    }
    if (pl->has_nrows) {
        const double pn = node_phi(pl, b);
        if (!isfinite(pn)) return INFINITY;
        phi += pn;
    }
    ev->T = T;
    ev->We = We;
    ev->Wt = Wt;
    ev->phi = phi;
    ev->feasible = 1;
    return T + mu * phi + lam * We;
}

/* Gradient and tridiagonal Hessian of L_lam at pl->b; fills r1 (= grad L), gw (grad W with
 * the dual y), ge (grad W_eps), dg / od, and caches tau, h, limit/acc slacks' derivatives. */
static void assemble(ebt_planner *pl, double lam, double mu, evals_t *ev) {
    const int32_t n = pl->n, ks = pl->ks, ke = pl->ke;
    const ebp_params *p = P(pl);
    const double *b = pl->b;
    double T = 0.0, We = 0.0, Wt = 0.0;
    int32_t k, i;
    const int fr = has_fric(pl);
    for (k = ks; k <= ke; ++k) {
        pl->dg[k] = pl->od[k] = pl->r1[k] = pl->gw[k] = pl->ge[k] = pl->od2[k] = 0.0;
    }
    for (k = ks; k < ke; ++k) {
        seg_t sg;
        const double bL = b[k], bR = b[k + 1];
        const double rL = sqrt(bL), rR = sqrt(bR), R = rL + rR, bm = 0.5 * (bL + bR);
        const double iL = rL > 0 ? 1.0 / rL : 0.0, iR = rR > 0 ? 1.0 / rR : 0.0;
        double g0, g1, h00, h01, h11, gw0 = 0, gw1 = 0, ge0 = 0, ge1 = 0;
        const double R2 = R * R, R3 = R2 * R;
        seg_get(pl, k, &sg);
        T += 2 * sg.ds / R;
        g0 = -sg.ds / R2 * iL;
        g1 = -sg.ds / R2 * iR;
        h00 = sg.ds * (iL * iL / R3 + 0.5 * iL * iL * iL / R2);
        h11 = sg.ds * (iR * iR / R3 + 0.5 * iR * iR * iR / R2);
        h01 = sg.ds * iL * iR / R3;
        for (i = 0; i < n; ++i) {
            const size_t o = (size_t)k * n + i;
            double d = 0.0, tau = sg.al[i] * bL + sg.be[i] * bR + sg.ga[i];
            double dL, dR;
            if (fr && (sg.nu[i] != 0.0 || p->coulomb)) tau += fric(pl, sg.nu[i], sg.fp[i], i, bm, &d);
            dL = sg.al[i] + 0.5 * d;
            dR = sg.be[i] + 0.5 * d;
            pl->tau[o] = tau;
            if (sg.wa[i] != 0.0 || sg.wl[i] != 0.0) {
                const double e = pl->eps[i];
                const double hv = sqrt(tau * tau + e * e);
                const double yy = pl->y[o];
                const double cE = sg.ds * (sg.wa[i] * tau / hv + sg.wl[i]);
                const double cW = sg.ds * (sg.wa[i] * yy + sg.wl[i]);
                double curv = 1.0 - yy * tau / hv;
                pl->hh[o] = hv;
                We += sg.ds * (sg.wa[i] * (hv - e) + sg.wl[i] * tau);
                Wt += sg.ds * (sg.wa[i] * fabs(tau) + sg.wl[i] * tau);
                ge0 += cE * dL; ge1 += cE * dR;
                gw0 += cW * dL; gw1 += cW * dR;
                curv = lam * sg.ds * sg.wa[i] * (curv > 0 ? curv : 0.0) / hv;
                h00 += curv * dL * dL; h01 += curv * dL * dR; h11 += curv * dR * dR;
            }
            if (p->copper && p->energy_model == EBP_ENERGY_DYNAMIC && p->copper[i] != 0.0) {
                /* kappa ds tau^2 / sqrt(bm): exact gradient, Gauss-Newton curvature */
                const double rb = sqrt(bm > 1e-14 ? bm : 1e-14);
                const double kc = p->copper[i] * sg.ds;
                const double gt = 2 * kc * tau / rb, gb = -0.25 * kc * tau * tau / (rb * bm);
                const double cu = kc * tau * tau / rb;
                We += cu; Wt += cu;
                ge0 += gt * dL + gb; ge1 += gt * dR + gb;
                gw0 += gt * dL + gb; gw1 += gt * dR + gb;
                {
                    const double cc = lam * 2 * kc / rb;
                    h00 += cc * dL * dL; h01 += cc * dL * dR; h11 += cc * dR * dR;
                }
            }
            if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
                double tl = tau, lL = dL, lR = dR;
                if (!pl->lim_same) {
                    double dd = 0.0;
                    tl = sg.lal[i] * bL + sg.lbe[i] * bR + sg.lga[i];
                    if (sg.lnu[i] != 0.0 || p->coulomb) tl += fric(pl, sg.lnu[i], sg.fp[i], i, bm, &dd);
                    lL = sg.lal[i] + 0.5 * dd;
                    lR = sg.lbe[i] + 0.5 * dd;
                }
                {
                    const double tm = sg.tm[i], c0 = tm - tl, c1 = tm + tl;
                    const double gb = mu * (1.0 / c0 - 1.0 / c1);
                    const double q = pl->zt0[o] / c0 + pl->zt1[o] / c1;
                    g0 += gb * lL; g1 += gb * lR;
                    h00 += q * lL * lL; h01 += q * lL * lR; h11 += q * lR * lR;
                    pl->dtl[o] = tl;
                }
            }
            if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
                const double aL = -sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
                const double aR = sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
                const double qa = aL * bL + aR * bR, am = sg.am[i];
                const double c0 = am - qa, c1 = am + qa;
                const double gb = mu * (1.0 / c0 - 1.0 / c1);
                const double q = pl->za0[o] / c0 + pl->za1[o] / c1;
                g0 += gb * aL; g1 += gb * aR;
                h00 += q * aL * aL; h01 += q * aL * aR; h11 += q * aR * aR;
                pl->dta[o] = qa;
            }
        }
        /* gradient of L = grad T + barrier + lam * grad W_eps */
        pl->r1[k] += g0 + lam * ge0;
        pl->r1[k + 1] += g1 + lam * ge1;
        pl->gw[k] += gw0; pl->gw[k + 1] += gw1;
        pl->ge[k] += ge0; pl->ge[k + 1] += ge1;
        pl->dg[k] += h00; pl->dg[k + 1] += h11;
        pl->od[k] = h01;
    }
    if (pl->has_vlim) {
        for (k = ks + 1; k < ke; ++k) {
            if (pl->bv[k] < INFINITY) {
                const double c = pl->bv[k] - b[k];
                pl->r1[k] += mu / c;
                pl->dg[k] += pl->zv[k] / c;
            }
        }
    }
    if (pl->has_nrows) node_assemble(pl, mu); /* after the segments: they set od[k] */
    ev->T = T;
    ev->We = We;
    ev->Wt = Wt;
    ev->feasible = 1;
}

/* Tridiagonal solve on the free nodes ks+1..ke-1 for two right-hand sides x1 = H^-1 r1(-),
 * x2 = H^-1 gw. Uses bt as scratch for the pivots. */
static int tri_solve(ebt_planner *pl) {
    const int32_t a = pl->ks + 1, z = pl->ke - 1;
    double *piv = pl->bt, *u = pl->u, *v = pl->v;
    int32_t j;
    if (z < a) return 0;
    for (j = a; j <= z; ++j) {
        double d = pl->dg[j];
        u[j] = -pl->r1[j];
        v[j] = pl->gw[j];
        if (j > a) {
            const double l = pl->od[j - 1] / piv[j - 1];
            d -= l * pl->od[j - 1];
            u[j] -= l * u[j - 1];
            v[j] -= l * v[j - 1];
        }
        if (!(d > 0.0) || !isfinite(d)) {
            DBG("tri_solve: pivot %d (ks %d ke %d) d=%g dg=%g od=%g b=%g %g %g\n", j, pl->ks, pl->ke, d, pl->dg[j], pl->od[j - 1], pl->b[j - 1], pl->b[j], pl->b[j + 1]);
            return -1;
        }
        piv[j] = d;
    }
    u[z] /= piv[z];
    v[z] /= piv[z];
    for (j = z - 1; j >= a; --j) {
        u[j] = (u[j] - pl->od[j] * u[j + 1]) / piv[j];
        v[j] = (v[j] - pl->od[j] * v[j + 1]) / piv[j];
    }
    return 0;
}

/* ------------------------------------------------------------------ one Newton iteration */
/* the Newton state is ebt_newton (kernel_abi.h): kept in the planner across ticks */

/* Returns 0, or EBT_ERR_NUMERIC. Writes the decrement and energies into ns. */
static int32_t newton_iter(ebt_planner *pl, ebt_newton *ns, int *outer_taken) {
    const int32_t n = pl->n, ks = pl->ks, ke = pl->ke;
    const ebp_params *p = P(pl);
    evals_t ev;
    double lam = ns->lam, lam_new, mu = ns->mu, a, slope, m0, gv = 0.0, gu = 0.0, dec = 0.0;
    int32_t k, i, j;
    *outer_taken = 0;
    assemble(pl, lam, mu, &ev);
    if ((pl->has_nrows ? penta_solve(pl) : tri_solve(pl)) != 0) return EBT_ERR_NUMERIC;
    for (j = ks + 1; j < ke; ++j) {
        gv += pl->gw[j] * pl->v[j];
        gu += pl->gw[j] * pl->u[j];
        dec -= pl->r1[j] * pl->u[j];
    }
    ns->dec = dec;
    ns->Wt = ev.Wt;
    ns->We = ev.We;
    ns->T = ev.T;
    lam_new = lam;
    ns->dlam = gv > 0.0 ? (gu + (ev.Wt - ns->E)) / gv : 0.0;
    if (ns->mode == 0 && gv > 0.0) {
        /* KKT Newton step on the price; trusted when the last step was a full Newton step and
         * the change is moderate, else hold the price (the b-step still improves L_lam) */
        const int inner_conv = dec < 1e-6 * ev.T;
        const double dlam = (gu + (ev.Wt - ns->E)) / gv;
        {
            /* trust region on the price: a factor 2 after a full Newton step (or at inner
             * convergence), 1.25 otherwise */
            const double f = (ns->last_full || inner_conv) ? 2.0 : 1.25;
            double c = lam + dlam;
            if (c > f * lam) c = f * lam;
            if (c < lam / f) c = lam / f;
            lam_new = c;
            *outer_taken = 1;
        }
    }
    /* direction for the price lam_new */
    for (j = ks + 1; j < ke; ++j) pl->db[j] = pl->u[j] - pl->v[j] * (lam_new - lam);
    pl->db[ks] = pl->db[ke] = 0.0;
    /* fraction to the boundary: b > 0 and the (linearised) limits */
    a = 1.0;
    for (j = ks + 1; j < ke; ++j) {
        if (pl->db[j] < 0.0) { const double t = -0.99 * pl->b[j] / pl->db[j]; if (t < a) a = t; }
        if (pl->has_vlim && pl->bv[j] < INFINITY && pl->db[j] > 0.0) {
            const double t = 0.99 * (pl->bv[j] - pl->b[j]) / pl->db[j];
            if (t < a) a = t;
        }
    }
    if (pl->has_tlim || pl->has_alim) {
        for (k = ks; k < ke; ++k) {
            seg_t sg;
            const double dL = pl->db[k], dR = pl->db[k + 1];
            seg_get(pl, k, &sg);
            for (i = 0; i < n; ++i) {
                const size_t o = (size_t)k * n + i;
                if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
                    const double al = pl->lim_same ? sg.al[i] : sg.lal[i];
                    const double be = pl->lim_same ? sg.be[i] : sg.lbe[i];
                    const double dt = al * dL + be * dR, tm = sg.tm[i], tl = pl->dtl[o];
                    if (dt > 0.0) { const double t = 0.99 * (tm - tl) / dt; if (t < a) a = t; }
                    if (dt < 0.0) { const double t = -0.99 * (tm + tl) / dt; if (t < a) a = t; }
                }
                if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
                    const double aL = -sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
                    const double aR = sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
                    const double dq = aL * dL + aR * dR, am = sg.am[i], qa = pl->dta[o];
                    if (dq > 0.0) { const double t = 0.99 * (am - qa) / dq; if (t < a) a = t; }
                    if (dq < 0.0) { const double t = -0.99 * (am + qa) / dq; if (t < a) a = t; }
                }
            }
        }
    }
    if (pl->has_nrows) a = node_ratio(pl, pl->db, a);
    DBG("  ratio-test a=%.3g\n", a);
    /* Armijo on L_{lam_new} */
    slope = 0.0;
    for (j = ks + 1; j < ke; ++j) slope += (pl->r1[j] + (lam_new - lam) * pl->ge[j]) * pl->db[j];
    if (ns->m_valid && ns->m_mu == mu) {
        m0 = ns->m_T + mu * ns->m_phi + lam_new * ns->m_We;  /* merit parts of the accepted point */
    } else {
        m0 = merit(pl, pl->b, lam_new, mu, &ev);
    }
    {
        int ls;
        double *bt = pl->bt;
        for (ls = 0; ls < 40; ++ls) {
            double mt;
            for (j = ks; j <= ke; ++j) bt[j] = pl->b[j] + a * pl->db[j];
            mt = merit(pl, bt, lam_new, mu, &ev);
            if (mt <= m0 + 1e-4 * a * slope) break;
            a *= 0.5;
        }
        if (ls == 40) a = 0.0;
        ns->m_valid = a > 0.0 && ev.feasible;
        ns->m_T = ev.T; ns->m_phi = ev.phi; ns->m_We = ev.We; ns->m_mu = mu;
        DBG("  line search a=%.3g (ls %d)\n", a, ls);
    }
    ns->step = a;
    if (a > 0.0) {
        for (j = ks + 1; j < ke; ++j) pl->b[j] += a * pl->db[j];
    }
    /* duals: limits (per entry, positive), sign variables y (common step, |y| < 1) */
    {
        double ay = 1.0;
        for (k = ks; k < ke; ++k) {
            seg_t sg;
            const double dL = a * pl->db[k], dR = a * pl->db[k + 1];
            seg_get(pl, k, &sg);
            for (i = 0; i < n; ++i) {
                const size_t o = (size_t)k * n + i;
                if (sg.wa[i] != 0.0) {
                    /* CGM: dy = ((1 - y tau/h) dtau - (y h - tau)) / h with the full step */
                    const double hv = pl->hh[o], tau = pl->tau[o], yy = pl->y[o];
                    const double dtau = sg.al[i] * pl->db[k] + sg.be[i] * pl->db[k + 1];
                    const double dy = ((1 - yy * tau / hv) * dtau - (yy * hv - tau)) / hv;
                    if (dy > 0.0) { const double t = 0.99 * (1 - yy) / dy; if (t < ay) ay = t; }
                    if (dy < 0.0) { const double t = 0.99 * (-1 - yy) / dy; if (t < ay) ay = t; }
                }
                if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
                    const double al = pl->lim_same ? sg.al[i] : sg.lal[i];
                    const double be = pl->lim_same ? sg.be[i] : sg.lbe[i];
                    const double dt = al * dL + be * dR, tm = sg.tm[i], tl = pl->dtl[o];
                    const double c0 = tm - tl, c1 = tm + tl;
                    double z0 = pl->zt0[o], z1 = pl->zt1[o];
                    /* dz from the linearised complementarity z c = mu, at the taken step */
                    double dz0 = (mu - z0 * c0 + z0 * dt) / c0, dz1 = (mu - z1 * c1 - z1 * dt) / c1;
                    z0 += (dz0 < 0 && -0.99 * z0 / dz0 < 1.0) ? -0.99 * z0 : dz0;
                    z1 += (dz1 < 0 && -0.99 * z1 / dz1 < 1.0) ? -0.99 * z1 : dz1;
                    pl->zt0[o] = z0; pl->zt1[o] = z1;
                }
                if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
                    const double aL = -sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
                    const double aR = sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
                    const double dq = aL * dL + aR * dR, am = sg.am[i], qa = pl->dta[o];
                    const double c0 = am - qa, c1 = am + qa;
                    double z0 = pl->za0[o], z1 = pl->za1[o];
                    double dz0 = (mu - z0 * c0 + z0 * dq) / c0, dz1 = (mu - z1 * c1 - z1 * dq) / c1;
                    z0 += (dz0 < 0 && -0.99 * z0 / dz0 < 1.0) ? -0.99 * z0 : dz0;
                    z1 += (dz1 < 0 && -0.99 * z1 / dz1 < 1.0) ? -0.99 * z1 : dz1;
                    pl->za0[o] = z0; pl->za1[o] = z1;
                }
            }
        }
        for (k = ks; k < ke; ++k) {
            seg_t sg;
            seg_get(pl, k, &sg);
            for (i = 0; i < n; ++i) {
                const size_t o = (size_t)k * n + i;
                if (sg.wa[i] != 0.0) {
                    const double hv = pl->hh[o], tau = pl->tau[o], yy = pl->y[o];
                    const double dtau = sg.al[i] * pl->db[k] + sg.be[i] * pl->db[k + 1];
                    const double dy = ((1 - yy * tau / hv) * dtau - (yy * hv - tau)) / hv;
                    pl->y[o] = yy + ay * dy;
                }
            }
        }
        if (pl->has_vlim) {
            for (j = ks + 1; j < ke; ++j) {
                if (pl->bv[j] < INFINITY) {
                    const double c = pl->bv[j] - (pl->b[j] - a * pl->db[j]);
                    double z = pl->zv[j], dz = (mu - z * c + z * a * pl->db[j]) / c;
                    z += (dz < 0 && -0.99 * z / dz < 1.0) ? -0.99 * z : dz;
                    pl->zv[j] = z;
                }
            }
        }
    }
    if (pl->has_nrows) node_duals(pl, pl->db, a, mu, 0);
    ns->last_full = a > 0.999;
    if (*outer_taken && a > 0.0) ns->lam = lam_new;
    else *outer_taken = 0;
    return 0;
}

/* ------------------------------------------------------------------ plan set-up */
/* Sets the plan's node range for a start at s0: ks such that the partial first segment
 * [s0, s_{ks+1}] is between 0.5 h and 1.5 h long, and fills its coefficients. */
static void set_start(ebt_planner *pl, double s0, int32_t ke) {
    const int32_t n = pl->n;
    int32_t ks = (int32_t)floor(s0 / pl->h);
    int32_t i;
    double ds, sm;
    if (ks < 0) ks = 0;
    if ((ks + 1) * pl->h - s0 < 0.5 * pl->h) ks += 1; /* merge a short partial segment */
    if (ks > ke - 2) ks = ke - 2;
    pl->ks = ks;
    pl->ke = ke;
    pl->s_start = s0;
    pl->s[ks] = s0;
    ds = pl->s[ks + 1] - s0;
    sm = s0 + 0.5 * ds;
    for (i = 0; i < n; ++i) {
        pl->f_tm[i] = pl->tm[i];
        pl->f_am[i] = pl->am[i];
        pl->fn_tm[i] = pl->tm[i];
        pl->fn_jm[i] = pl->jm[i];
        pl->fs_jm[i] = pl->jm[i] * P(pl)->dt;
    }
    for (i = 0; i < n; ++i)
        seg_coef(P(pl), sm, ds, i, &pl->f_al[i], &pl->f_be[i], &pl->f_ga[i], &pl->f_nu[i],
                 &pl->f_fp[i], &pl->f_fpp[i], &pl->f_wa[i], &pl->f_wl[i], &pl->f_lal[i],
                 &pl->f_lbe[i], &pl->f_lga[i], &pl->f_lnu[i]);
}

/* Limits of the first segment: the true limits, widened where the pair (b_ks, b_ks+1) needs
 * it (1 % beyond what it uses) so that the barrier starts strictly inside. */
static void relax_start(ebt_planner *pl) {
    const ebp_params *p = P(pl);
    const int32_t ks = pl->ks;
    const double bL = pl->b[ks], bR = pl->b[ks + 1], bm = 0.5 * (bL + bR);
    int32_t i;
    pl->start_relaxed = 0;
    for (i = 0; i < pl->n; ++i) {
        pl->f_tm[i] = pl->tm[i];
        pl->f_am[i] = pl->am[i];
        if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
            double d, tl = pl->f_lal[i] * bL + pl->f_lbe[i] * bR + pl->f_lga[i];
            if (pl->f_lnu[i] != 0.0 || p->coulomb) tl += fric(pl, pl->f_lnu[i], pl->f_fp[i], i, bm, &d);
            if (pl->has_nrows) {
                /* the follower runs this segment as planned: widen it only as far as the state needs
                 * (a plan that starts at the limit keeps to it; measured: /0.99 let the executed
                 * torque reach 1.001 of the limit after such a start) */
                if (fabs(tl) > 0.9999 * pl->tm[i]) {
                    pl->f_tm[i] = fabs(tl) / 0.9999;
                    pl->start_relaxed = 1;
                }
            } else if (fabs(tl) > 0.995 * pl->tm[i]) {
                pl->f_tm[i] = fabs(tl) / 0.99;
                pl->start_relaxed = 1;
            }
        }
        if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
            const double ds = pl->s[ks + 1] - pl->s[ks];
            const double qa = (-pl->f_fp[i] / (2 * ds) + 0.5 * pl->f_fpp[i]) * bL
                              + (pl->f_fp[i] / (2 * ds) + 0.5 * pl->f_fpp[i]) * bR;
            if (fabs(qa) > 0.995 * pl->am[i]) {
                pl->f_am[i] = fabs(qa) / 0.99;
                pl->start_relaxed = 1;
            }
        }
        /* the first free node's rows: their left segment is the partial one, and b_ks the
         * follower's state, not the previous plan's */
        pl->fn_tm[i] = pl->tm[i];
        pl->fn_jm[i] = pl->jm[i];
        pl->fs_jm[i] = pl->jm[i] * p->dt;
        if (node_has(pl, ks, i, ROW_JERK)) {
            double g[3];
            const double v = fabs(node_row(pl, pl->b, ks, i, ROW_JERK, g));
            if (v > 0.9999 * pl->fs_jm[i]) {
                pl->fs_jm[i] = v / 0.9999;
                pl->start_relaxed = 1;
            }
        }
        if (pl->has_nrows && ks + 1 < pl->ke) {
            double g[3];
            int32_t kind;
            for (kind = 0; kind < ROW_KINDS; ++kind) {
                double *lim = kind == ROW_TORQUE ? pl->fn_tm : pl->fn_jm;
                double v;
                if (!node_has(pl, ks + 1, i, kind)) continue;
                v = fabs(node_row(pl, pl->b, ks + 1, i, kind, g));
                if (v > 0.995 * lim[i]) {
                    lim[i] = v / 0.99;
                    pl->start_relaxed = 1;
                }
            }
        }
    }
}

/* Restores s[] of the grid nodes (the start slot may have been overwritten). */
static void reset_node_s(ebt_planner *pl, int32_t k) { pl->s[k] = k * pl->h; }

/* The range of one end value of segment k that keeps the segment strictly within `frac` of its
 * limits, given the other end value: of b_{k+1} given b_k (forward, the forward pass) or of b_k
 * given b_{k+1} (the backward pass). The limits are linear in (b_k, b_{k+1}) for friction-free
 * torque, so each bound is one division. Friction is ignored here (the Newton iteration checks
 * it exactly). */
static void seg_bounds(const ebt_planner *pl, int32_t k, double known, int forward, double frac, double *lo,
                       double *hi) {
    seg_t sg;
    int32_t i;
    const ebp_params *p = P(pl);
    seg_get(pl, k, &sg);
    *lo = 0.0;
    *hi = INFINITY;
    for (i = 0; i < pl->n; ++i) {
        double cl[2], cr[2], cg[2], lim[2];
        int32_t q, nc = 0;
        if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
            cl[nc] = pl->lim_same ? sg.al[i] : sg.lal[i];
            cr[nc] = pl->lim_same ? sg.be[i] : sg.lbe[i];
            cg[nc] = pl->lim_same ? sg.ga[i] : sg.lga[i];
            lim[nc++] = frac * sg.tm[i];
        }
        if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
            cl[nc] = -sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
            cr[nc] = sg.fp[i] / (2 * sg.ds) + 0.5 * sg.fpp[i];
            cg[nc] = 0.0;
            lim[nc++] = frac * sg.am[i];
        }
        for (q = 0; q < nc; ++q) {
            /* -lim <= c_known known + c x + cg <= lim */
            const double ck = forward ? cl[q] : cr[q], c = forward ? cr[q] : cl[q];
            const double base = ck * known + cg[q];
            if (c > 0) {
                const double u = (lim[q] - base) / c, l = (-lim[q] - base) / c;
                if (u < *hi) *hi = u;
                if (l > *lo) *lo = l;
            } else if (c < 0) {
                const double u = (-lim[q] - base) / c, l = (lim[q] - base) / c;
                if (u < *hi) *hi = u;
                if (l > *lo) *lo = l;
            }
        }
    }
}

/* Largest |row| / limit of the jerk rows inside the plan (the node rows between its ends). */
static double jerk_ratio(const ebt_planner *pl) {
    double g[3], rho = 0.0;
    int32_t k, i, kind;
    for (k = pl->ks + 1; k < pl->ke; ++k)
        for (i = 0; i < pl->n; ++i)
            for (kind = ROW_JERK; kind < ROW_KINDS; ++kind)
                if (node_has(pl, k, i, kind)) {
                    const double r = fabs(node_row(pl, pl->b, k, i, kind, g)) / pl->jm[i];
                    if (r > rho) rho = r;
                }
    return rho;
}

/* A cold profile within the jerk limits: the constant-jerk shape b = K x^(4/3) (x the distance to
 * the rest end: s = J t^3 / 6 from rest) caps it at both ends (the start only from rest), with K
 * from the path jerk J = (2/9) K^(3/2) at 60 % of the limit and the one-tick steps of the start
 * and stop rows; then the whole profile is scaled (the jerk is of degree 3/2 in b) until every
 * row is within 60 % of its limit. */
static void jerk_envelope(ebt_planner *pl, double b0) {
    const ebp_params *p = P(pl);
    double K = INFINITY, rho;
    int32_t k, i, it;
    for (i = 0; i < pl->n; ++i) {
        double fmax = 0.0;
        if (!is_lim(p->opt.jerk_max[i])) continue;
        for (k = 0; k <= pl->N; ++k) {
            const double f = fabs(pl->nfp[(size_t)k * pl->n + i]);
            if (f > fmax) fmax = f;
        }
        if (fmax > 0.0) {
            const double kj = pow(0.6 * 4.5 * pl->jm[i] / fmax, 2.0 / 3.0);
            const double ks_ = 0.6 * 2.0 * pl->jm[i] * p->dt * pow(pl->h, -1.0 / 3.0) / fmax;
            if (kj < K) K = kj;
            if (ks_ < K) K = ks_;
        }
    }
    if (isfinite(K))
        for (k = pl->ks + 1; k < pl->ke; ++k) {
            const double xe = pl->s[pl->ke] - pl->s[k], xs = pl->s[k] - pl->s[pl->ks];
            double cap = K * pow(xe, 4.0 / 3.0);
            if (!(b0 > 0.0) && K * pow(xs, 4.0 / 3.0) < cap) cap = K * pow(xs, 4.0 / 3.0);
            if (pl->b[k] > cap) pl->b[k] = cap;
        }
    for (it = 0; it < 8 && (rho = jerk_ratio(pl)) > 0.6; ++it) {
        const double a = pow(0.6 / rho, 2.0 / 3.0);
        for (k = pl->ks + 1; k < pl->ke; ++k) pl->b[k] *= a;
    }
}

/* Cold initial profile: the constant "creep" level bc clipped by a forward pass from b0 and a
 * backward pass from rest, both within 60 % of the limits (so the start is strictly inside). */
static int32_t initial_profile(ebt_planner *pl, double b0, double bc) {
    const int32_t ks = pl->ks, ke = pl->ke;
    int32_t k;
    double *b = pl->b;
    b[ks] = b0;
    for (k = ks; k < ke; ++k) {
        double lo, hi, x = bc;
        seg_bounds(pl, k, b[k], 1, 0.6, &lo, &hi);
        if (pl->bv[k + 1] < INFINITY && 0.6 * pl->bv[k + 1] < hi) hi = 0.6 * pl->bv[k + 1];
        if (x > hi) x = hi;
        if (x < lo) x = lo;
        b[k + 1] = x;
    }
    b[ke] = 0.0;
    for (k = ke - 1; k > ks; --k) {
        double lo, hi;
        seg_bounds(pl, k, b[k + 1], 0, 0.6, &lo, &hi);
        if (b[k] < 1e-3 * bc) b[k] = 1e-3 * bc;
        if (b[k] > hi) b[k] = hi;
    }
    return 0;
}

static void init_duals(ebt_planner *pl, double mu) {
    const int32_t n = pl->n;
    const ebp_params *p = P(pl);
    evals_t ev;
    int32_t k, i;
    assemble(pl, 0.0, mu, &ev); /* fills tau, dtl, dta with the current b */
    for (k = pl->ks; k < pl->ke; ++k) {
        seg_t sg;
        seg_get(pl, k, &sg);
        for (i = 0; i < n; ++i) {
            const size_t o = (size_t)k * n + i;
            const double tau = pl->tau[o], e = pl->eps[i];
            pl->y[o] = tau / sqrt(tau * tau + e * e);
            if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
                const double tl = pl->dtl[o];
                pl->zt0[o] = mu / (sg.tm[i] - tl);
                pl->zt1[o] = mu / (sg.tm[i] + tl);
            }
            if (pl->has_alim && is_lim(p->opt.acc_max[i])) {
                const double qa = pl->dta[o];
                pl->za0[o] = mu / (sg.am[i] - qa);
                pl->za1[o] = mu / (sg.am[i] + qa);
            }
        }
    }
    for (k = pl->ks + 1; k < pl->ke; ++k)
        if (pl->bv[k] < INFINITY) pl->zv[k] = mu / (pl->bv[k] - pl->b[k]);
    if (pl->has_nrows) node_duals(pl, pl->db, 0.0, mu, 1);
}

static double profile_time(const ebt_planner *pl, const double *b) {
    double T = 0.0;
    int32_t k;
    for (k = pl->ks; k < pl->ke; ++k) {
        const double ds = (k == pl->ks) ? pl->s[k + 1] - pl->s[k] : pl->h;
        T += 2 * ds / (sqrt(b[k]) + sqrt(b[k + 1]));
    }
    return T;
}

/* ------------------------------------------------------------------ the re-plan */
static int32_t finish_result(ebt_planner *pl, int32_t status, ebt_result *res) {
    const int32_t n = pl->n;
    const ebp_params *p = P(pl);
    ebt_newton *ns = &pl->ns;
    evals_t ev;
    double peak = 0.0, peak_v = 0.0;
    int32_t k, i, bind_t = 0, bind_a = 0, bind_v = 0, bind_j = 0, flags = pl->job_flags;
    assemble(pl, ns->lam, ns->mu, &ev);
    for (k = pl->ks; k < pl->ke; ++k) {
        const double bm = 0.5 * (pl->b[k] + pl->b[k + 1]), rb = sqrt(bm > 0.0 ? bm : 0.0);
        seg_t sg;
        seg_get(pl, k, &sg);
        for (i = 0; i < n; ++i) {
            const double qv = fabs(sg.fp[i]) * rb;
            if (qv > peak_v) peak_v = qv;
        }
        if (k == pl->ks && pl->start_relaxed) continue; /* reported by the flag instead */
        for (i = 0; i < n; ++i) {
            const size_t o = (size_t)k * n + i;
            if (pl->has_tlim && is_lim(p->opt.tau_max[i])) {
                const double r = fabs(pl->dtl[o]) / p->opt.tau_max[i];
                if (r > peak) peak = r;
                if (r > 0.99 * (1.0 - p->opt.tau_margin)) bind_t = 1;
            }
            if (pl->has_alim && is_lim(p->opt.acc_max[i]) && fabs(pl->dta[o]) > 0.99 * pl->am[i])
                bind_a = 1;
        }
        if (k > pl->ks && pl->bv[k] < INFINITY && pl->b[k] > 0.99 * pl->bv[k]) bind_v = 1;
    }
    if (pl->has_nrows) {
        /* the node rows (assemble cached their values): the follower's torque and jerk */
        for (k = pl->ks + 2; k <= pl->ke; ++k)
            for (i = 0; i < n; ++i) {
                const size_t o = (size_t)k * n + i;
                if (node_has(pl, k, i, ROW_TORQUE)) {
                    const double r = fabs(pl->ntl[o]) / p->opt.tau_max[i];
                    if (r > peak) peak = r;
                    if (r > 0.99 * (1.0 - p->opt.tau_margin)) bind_t = 1;
                }
                if (node_has(pl, k, i, ROW_JERK) && fabs(pl->njl[o]) > 0.99 * pl->jm[i]) bind_j = 1;
                if (node_has(pl, k, i, ROW_JERK2) && fabs(pl->nkl[o]) > 0.99 * pl->jm[i]) bind_j = 1;
            }
    }
    if (bind_j) flags |= EBT_FLAG_BIND_JERK;
    if (pl->start_relaxed) flags |= EBT_FLAG_START_RELAXED;
    if (bind_t) flags |= EBT_FLAG_BIND_TORQUE;
    if (bind_a) flags |= EBT_FLAG_BIND_ACCEL;
    if (bind_v) flags |= EBT_FLAG_BIND_VELOCITY;
    if (status == EBT_OK || status == EBT_SHORT_FINISH || status == EBT_SHORT_STOP) flags |= EBT_FLAG_BIND_ENERGY;
    res->time = ev.T;
    res->energy = ev.Wt;
    res->lambda = ns->lam;
    res->s_end = pl->s[pl->ke];
    res->s_start = pl->s[pl->ks];
    res->peak_tau_ratio = peak;
    res->peak_velocity = peak_v;
    res->budget = ns->E;
    res->status = status;
    res->flags = flags;
    res->iterations = pl->job_its;
    res->nodes = pl->ke - pl->ks + 1;
    if (res->energy_least == 0.0) res->energy_least = -1.0;
    if (!isfinite(ev.T) || !isfinite(ev.Wt)) res->status = EBT_ERR_NUMERIC;
    pl->have_plan = res->status >= 0;
    pl->phase = PH_NONE;
    if (res->status >= 0) {
        pl->lam = ns->lam;
        if (status == EBT_SHORT_STOP) pl->ke_target = pl->ke;
    }
    pl->result = *res;
    return res->status;
}

static int32_t job_fail(ebt_planner *pl, int32_t rc, ebt_result *res) {
    pl->phase = PH_NONE;
    res->status = rc;
    res->iterations = pl->job_its;
    res->flags = pl->job_flags;
    return rc;
}

/* One iteration of a fixed-price solve; 1 when that solve is done (converged or out of
 * iterations, or an error in *rc). */
static int inner_step(ebt_planner *pl, int32_t max_it, double tol, int32_t *rc) {
    ebt_newton *ns = &pl->ns;
    int outer;
    const int32_t mode = ns->mode;
    ns->mode = 1;
    *rc = newton_iter(pl, ns, &outer);
    ns->mode = mode;
    pl->job_inner += 1;
    pl->job_its += 1;
    return *rc != 0 || ns->dec < tol * ns->T || pl->job_inner >= max_it;
}

static void search_begin(ebt_planner *pl, double cap) {
    pl->job_k = 0;
    pl->job_lo = 0.0;
    pl->job_hi = INFINITY;
    pl->job_l1 = pl->job_l2 = -1.0;
    pl->job_w1 = pl->job_w2 = 0.0;
    pl->job_inner = 0;
    pl->job_cap = cap;
}

/* The price search after one converged fixed-price solve: 0 W = E, 1 slack (lam = 0, W < E),
 * 2 short (W > E at the cap), -2 out of steps, 3 continue at the new price (nested solves at a
 * fixed price, a safeguarded secant on log lam, the bracket only from converged solves). */
static int32_t search_decide(ebt_planner *pl) {
    ebt_newton *ns = &pl->ns;
    const double tolE = DEF(P(pl)->opt.tol_energy, 1e-4), cap = pl->job_cap;
    const int limited = pl->has_tlim || pl->has_alim || pl->has_vlim;
    const double W = ns->Wt;
    double cand = -1.0;
    if (fabs(W - ns->E) <= tolE * ns->E) return 0;
    if (ns->lam == 0.0 && W <= ns->E) return 1;
    if (ns->dec < 1e-6 * ns->T) {
        if (W > ns->E) pl->job_lo = ns->lam; else pl->job_hi = ns->lam;
    }
    if (!(pl->job_hi > pl->job_lo * (1 + 1e-9))) { pl->job_lo = 0.0; pl->job_hi = INFINITY; }
    if (W > ns->E && ns->lam >= cap) return 2;
    if (++pl->job_k >= 40) return -2;
    pl->job_l1 = pl->job_l2; pl->job_w1 = pl->job_w2; pl->job_l2 = ns->lam; pl->job_w2 = W;
    if (pl->job_l1 > 0 && pl->job_l2 > 0 && pl->job_l1 != pl->job_l2) {
        const double sl = (pl->job_w2 - pl->job_w1) / (log(pl->job_l2) - log(pl->job_l1));
        if (sl < 0) {
            double st = -(pl->job_w2 - ns->E) / sl;
            if (st > 2) st = 2;
            if (st < -2) st = -2;
            cand = pl->job_l2 * exp(st);
        }
    }
    if (cand < 0 && ns->lam > 0.0 && ns->dlam != 0.0 && isfinite(ns->dlam)) {
        /* one point only: the Newton step on the price (dW/dlam from the KKT system) */
        cand = ns->lam + ns->dlam;
        if (cand > 4 * ns->lam) cand = 4 * ns->lam;
        if (cand < 0.25 * ns->lam) cand = 0.25 * ns->lam;
    }
    if (cand < 0) {
        if (ns->lam == 0.0) cand = 1e-3 * cap;
        else cand = W > ns->E ? 4 * ns->lam : 0.25 * ns->lam;
    }
    if (!(cand > pl->job_lo && cand < pl->job_hi)) {
        if (pl->job_lo > 0 && pl->job_hi < INFINITY) cand = sqrt(pl->job_lo * pl->job_hi);
        else if (pl->job_hi < INFINITY) cand = 0.25 * pl->job_hi;
        else cand = 4 * (pl->job_lo > 0 ? pl->job_lo : 1e-6 * cap);
    }
    if (cand > cap) cand = cap;
    if (W < ns->E && limited && cand < 1e-9 * cap) cand = 0.0;
    ns->lam = cand;
    pl->job_inner = 0;
    return 3;
}

static void stop_setup(ebt_planner *pl, int32_t kstop) {
    ebt_newton *ns = &pl->ns;
    int32_t j;
    if (kstop < pl->ks + 2) kstop = pl->ks + 2;
    pl->ke = kstop;
    pl->b[kstop] = 0.0;
    ns->m_valid = 0;
    for (j = pl->ks + 1; j < kstop; ++j) if (pl->b[j] <= 0) pl->b[j] = 1e-12;
    ns->lam = pl->job_lam_cap * 0.1;
    search_begin(pl, pl->job_lam_cap);
    pl->phase = PH_STOP_SEARCH;
}

/* The policy once the budget is found short and the slow plan (at the finish price) is in b. */
static int32_t short_policy(ebt_planner *pl, ebt_result *res) {
    const ebp_params *p = P(pl);
    int32_t policy = p->opt.short_budget;
    pl->lam_fin = pl->ns.lam;
    res->energy_least = pl->job_least;
    if (policy == EBT_POLICY_REFUSE && !(pl->job_flags & EBT_FLAG_COLD_START)) policy = EBT_POLICY_STOP;
    if (policy == EBT_POLICY_FINISH) return finish_result(pl, EBT_SHORT_FINISH, res);
    if (policy == EBT_POLICY_STOP) {
        /* rest where the slow plan's cumulative energy reaches 98 % of the budget, then the
         * fastest plan to rest there within the budget (moved back 10 % at most 6 times) */
        double acc = 0.0;
        int32_t kstop = pl->ks + 2, j, q;
        for (j = pl->ks; j < pl->ke; ++j) {
            seg_t sg;
            double e = 0.0;
            seg_get(pl, j, &sg);
            for (q = 0; q < pl->n; ++q) {
                const double t = pl->tau[(size_t)j * pl->n + q];
                e += sg.ds * (sg.wa[q] * fabs(t) + sg.wl[q] * t);
            }
            acc += e;
            if (acc > 0.98 * pl->ns.E) break;
            kstop = j + 1;
        }
        pl->job_tries = 0;
        stop_setup(pl, kstop);
        return EBT_IN_PROGRESS;
    }
    pl->have_plan = 0;
    pl->lam_fin = 0.0; /* refuse keeps nothing: the next call searches again */
    pl->phase = PH_NONE;
    res->status = EBT_ERR_SHORT;
    res->iterations = pl->job_its;
    res->flags = pl->job_flags;
    pl->result = *res;
    return EBT_ERR_SHORT;
}

/* The budget was found short at the price cap (the least energy is the current W). */
static int32_t short_begin(ebt_planner *pl, ebt_result *res) {
    const ebp_params *p = P(pl);
    ebt_newton *ns = &pl->ns;
    pl->job_least = ns->Wt;
    pl->job_flags |= EBT_FLAG_SHORT;
    if (p->opt.end_deadband > 0.0 && pl->have_plan && !(pl->job_flags & EBT_FLAG_COLD_START)
        && pl->s_start >= 0.95 && ns->Wt - ns->E <= p->opt.end_deadband * pl->budget0) {
        /* a shortfall within the dead band near the end: keep following the current plan */
        pl->phase = PH_HOLD;
        res->status = EBT_SHORT_FINISH;
        res->flags = pl->job_flags | EBT_FLAG_END_DEADBAND;
        res->energy_least = pl->job_least;
        res->iterations = pl->job_its;
        return EBT_SHORT_FINISH;
    }
    if (pl->lam_fin == 0.0 && pl->job_lam_cap < ns->lam) {
        ns->lam = pl->job_lam_cap;
        pl->job_inner = 0;
        pl->phase = PH_PACE;
        return EBT_IN_PROGRESS;
    }
    return short_policy(pl, res);
}

/* Starts a re-plan from (s0, sd0): warm from the previous plan on the same grid, or cold. */
static int32_t job_start(ebt_planner *pl, double s0, double sd0, double budget, int cold, int32_t max_it,
                         ebt_result *res) {
    const ebp_params *p = P(pl);
    const double mu_rel = DEF(p->opt.mu_rel, 1e-4), eps_rel = DEF(p->opt.eps_rel, 1e-3);
    const double cap_rel = DEF(p->opt.lambda_cap, 4.0);
    const int32_t old_ks = pl->ks;
    ebt_newton *ns = &pl->ns;
    int32_t k, i, rc, warm = pl->have_plan && !cold;
    double b0 = sd0 * sd0, T, lam_ref, w0_cold = 0.0;
    if (pl->have_plan) reset_node_s(pl, old_ks);
    if (warm && pl->ke != pl->ke_target) {
        /* an unfinished stop search moved the end: back to the target, nodes beyond kept positive */
        for (k = pl->ke; k < pl->ke_target; ++k) if (!(pl->b[k] > 0.0)) pl->b[k] = 1e-12;
        pl->b[pl->ke_target] = 0.0;
        pl->ns.m_valid = 0;
    }
    set_start(pl, s0, pl->ke_target);
    memset(ns, 0, sizeof(*ns));
    ns->E = budget;
    pl->job_flags = 0;
    pl->job_its = 0;
    pl->job_fast = 0;
    pl->job_inner = 0;
    if (warm && pl->ks >= old_ks) {
        /* the previous plan on the same grid: nodes > ks keep their b, y, z */
        pl->b[pl->ks] = b0;
        if (pl->has_nrows && pl->ks + 1 < pl->ke - 1) {
            /* the follower runs the first segment as planned (switch-step): start its end node inside
             * the segment's limits from the follower's state rather than widen them (relax_start) */
            const double keep = pl->b[pl->ks + 1];
            double lo, hi;
            evals_t ev;
            seg_bounds(pl, pl->ks, b0, 1, 0.995, &lo, &hi);
            if (pl->has_jlim) {
                /* and within 90 % of the start row: the step in sdd at this switch */
                const double ds = pl->s[pl->ks + 1] - pl->s[pl->ks];
                for (i = 0; i < pl->n; ++i) {
                    const double f = fabs(pl->nfp[(size_t)pl->ks * pl->n + i]);
                    if (f > 0.0 && is_lim(p->opt.jerk_max[i])) {
                        const double da = 0.9 * pl->jm[i] * p->dt / f;
                        const double jl = b0 + 2.0 * ds * (pl->sdd0 - da), jh = b0 + 2.0 * ds * (pl->sdd0 + da);
                        if (jl > lo) lo = jl;
                        if (jh < hi) hi = jh;
                    }
                }
            }
            if (lo <= hi && hi > 0.0) {
                if (pl->b[pl->ks + 1] > hi) pl->b[pl->ks + 1] = hi;
                if (pl->b[pl->ks + 1] < lo) pl->b[pl->ks + 1] = lo;
            }
            relax_start(pl);
            if (!isfinite(merit(pl, pl->b, 0.0, 1.0, &ev))) pl->b[pl->ks + 1] = keep; /* not inside: as it was */
        }
        relax_start(pl);
        pl->job_flags |= EBT_FLAG_WARM;
        ns->lam = pl->lam;
        T = profile_time(pl, pl->b);
        if (!isfinite(T)) warm = 0;
    } else {
        warm = 0;
    }
    if (!warm) {
        /* cold: a constant "creep" level bc that spends half of the budget above the slow-motion
         * energy W0 (W at bc -> 0), and the price of the homogeneous case T / (2 (E - W0)) */
        double bc = 1.0, lo = 1e-12, hi = 1e6, Wc, W0 = 0.0;
        evals_t ev;
        int32_t j;
        pl->ke_target = pl->N;
        set_start(pl, s0, pl->N);
        pl->lam_ok = pl->lam_fin = 0.0;
        pl->job_flags |= EBT_FLAG_COLD_START;
        for (i = 0; i < pl->n; ++i) pl->eps[i] = 1e-300; /* |tau| exactly, for the level search */
        for (k = 0; k < 61; ++k) {
            bc = k == 0 ? 1e-12 : sqrt(lo * hi);
            for (j = pl->ks + 1; j < pl->ke; ++j) pl->b[j] = bc;
            pl->b[pl->ks] = b0;
            pl->b[pl->ke] = 0.0;
            merit(pl, pl->b, 0.0, 0.0, &ev);
            Wc = ev.feasible ? ev.Wt : INFINITY;
            if (k == 0) { W0 = Wc; continue; }
            if (!(Wc < W0 + 0.5 * (budget - W0))) hi = bc; else lo = bc;
            if (hi / lo < 1.01) break;
        }
        if (!isfinite(W0)) W0 = 0.0;
        w0_cold = W0;
        for (i = 0; i < pl->n; ++i) { pl->f_tm[i] = pl->tm[i]; pl->f_am[i] = pl->am[i]; }
        rc = initial_profile(pl, b0, bc);
        if (rc) return job_fail(pl, rc, res);
        if (pl->has_jlim) jerk_envelope(pl, b0);
        relax_start(pl);
        /* torque scale for the |tau| smoothing */
        assemble(pl, 0.0, 0.0, &ev);
        for (i = 0; i < pl->n; ++i) {
            double mx = 0.0, mg = 0.0;
            for (k = pl->ks; k < pl->ke; ++k) {
                const size_t o = (size_t)k * pl->n + i;
                if (fabs(pl->tau[o]) > mx) mx = fabs(pl->tau[o]);
                if (k > pl->ks && fabs(pl->ga[o]) > mg) mg = fabs(pl->ga[o]);
            }
            pl->eps[i] = eps_rel * (mx + mg) + 1e-12;
        }
        T = profile_time(pl, pl->b);
        /* a budget at or below the slow-motion energy starts from a high price */
        ns->lam = T / (2 * (budget > 1.05 * w0_cold ? budget - w0_cold : 0.05 * (w0_cold > 0 ? w0_cold : 1.0)));
        ns->mu = 0.1 * T / (pl->ke - pl->ks);
        init_duals(pl, ns->mu);
        /* barrier continuation at the initial price */
        ns->mode = 1;
        while (ns->mu > mu_rel * T / (pl->ke - pl->ks) * 1.0001 && pl->job_its < max_it) {
            int done = 0;
            pl->job_inner = 0;
            while (!done) done = inner_step(pl, 30, 1e-3, &rc);
            if (rc) return job_fail(pl, rc, res);
            T = ns->T;
            ns->mu *= 0.1;
            if (ns->mu < mu_rel * T / (pl->ke - pl->ks)) ns->mu = mu_rel * T / (pl->ke - pl->ks);
        }
    }
    T = profile_time(pl, pl->b);
    ns->mu = mu_rel * T / (pl->ke - pl->ks);
    /* the price of the slowest admissible pace: cap_rel times the price of the last plan that
     * met its budget (or of the cold estimate), frozen once a shortage is found so that
     * successive re-plans keep one pace instead of slowing down without end */
    lam_ref = pl->lam_ok > 0.0 ? pl->lam_ok : (ns->lam > 0.0 ? ns->lam : T / (budget > 0 ? budget : 1e-12));
    pl->job_lam_cap = pl->lam_fin > 0.0 ? pl->lam_fin : cap_rel * lam_ref;
    /* the budget is "short" only if even SEARCH_CAP x the reference price overspends it */
    pl->job_cap = pl->lam_fin > 0.0 ? pl->lam_fin : SEARCH_CAP * lam_ref;
    ns->m_valid = 0;
    ns->last_full = 0;
    if (pl->lam_fin > 0.0 && warm) {
        /* already short: one fixed-price solve tells whether the budget suffices again */
        ns->lam = pl->job_lam_cap;
        pl->job_inner = 0;
        pl->phase = PH_SHORT_CHECK;
    } else if (warm) {
        ns->mode = 0;
        pl->phase = PH_FAST;
    } else {
        pl->job_flags |= EBT_FLAG_FALLBACK;
        search_begin(pl, pl->job_cap);
        pl->phase = PH_SEARCH;
    }
    return EBT_IN_PROGRESS;
}

/* Runs the re-plan for at most max_it Newton iterations. */
static int32_t job_run(ebt_planner *pl, int32_t max_it, ebt_result *res) {
    const ebp_params *p = P(pl);
    const int32_t fast_it = p->opt.fast_iter > 0 ? p->opt.fast_iter : 15;
    const double tolE = DEF(p->opt.tol_energy, 1e-4);
    ebt_newton *ns = &pl->ns;
    const int32_t its0 = pl->job_its;
    int32_t rc = 0, st, outer;
    while (pl->job_its - its0 < max_it) {
        switch (pl->phase) {
        case PH_SHORT_CHECK:
            if (inner_step(pl, 100, INNER_TOL, &rc)) {
                if (rc) return job_fail(pl, rc, res);
                if (ns->Wt > ns->E) {
                    st = short_begin(pl, res);
                    if (st != EBT_IN_PROGRESS) return st;
                } else {
                    pl->lam_fin = 0.0;
                    pl->job_fast = 0;
                    ns->mode = 0;
                    ns->last_full = 0;
                    pl->phase = PH_FAST;
                }
            }
            break;
        case PH_FAST:
            rc = newton_iter(pl, ns, &outer);
            pl->job_its += 1;
            pl->job_fast += 1;
            if (rc) return job_fail(pl, rc, res);
            if (ns->dec < 1e-7 * ns->T && fabs(ns->Wt - ns->E) <= tolE * ns->E) {
                pl->lam_ok = ns->lam;
                return finish_result(pl, EBT_OK, res);
            }
            if (ns->lam == 0.0 && ns->dec < 1e-7 * ns->T && ns->Wt <= ns->E)
                return finish_result(pl, EBT_OK_LIMITED, res);
            if (pl->job_fast >= fast_it) {
                pl->job_flags |= EBT_FLAG_FALLBACK;
                search_begin(pl, pl->job_cap);
                pl->phase = PH_SEARCH;
            }
            break;
        case PH_SEARCH:
            if (inner_step(pl, 100, INNER_TOL, &rc)) {
                if (rc) return job_fail(pl, rc, res);
                st = search_decide(pl);
                if (st == 0) { pl->lam_ok = ns->lam; return finish_result(pl, EBT_OK, res); }
                if (st == 1) return finish_result(pl, EBT_OK_LIMITED, res);
                if (st == -2) return finish_result(pl, EBT_NOT_CONVERGED, res);
                if (st == 2) {
                    st = short_begin(pl, res);
                    if (st != EBT_IN_PROGRESS) return st;
                }
            }
            break;
        case PH_PACE:
            if (inner_step(pl, 100, INNER_TOL, &rc)) {
                if (rc) return job_fail(pl, rc, res);
                st = short_policy(pl, res);
                if (st != EBT_IN_PROGRESS) return st;
            }
            break;
        case PH_STOP_SEARCH:
            if (inner_step(pl, 100, INNER_TOL, &rc)) {
                if (rc) return job_fail(pl, rc, res);
                st = search_decide(pl);
                if (st == 0 || st == 1) {
                    const double least = pl->job_least;
                    finish_result(pl, EBT_SHORT_STOP, res);
                    res->energy_least = least;
                    pl->result.energy_least = least;
                    return res->status;
                }
                if (st == 2 || st == -2) {
                    if (++pl->job_tries >= 6) {
                        const double least = pl->job_least;
                        finish_result(pl, EBT_SHORT_STOP, res);
                        res->energy_least = least;
                        pl->result.energy_least = least;
                        return res->status;
                    }
                    stop_setup(pl, pl->ks + (int32_t)(0.9 * (pl->ke - pl->ks)));
                }
            }
            break;
        default:
            return job_fail(pl, EBT_ERR_ARG, res);
        }
    }
    res->status = EBT_IN_PROGRESS;
    res->flags = pl->job_flags | EBT_FLAG_IN_PROGRESS;
    res->iterations = pl->job_its;
    res->time = ns->T;
    res->energy = ns->Wt;
    res->lambda = ns->lam;
    res->budget = ns->E;
    res->s_start = pl->s[pl->ks];
    res->s_end = pl->s[pl->ke];
    res->nodes = pl->ke - pl->ks + 1;
    return EBT_IN_PROGRESS;
}

int32_t ebt_plan(const ebp_params *p, ebt_planner *pl, double s0, double sd0, double budget, int32_t options,
                 int32_t max_it, ebt_result *res) {
    const int32_t N = pl->N;
    int32_t rc;
    pl->params = p;
    memset(res, 0, sizeof(*res));
    res->energy_least = -1.0;
    if (isfinite(s0) && s0 >= 0.0 && s0 <= 1.0) {
        const double u = s0 * N;
        int32_t g = (int32_t)u;
        if (g > N - 1) g = N - 1;
        res->energy_floor_qs = pl->cfloor[N] - (pl->cfloor[g] + (u - g) * (pl->cfloor[g + 1] - pl->cfloor[g]));
    }
    if (!(isfinite(s0) && isfinite(sd0) && isfinite(budget)) || sd0 < 0 || budget < 0 || s0 < 0 || max_it < 1)
        return res->status = EBT_ERR_ARG;
    if (s0 >= 1.0 - 1.5 * pl->h) return res->status = EBT_ERR_ARG; /* the follower finishes the last plan */
    if ((options & EBT_PLAN_COLD) || pl->phase == PH_NONE || pl->phase == PH_HOLD) {
        rc = job_start(pl, s0, sd0, budget, (options & EBT_PLAN_COLD) != 0, max_it, res);
        if (rc < 0) return rc;
    }
    /* a running re-plan keeps the state and budget it started from (s0, sd0, budget of this
     * call are then not used): it converges as one whole re-plan would, over several ticks */
    return job_run(pl, max_it, res);
}

int32_t ebt_plan_nodes(const ebt_planner *pl, const double **s, const double **b) {
    if (s) *s = pl->s + pl->ks;
    if (b) *b = pl->b + pl->ks;
    return pl->have_plan ? pl->ke - pl->ks + 1 : 0;
}

double ebt_plan_energy(const ebp_params *p, ebt_planner *pl) {
    evals_t ev;
    pl->params = p;
    merit(pl, pl->b, 0.0, 0.0, &ev);
    return ev.Wt;
}

/* ------------------------------------------------------------------ model power */
double ebt_power(const ebp_params *p, double s, double sd, double sdd, double *tau_out) {
    double Pw = 0.0;
    int32_t i;
    for (i = 0; i < p->dim; ++i) {
        sample_t q;
        double tau, pw, cost;
        sample(p, s, i, &q);
        if (p->energy_model == EBP_ENERGY_LINEARIZED) {
            const double qdd = q.fpp * sd * sd + q.fp * sdd;
            Pw += fabs(q.fp * sd) * fabs(qdd);
            if (tau_out) tau_out[i] = p->dyn ? q.m * sdd + q.c * sd * sd + q.nu * sd + q.g : qdd;
            continue;
        }
        tau = q.m * sdd + q.c * sd * sd + q.nu * sd + q.g;
        if (p->coulomb) tau += p->coulomb[i] * tanh(q.fp * sd / p->coulomb_velocity);
        pw = q.fp * sd * tau;
        if (p->regeneration) cost = pw > 0 ? pw : p->regen_efficiency * pw;
        else cost = fabs(pw);
        if (p->copper) cost += p->copper[i] * tau * tau;
        Pw += cost;
        if (tau_out) tau_out[i] = tau;
    }
    return Pw;
}

/* ------------------------------------------------------------------ follower */
/*
 * The follower turns the node values b_k into a motion with continuous sddot (mode smooth):
 *   knots sm[0] = s_start (sddot = the current sddot, so a plan switch does not step it),
 *   sm[j+1] = midpoint of plan segment j with sddot = a_j (the plan's segment acceleration);
 *   between knots sddot is linear in s, hence b~(s) = sdot^2 is a C1 piecewise quadratic with
 *   b~ = B[j] at the knots (B[j+1] = B[j] + (am[j] + am[j+1]) (sm[j+1] - sm[j])), which equals
 *   the plan's b at every midpoint of a uniform grid: torques at the midpoints are the plan's.
 * Where the C1 quadratic would dip towards zero (the plan nearly stops at a node: sddot changes
 * sign there and b_k is small), that interval keeps the plan's piecewise-constant sddot (b
 * linear, positive) - a jerk step there instead of a stall.
 * Jerk: |sdddot| = sdot |d sddot / ds| <= sdot max_k |a_k+1 - a_k| / ds: bounded by the plan
 * and the grid (not limited to a user value).
 * Time integration: RK4 on (s, sdot) with 4 substeps per tick, then sdot is projected onto
 * sqrt(b~(s)) (no drift). After the last midpoint the deceleration is constant, recomputed from
 * the state so that the motion ends exactly at s_end; the stopping instant is found inside the
 * substep analytically.
 */
int64_t ebt_follower_doubles(const ebp_params *p) {
    if (!p || p->opt.nodes < 8) return 0;
    return 8 * (int64_t)(p->opt.nodes + 2);
}

/* Clears the follower's plan copy and path state: at rest at s = 0, nothing loaded. */
static void follower_clear(const ebp_params *p, ebt_follower *f) {
    const size_t cap = (size_t)f->cap;
    double *const views[] = {f->s, f->b, f->sm, f->am, f->bk, f->step, f->cum, f->kc};
    size_t q;
    for (q = 0; q < sizeof(views) / sizeof(views[0]); ++q) memset(views[q], 0, cap * sizeof(double));
    f->tick = 0;
    f->count = 0;
    f->seg = 0;
    f->finished = 0;
    f->loaded = 0;
    f->mode = p->opt.follower;
    f->have_safe = 0;
    f->plan_flags = 0;
    f->lam = 0.0;
    f->energy_plan = 0.0;
    f->time_plan = 0.0;
    f->s_end = 0.0;
    f->s_cur = 0.0;
    f->sd_cur = 0.0;
    f->sdd_cur = 0.0;
    f->t_rest = -1.0;
    f->sddd = 0.0;
    memset(f->q_safe, 0, sizeof(f->q_safe));
    memset(f->tau, 0, sizeof(f->tau));
    f->meas_s = f->meas_sd = 0.0;
    f->meas_set = f->meas_used = 0;
}

int32_t ebt_follower_init(const ebp_params *p, ebt_follower *f, double *work, int64_t work_len) {
    const int64_t need = ebt_follower_doubles(p);
    if (!f || !need || !(p->dt > 0.0)) return EBT_ERR_PARAMS;
    if (!work || work_len < need) return EBT_ERR_WORKSPACE;
    memset(f, 0, sizeof(*f));
    memset(work, 0, (size_t)need * sizeof(double));
    f->dt = p->dt;
    f->cap = p->opt.nodes + 2;
    f->s = work;
    f->b = work + f->cap;
    f->sm = work + 2 * f->cap;
    f->am = work + 3 * f->cap;
    f->bk = work + 4 * f->cap;
    f->step = work + 5 * f->cap;
    f->cum = work + 6 * f->cap;
    f->kc = work + 7 * f->cap;
    f->mode = p->opt.follower;
    f->t_rest = -1.0;
    return 0;
}

/* Model energy of plan segment k with end values (bL, bR), as the planner counts it. */
static double seg_energy(const ebt_planner *pl, int32_t k, double ds, double bL, double bR) {
    const ebp_params *p = P(pl);
    seg_t sg;
    double e = 0.0, d;
    const double bm = 0.5 * (bL + bR);
    int32_t i;
    const int fr = has_fric(pl);
    seg_get(pl, k, &sg);
    for (i = 0; i < pl->n; ++i) {
        /* the coefficients of the grid segment are per its own length: rescale the inertial part */
        const double m = 0.5 * (sg.be[i] - sg.al[i]) * 2 * sg.ds; /* m_i (or f'_i) */
        const double c = sg.be[i] + sg.al[i];                     /* c_i (or f''_i) */
        double tau = m * (bR - bL) / (2 * ds) + c * bm + sg.ga[i];
        if (fr && (sg.nu[i] != 0.0 || p->coulomb)) tau += fric(pl, sg.nu[i], sg.fp[i], i, bm, &d);
        e += ds * (sg.wa[i] * fabs(tau) + sg.wl[i] * tau);
        if (p->copper && p->energy_model == EBP_ENERGY_DYNAMIC)
            e += ds * p->copper[i] * tau * tau / sqrt(bm > 1e-14 ? bm : 1e-14);
    }
    return e;
}

/* Takes the planner's current plan (or iterate); the current sddot is kept (mode smooth). */
/* A plan from an earlier state, spliced at the follower's state (s[0], b[0]): the plan's b at
 * the next nodes assumed the state the re-plan started from, which the follower has since left
 * (after a budget jump the old and the new plan part quickly: measured, a join in one grid step
 * asked 5x the torque limit). So the follower joins the plan where it can reach it within the
 * limits: each node's b is the plan's once a segment at 99 % of the limits reaches it, before that
 * the nearest reachable value (a forward pass from the follower's state, the plan's segment
 * bounds scaled to the segment's length). A plan it cannot join before its last node, or only
 * through a stop, is refused (-1): the current plan, feasible from this state, is kept. */
/* The torque rows of follower node jn (its grid node; the follower's own node spacing) at the
 * follower's b with b_{jn+1} = x: value and slope in x per joint (friction linearised at x0). */
static void splice_node_rows(const ebt_planner *pl, const ebt_follower *f, int32_t j0, int32_t jn, double x,
                             double *v, double *slope) {
    const int32_t kg = pl->ks + j0 + jn - 1; /* the grid node of follower node jn >= 1 */
    const double b3[3] = {f->b[jn - 1], f->b[jn], x};
    nodegeo_t g;
    int32_t i;
    node_geo_len(f->s[jn] - f->s[jn - 1], f->s[jn + 1] - f->s[jn], &g);
    for (i = 0; i < pl->n; ++i) {
        double gr[3];
        v[i] = 0.0;
        slope[i] = 0.0;
        if (!node_has(pl, kg, i, ROW_TORQUE)) continue;
        v[i] = node_eval(pl, kg, i, ROW_TORQUE, &g, b3, 0, gr);
        slope[i] = gr[2];
    }
}

/* Narrows [lo, hi] of b_j so that the torque rows of node j - 1 stay within the splice fraction. */
static void splice_node_bounds(const ebt_planner *pl, const ebt_follower *f, int32_t j0, int32_t j, double *lo,
                               double *hi) {
    double v[EBP_MAX_DIM], sl[EBP_MAX_DIM];
    const double x0 = f->b[j];
    int32_t i;
    splice_node_rows(pl, f, j0, j - 1, x0, v, sl);
    for (i = 0; i < pl->n; ++i) {
        const double L = SPLICE_FRAC_NODES * pl->tm[i];
        if (sl[i] == 0.0) continue;
        {
            const double a = x0 + (L - v[i]) / sl[i], b = x0 + (-L - v[i]) / sl[i];
            const double u = a > b ? a : b, l = a > b ? b : a;
            if (u < *hi) *hi = u;
            if (l > *lo) *lo = l;
        }
    }
}

/* Whether node j's torque rows are within the limits with the plan's b_{j+1} (the join ends). */
static int splice_node_ok(const ebt_planner *pl, const ebt_follower *f, int32_t j0, int32_t j, int32_t m) {
    double v[EBP_MAX_DIM], sl[EBP_MAX_DIM];
    int32_t i;
    if (j + 1 >= m) return 1;
    splice_node_rows(pl, f, j0, j, f->b[j + 1], v, sl);
    for (i = 0; i < pl->n; ++i)
        if (fabs(v[i]) > pl->tm[i] && is_lim(P(pl)->opt.tau_max[i])) return 0;
    return 1;
}

static int splice_join(const ebt_planner *pl, ebt_follower *f, int32_t j0, int32_t m) {
    double bprev = f->b[0];
    int32_t j;
    for (j = 1; j < m - 1; ++j) {
        const int32_t k = pl->ks + j0 + j - 2; /* the plan segment that ends at node j */
        const double ds = f->s[j] - f->s[j - 1], h = pl->s[k + 1] - pl->s[k];
        double lo, hi;
        if (!(ds > 0.0) || !(h > 0.0)) return -1;
        seg_bounds(pl, k, bprev, 1, pl->has_nrows ? SPLICE_FRAC_NODES : 0.99, &lo, &hi);
        if (!(lo <= hi)) return -1; /* no b within the limits from here: not this plan */
        /* bounds on b_j - b_{j-1} = 2 a ds: the segment's acceleration range at this length */
        lo = bprev + (lo - bprev) * ds / h;
        hi = bprev + (hi - bprev) * ds / h;
        if (pl->has_nrows && j >= 2) splice_node_bounds(pl, f, j0, j, &lo, &hi);
        if (f->b[j] >= lo && f->b[j] <= hi && (!pl->has_nrows || splice_node_ok(pl, f, j0, j, m)))
            return 0; /* joined: the plan from here on */
        if (!(lo <= hi)) return -1;
        f->b[j] = f->b[j] > hi ? hi : (f->b[j] < lo ? lo : f->b[j]);
        if (!(f->b[j] > 0.0)) return -1; /* it would stop on the way */
        bprev = f->b[j];
    }
    return -1;
}

static int32_t follower_load(const ebt_planner *pl, ebt_follower *f) {
    const double *ps, *pb;
    const int32_t mp = ebt_plan_nodes(pl, &ps, &pb);
    const double *s = f->s, *b = f->b;
    double gap;
    int32_t j, j0 = 1, m;
    if (mp < 2 || mp > f->cap) return EBT_ERR_ARG;
    if (f->loaded && ps[0] != f->s_cur) {
        /* a plan from another state (a re-plan that took several ticks, or one from the arm's
         * measured state): spliced at the follower's state, its nodes dropped up to there (a first
         * segment of at least half a grid step; the smooth first interval absorbs the difference) */
        while (j0 < mp - 1 && ps[j0] < f->s_cur + 0.5 * pl->h) ++j0;
        /* too close to the plan's end to splice it: the current plan finishes the path */
        if (!(ps[j0] >= f->s_cur + 0.5 * pl->h)) return EBT_ERR_ARG;
        m = mp - j0 + 1;
        f->s[0] = f->s_cur;
        f->b[0] = f->sd_cur * f->sd_cur;
        for (j = j0; j < mp; ++j) { f->s[j - j0 + 1] = ps[j]; f->b[j - j0 + 1] = pb[j]; }
        if (splice_join(pl, f, j0, m) != 0) return EBT_ERR_ARG;
    } else {
        j0 = 1;
        m = mp;
        for (j = 0; j < m; ++j) { f->s[j] = ps[j]; f->b[j] = pb[j]; }
    }
    f->count = m;
    /* energy from each node to the end (the plan's own segments; the spliced first one with
     * the coefficients of the plan segment it lies in) */
    f->cum[m - 1] = 0.0;
    for (j = m - 2; j >= 0; --j)
        f->cum[j] = f->cum[j + 1] + seg_energy(pl, pl->ks + (j == 0 ? j0 - 1 : j + j0 - 1), s[j + 1] - s[j], b[j],
                                               b[j + 1]);
    f->sm[0] = s[0];
    /* the first knot: the current sdd (mode smooth: no step in sdd at a plan switch), or the plan's
     * first segment acceleration: mode switch-step, and a plan from the follower's own state when
     * the planner plans the follower's profile (node rows: torque, jerk; issue 21) - then the
     * follower runs the plan's profile from its first segment on, as planned, and the switch is the
     * one step in sdd the plan bounds (a jerk limit's start row) */
    f->am[0] = (f->loaded && f->mode == EBT_FOLLOW_SMOOTH && (!pl->has_nrows || (pl->has_jlim && ps[0] != s[0])))
                   ? f->sdd_cur
                   : (b[1] - b[0]) / (2 * (s[1] - s[0]));
    f->bk[0] = f->loaded ? f->sd_cur * f->sd_cur : b[0];
    for (j = 0; j < m - 1; ++j) {
        f->sm[j + 1] = 0.5 * (s[j] + s[j + 1]);
        f->am[j + 1] = (b[j + 1] - b[j]) / (2 * (s[j + 1] - s[j]));
    }
    {
        /* how far the plain C1 profile would land from the plan's first midpoint value: the
         * follower closes that gap over the first SPLICE_INTERVALS intervals, not in one (a
         * one-interval correction can call for an sdd, and a torque, beyond the plan's) */
        const double w0 = f->sm[1] - f->sm[0];
        gap = f->bk[0] + (f->am[0] + f->am[1]) * w0 - 0.5 * (b[0] + b[1]);
    }
    for (j = 0; j < m - 1; ++j) {
        /* interval [sm[j], sm[j+1]] contains plan node s[j] (j >= 1); sddot is linear from
         * am[j] to kc[j] at the interval's middle and on to am[j+1], kc[j] chosen so that b~
         * meets the plan's midpoint value (b_j + b_j+1)/2 at sm[j+1]: on a uniform grid that is
         * the plain linear profile, after a plan switch or on the partial first segment it
         * corrects the increment (else the follower drifts off the plan, e.g. to a stall) */
        const double w = f->sm[j + 1] - f->sm[j], half = 0.5 * w;
        const double a0 = f->am[j], a1 = f->am[j + 1];
        const double target = 0.5 * (b[j] + b[j + 1])
                              + (j + 1 < SPLICE_INTERVALS ? gap * (1.0 - (double)(j + 1) / SPLICE_INTERVALS) : 0.0);
        double c = 0.5 * (a0 + a1), bmin = f->bk[j];
        if (w > 0.0) c = 0.5 * (2.0 * (target - f->bk[j]) / w - a0 - a1);
        f->kc[j] = c;
        f->step[j] = 0.0;
        f->bk[j + 1] = target;
        {
            /* the least b~ over the two halves (where sddot crosses zero inside one) */
            const double bh = f->bk[j] + half * (a0 + c);
            if (a0 < 0.0 && c > 0.0) {
                const double x = -a0 / (c - a0) * half;
                const double v = f->bk[j] + 2 * (a0 * x + (c - a0) * x * x / (2 * half));
                if (v < bmin) bmin = v;
            }
            if (bh < bmin) bmin = bh;
            if (c < 0.0 && a1 > 0.0) {
                const double x = -c / (a1 - c) * half;
                const double v = bh + 2 * (c * x + (a1 - c) * x * x / (2 * half));
                if (v < bmin) bmin = v;
            }
            if (target < bmin) bmin = target;
        }
        if (j >= 1 && (f->mode == EBT_FOLLOW_EXACT || bmin < 0.5 * b[j] || !(w > 0.0))) {
            /* the plan's own steps (b linear, positive) where the smooth profile would dip */
            f->step[j] = 1.0;
            f->bk[j + 1] = f->bk[j] + 2 * (a0 * (s[j] - f->sm[j]) + a1 * (f->sm[j + 1] - s[j]));
        } else if (j == 0 && bmin <= 0.0) {
            /* the measured start cannot follow the smooth correction: the plan's own first step */
            f->kc[0] = 0.5 * (a0 + a1);
            f->step[0] = 2.0;
            f->am[0] = a1;
            f->kc[0] = a1;
            f->bk[1] = f->bk[0] + 2 * a1 * w;
            if (!(f->bk[1] > 0.0)) f->bk[1] = target;
        }
    }
    f->s_end = s[m - 1];
    f->seg = 0;
    f->loaded = 1;
    f->finished = 0;
    f->lam = pl->ns.lam;
    f->energy_plan = f->cum[0];
    return 0;
}

/* Remaining model energy of the loaded plan from s (linear inside a segment). */
static double follower_energy_left(const ebt_follower *f, double s) {
    int32_t lo = 0, hi = f->count - 1;
    double w;
    if (f->count < 2) return 0.0;
    if (s <= f->s[0]) return f->cum[0];
    if (s >= f->s[f->count - 1]) return 0.0;
    while (hi - lo > 1) {
        const int32_t mid = (lo + hi) / 2;
        if (f->s[mid] <= s) lo = mid; else hi = mid;
    }
    w = (s - f->s[lo]) / (f->s[lo + 1] - f->s[lo]);
    return f->cum[lo] + w * (f->cum[lo + 1] - f->cum[lo]);
}

/* sddot and b~ at s (interval search starts at the last interval used). */
static double follower_acc(ebt_follower *f, double s, double *bt) {
    const int32_t last = f->count - 1; /* knots 0..last: sm[last] is the last midpoint */
    int32_t j = f->seg;
    if (s >= f->sm[last]) {
        if (bt) *bt = f->bk[last] + 2 * f->am[last] * (s - f->sm[last]);
        return f->am[last];
    }
    while (j < last - 1 && s >= f->sm[j + 1]) ++j;
    while (j > 0 && s < f->sm[j]) --j;
    f->seg = j;
    {
        const double w = f->sm[j + 1] - f->sm[j], x = s - f->sm[j], half = 0.5 * w;
        const double a0 = f->am[j], a1 = f->am[j + 1], c = f->kc[j];
        if (f->step[j] != 0.0) {
            const double xn = f->step[j] > 1.5 ? 0.0 : f->s[j] - f->sm[j];
            if (bt) *bt = x < xn ? f->bk[j] + 2 * a0 * x : f->bk[j] + 2 * (a0 * xn + a1 * (x - xn));
            return x < xn ? a0 : a1;
        }
        if (!(half > 0.0)) {
            if (bt) *bt = f->bk[j];
            return a1;
        }
        if (x < half) {
            if (bt) *bt = f->bk[j] + 2 * (a0 * x + (c - a0) * x * x / (2 * half));
            return a0 + (x / half) * (c - a0);
        }
        {
            const double y = x - half, bh = f->bk[j] + half * (a0 + c);
            if (bt) *bt = bh + 2 * (c * y + (a1 - c) * y * y / (2 * half));
            return c + (y / half) * (a1 - c);
        }
    }
}

/* Model energy per unit of s at (s, b = sdot^2, a = sddot): the integrand of the planner's W. */
static double cost_per_s(const ebp_params *p, double s, double b, double a) {
    double c = 0.0, sd = sqrt(b > 0 ? b : 0.0);
    int32_t i;
    for (i = 0; i < p->dim; ++i) {
        sample_t q;
        sample(p, s, i, &q);
        if (p->energy_model == EBP_ENERGY_LINEARIZED) {
            c += fabs(q.fp) * fabs(q.fpp * b + q.fp * a);
        } else {
            double tau = q.m * a + q.c * b + q.nu * sd + q.g, w;
            if (p->coulomb) tau += p->coulomb[i] * tanh(q.fp * sd / p->coulomb_velocity);
            w = q.fp * tau;
            c += p->regeneration ? (w > 0 ? w : p->regen_efficiency * w) : fabs(w);
            if (p->copper) c += p->copper[i] * tau * tau / (sd > 1e-9 ? sd : 1e-9);
        }
    }
    return c;
}

/* Energy of the executed motion over [sa, sb], integrated in s (Simpson per piece, pieces
 * split at the knots so that sddot is smooth inside each): exact enough even where one tick
 * spans many segments or a near-impulsive segment, unlike a quadrature in time. In the final
 * constant-deceleration region sddot = -dec and b = ba - 2 dec (s - sa). */
static double follower_energy(const ebp_params *p, ebt_follower *f, double sa, double sb, int final, double ba,
                              double dec) {
    double e = 0.0, x = sa;
    int guard = 0;
    if (!(sb > sa)) return 0.0;
    while (x < sb && guard++ < 100000) {
        double y = sb, am, bm_, a0, b0, a1, b1;
        if (final) {
            const double xm = 0.5 * (x + y);
            a0 = a1 = am = -dec;
            b0 = ba - 2 * dec * (x - sa); bm_ = ba - 2 * dec * (xm - sa); b1 = ba - 2 * dec * (y - sa);
            e += (y - x) / 6 * (cost_per_s(p, x, b0, a0) + 4 * cost_per_s(p, xm, bm_, am) + cost_per_s(p, y, b1, a1));
            break;
        }
        {
            /* next knot (or plan node of a step interval) after x */
            int32_t j;
            double xm;
            (void)follower_acc(f, x, NULL);
            j = f->seg;
            if (x < f->sm[f->count - 1]) {
                double nxt = f->sm[j + 1];
                if (f->step[j] != 0.0 && f->step[j] < 1.5 && x < f->s[j]) nxt = f->s[j];
                if (f->step[j] == 0.0 && x < 0.5 * (f->sm[j] + f->sm[j + 1])) nxt = 0.5 * (f->sm[j] + f->sm[j + 1]);
                if (nxt < y) y = nxt;
                if (!(y > x)) y = sb; /* numerical safety */
            }
            xm = 0.5 * (x + y);
            /* evaluate just inside the piece so that a step interval takes the right side */
            a0 = follower_acc(f, x + 1e-12 * (y - x), &b0);
            am = follower_acc(f, xm, &bm_);
            a1 = follower_acc(f, y - 1e-12 * (y - x), &b1);
            e += (y - x) / 6 * (cost_per_s(p, x, b0, a0) + 4 * cost_per_s(p, xm, bm_, am) + cost_per_s(p, y, b1, a1));
        }
        x = y;
    }
    return e;
}

/* Advances the follower one control period; returns the model energy of that motion. */
static double follower_advance(const ebp_params *p, ebt_follower *f) {
    const int32_t sub = 4;
    const double h = f->dt / sub;
    double s = f->s_cur, sd = f->sd_cur, e = 0.0;
    int32_t q;
    for (q = 0; q < sub; ++q) {
        double acc;
        if (f->finished) break;
        if (s >= f->sm[f->count - 1]) {
            /* final constant deceleration, solved analytically: rest exactly at s_end */
            const double rem = f->s_end - s;
            const double dec = rem > 0 ? sd * sd / (2 * rem) : INFINITY;
            const double tstop = dec > 0 && isfinite(dec) ? sd / dec : 0.0;
            const double s_in = s, b_in = sd * sd;
            if (tstop <= h || !(rem > 0)) {
                f->t_rest = (double)f->tick * f->dt + q * h + (rem > 0 ? tstop : 0.0);
                s = f->s_end; sd = 0.0; acc = 0.0; f->finished = 1;
            } else {
                s += sd * h - 0.5 * dec * h * h;
                sd -= dec * h;
                acc = -dec;
            }
            if (isfinite(dec)) e += follower_energy(p, f, s_in, s, 1, b_in, dec);
            f->sdd_cur = acc;
            continue;
        }
        {
            /* RK4 on (s, sd) with sddot = a(s), then sd projected onto sqrt(b~(s)) */
            double bt;
            const double s_in = s, slast = f->sm[f->count - 1];
            const double k1s = sd, k1v = follower_acc(f, s, NULL);
            const double k2s = sd + 0.5 * h * k1v, k2v = follower_acc(f, s + 0.5 * h * k1s, NULL);
            const double k3s = sd + 0.5 * h * k2v, k3v = follower_acc(f, s + 0.5 * h * k2s, NULL);
            const double k4s = sd + h * k3v, k4v = follower_acc(f, s + h * k3s, NULL);
            s += h / 6 * (k1s + 2 * k2s + 2 * k3s + k4s);
            sd += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
            if (s > f->s_end) {
                s = f->s_end; sd = 0; f->finished = 1;
                f->t_rest = (double)f->tick * f->dt + (q + 1) * h;
            }
            acc = f->finished ? 0.0 : follower_acc(f, s, &bt);
            if (!f->finished && bt > 0.0) sd = sqrt(bt);
            if (sd < 0) sd = 0;
            e += follower_energy(p, f, s_in, s < slast ? s : slast, 0, 0, 0);
            if (s > slast) {
                /* the part of this substep beyond the last midpoint, at the final deceleration */
                double bl;
                (void)follower_acc(f, slast, &bl);
                e += follower_energy(p, f, slast, s, 1, bl, -f->am[f->count - 1]);
            }
            f->sdd_cur = acc;
        }
    }
    f->s_cur = s;
    f->sd_cur = sd;
    return e;
}

/* Path jerk at the follower's state: sd dsdd/ds inside a smooth interval, 0 elsewhere. */
static double follower_jerk(ebt_follower *f) {
    const int32_t last = f->count - 1;
    int32_t j;
    double w;
    if (f->finished || f->s_cur >= f->sm[last]) return 0.0;
    (void)follower_acc(f, f->s_cur, NULL);
    j = f->seg;
    if (f->step[j] != 0.0) return 0.0;
    w = 0.5 * (f->sm[j + 1] - f->sm[j]);
    if (!(w > 0.0)) return 0.0;
    if (f->s_cur < f->sm[j] + w) return f->sd_cur * (f->kc[j] - f->am[j]) / w;
    return f->sd_cur * (f->am[j + 1] - f->kc[j]) / w;
}

/* ------------------------------------------------------------------ the control tick */
/* Error exit: hold the last good position at rest (kernel.c's safe setpoint). */
static int32_t safe_out(const ebp_params *p, ebt_follower *f, ebp_output *out, int32_t status) {
    const double s = isfinite(f->s_cur) ? (f->s_cur < 0.0 ? 0.0 : (f->s_cur > 1.0 ? 1.0 : f->s_cur)) : 0.0;
    return ebp_safe_setpoint(p, f->q_safe, f->have_safe, s, s, f->lam, status, out);
}

static void result_to_prediction(const ebp_params *p, const ebt_result *res, ebp_output *out) {
    out->pred.J = res->energy;
    out->pred.e = res->energy - res->budget;
    out->pred.dJ = 0.0;
    out->pred.mu = 0.0;
    out->pred.m = isfinite(res->time) && res->time < 1e9 * p->dt ? (int32_t)ceil(res->time / p->dt) : -1;
    out->pred.flags = res->flags;
    out->pred.evaluations = res->iterations;
}

int32_t ebt_reset(const ebp_params *p, ebt_planner *pl, ebt_follower *f, double budget, ebt_result *res) {
    const int32_t cold = p->opt.cold_iter > 0 ? p->opt.cold_iter : 4000;
    int32_t rc;
    pl->params = p;
    planner_clear(pl);
    pl->budget0 = budget;
    follower_clear(p, f);
    rc = ebt_plan(p, pl, 0.0, 0.0, budget, EBT_PLAN_COLD, cold, res);
    if (rc == EBT_IN_PROGRESS) {
        /* out of iterations: the last iterate (strictly within the limits) is the plan */
        rc = finish_result(pl, EBT_NOT_CONVERGED, res);
    }
    if (rc >= 0) {
        follower_load(pl, f);
        f->plan_flags = res->flags;
        f->time_plan = res->time;
    }
    return rc;
}

int32_t ebt_step(const ebp_params *p, ebt_planner *pl, ebt_follower *f, double budget, ebp_output *out) {
    int32_t i, status = EBP_OK;
    pl->params = p;
    out->flags = 0;
    if (!(isfinite(budget) && budget >= 0.0)) return safe_out(p, f, out, EBP_ERR_INVALID_BUDGET);
    if (!f->loaded) return safe_out(p, f, out, EBP_ERR_SHORT_BUDGET);
    if (!(isfinite(f->s_cur) && isfinite(f->sd_cur) && isfinite(f->sdd_cur)))
        return safe_out(p, f, out, EBP_ERR_INVALID_STATE);
    if (f->finished) {
        /* at rest at the end of the plan: hold it */
        ebp_path_setpoint(p, f->s_end, 0.0, 0.0, out);
        for (i = 0; i < p->dim; ++i) f->q_safe[i] = out->q[i];
        f->have_safe = 1;
        out->s = f->s_end;
        out->sd = 0.0;
        out->sdd = 0.0;
        out->v = f->lam;
        out->energy_tick = 0.0;
        out->flags = f->plan_flags;
        f->tick += 1;
        status = f->s_end >= 1.0 - 1e-12 ? EBP_FINISHED : EBP_STOPPED;
        out->status = status;
        return status;
    }
    /* the setpoint of this tick: the path state at its start */
    out->s = f->s_cur;
    out->sd = f->sd_cur;
    out->sdd = f->sdd_cur;
    ebp_path_setpoint(p, f->s_cur, f->sd_cur, f->sdd_cur, out);
    ebt_power(p, f->s_cur, f->sd_cur, f->sdd_cur, f->tau);
    /* a re-plan every predict_every ticks, resumed at every tick while unfinished (anytime) */
    if (f->s_cur < 1.0 - (pl->has_nrows ? END_SEGMENTS_NODES : 1.5) * pl->h && pl->phase != PH_HOLD
        && (pl->phase != PH_NONE || (f->tick > 0 && f->tick % p->predict_every == 0))) {
        ebt_result res;
        const int32_t its = p->opt.iter_budget > 0 ? p->opt.iter_budget : 8;
        if (pl->phase == PH_NONE && pl->lam == 0.0 && pl->have_plan) {
            /* the plan followed had a slack budget (price 0) and now overspends it (a budget
             * drop): the re-plan starts from the price of the homogeneous case T / (2 (E - F)),
             * F the quasi-static floor left, instead of from 0 (where its price steps, relative,
             * cannot leave 0) */
            const double Wf = follower_energy_left(f, f->s_cur);
            if (Wf > budget * (1.0 + DEF(p->opt.tol_energy, 1e-4))) {
                const double u = f->s_cur * pl->N;
                int32_t g = (int32_t)u;
                double rem;
                if (g > pl->N - 1) g = pl->N - 1;
                rem = pl->cfloor[pl->N] - (pl->cfloor[g] + (u - g) * (pl->cfloor[g + 1] - pl->cfloor[g]));
                pl->lam = pl->result.time / (2.0 * (budget > 1.05 * rem ? budget - rem : 0.05 * budget + 1e-300));
            }
        }
        double s0 = f->s_cur, sd0 = f->sd_cur;
        if (pl->phase == PH_NONE) {
            /* a new re-plan: from the arm's measured state when the caller gave one (a valid one:
             * on the path, ahead of the plan's last 1.5 segments, moving forward), else from the
             * setpoint's; consumed here either way */
            f->meas_used = 0;
            if (f->meas_set && isfinite(f->meas_s) && isfinite(f->meas_sd) && f->meas_s >= 0.0
                && f->meas_s < 1.0 - 1.5 * pl->h && f->meas_sd >= 0.0) {
                s0 = f->meas_s;
                sd0 = f->meas_sd;
                f->meas_used = 1;
            }
            f->meas_set = 0;
            pl->sdd0 = f->sdd_cur; /* the start row: the step in sdd at the switch */
        }
        const int32_t rc = ebt_plan(p, pl, s0, sd0, budget, 0, its, &res);
        if (rc >= 0 && rc != EBT_IN_PROGRESS && !(res.flags & EBT_FLAG_END_DEADBAND)) {
            if (follower_load(pl, f) == 0) {
                f->plan_flags = res.flags;
                f->time_plan = res.time;
                result_to_prediction(p, &res, out);
                status = EBP_PREDICTED;
            }
        } else if (rc == EBT_IN_PROGRESS) {
            /* anytime: unfinished after this tick's iterations; the previous plan is followed */
            out->flags |= EBT_FLAG_IN_PROGRESS;
        } else if (rc == EBT_SHORT_FINISH && (res.flags & EBT_FLAG_END_DEADBAND)) {
            f->plan_flags |= EBT_FLAG_END_DEADBAND;
        }
        /* an error of the re-plan (e.g. numeric) keeps the previous, still feasible, plan */
    }
    f->sddd = follower_jerk(f);
    out->energy_tick = follower_advance(p, f);
    out->v = f->lam;
    out->flags |= f->plan_flags;
    for (i = 0; i < p->dim; ++i)
        if (!(isfinite(out->q[i]) && isfinite(out->qd[i]) && isfinite(out->qdd[i])))
            return safe_out(p, f, out, EBP_ERR_NUMERIC);
    if (!isfinite(out->energy_tick) || !isfinite(f->s_cur) || !isfinite(f->sd_cur))
        return safe_out(p, f, out, EBP_ERR_NUMERIC);
    for (i = 0; i < p->dim; ++i) f->q_safe[i] = out->q[i];
    f->have_safe = 1;
    f->tick += 1;
    out->status = status;
    return status;
}
