/*
 * ebplan planner kernel: see kernel.h for the conventions. Plain C99, no allocation, no I/O.
 *
 * Thesis references: lifted system eq. 2.27; energy of the linearized system eq. 3.19 and its
 * discretizations eq. 4.2 / 4.7; Newton update eq. 3.3 / 3.25; fixed-gain update eq. 3.29 / 4.5;
 * Armijo rule eq. 3.27-3.28; receding horizon Algorithm 1 / 2 with Remark 7.
 */
#define EBP_ABI_IMPLEMENTATION /* ebp_abi_field, ebp_abi_constant (kernel_abi.h) are defined here */
#include "kernel.h"
#include "timing.h"

#include <math.h>
#include <stddef.h>

int32_t ebp_version(void) { return EBP_KERNEL_VERSION; }

static int finite3(const double z[3]) {
    return isfinite(z[0]) && isfinite(z[1]) && isfinite(z[2]);
}

static double sgn(double x) { return (x > 0.0) - (x < 0.0); }

/* ------------------------------------------------------------------------------------------ */
/* Cubic Hermite interpolation on the uniform s grid.                                          */

void ebp_hermite_basis_at(int32_t grid_n, double s, ebp_hermite_basis *b, int32_t with_slope) {
    const int32_t last = grid_n - 1;
    const double h = 1.0 / (double)last, inv_h = (double)last;
    double u;
    int32_t g;
    if (!(s > 0.0)) s = 0.0; /* also maps NaN to 0: callers validate before */
    if (s > 1.0) s = 1.0;
    u = s * (double)last;
    g = (int32_t)u;
    if (g > last - 1) g = last - 1;
    {
        const double t = u - (double)g, t2 = t * t, t3 = t2 * t;
        b->g = g;
        b->h = h;
        b->b00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        b->b10 = (t3 - 2.0 * t2 + t) * h;
        b->b01 = -2.0 * t3 + 3.0 * t2;
        b->b11 = (t3 - t2) * h;
        if (!with_slope) return;
        b->d00 = (6.0 * t2 - 6.0 * t) * inv_h;
        b->d10 = 3.0 * t2 - 4.0 * t + 1.0;
        b->d01 = (-6.0 * t2 + 6.0 * t) * inv_h;
        b->d11 = 3.0 * t2 - 2.0 * t;
    }
}

static void basis_at(const ebp_params *p, double s, ebp_hermite_basis *b, int with_slope) {
    ebp_hermite_basis_at(p->grid_n, s, b, with_slope);
}

double ebp_hermite(const double *table, int32_t ncol, int32_t n, const ebp_hermite_basis *b, int32_t k, int32_t i,
                   double *dval) {
    const double *r0 = table + ((size_t)b->g * ncol) * n;
    const double *r1 = r0 + (size_t)ncol * n;
    const double y0 = r0[k * n + i], y1 = r1[k * n + i];
    const double dy0 = r0[(k + 1) * n + i], dy1 = r1[(k + 1) * n + i];
    if (dval) *dval = b->d00 * y0 + b->d10 * dy0 + b->d01 * y1 + b->d11 * dy1;
    return b->b00 * y0 + b->b10 * dy0 + b->b01 * y1 + b->b11 * dy1;
}

/* Value and s-derivative of column k (with derivative column k+1) of a [G][ncol][n] table. */
static void hermite(const double *table, int32_t ncol, int32_t n, const ebp_hermite_basis *b,
                    int32_t k, int32_t i, double *val, double *dval) {
    *val = ebp_hermite(table, ncol, n, b, k, i, dval);
}

void ebp_path_eval(const ebp_params *p, double s, double *f, double *fp, double *fpp) {
    ebp_hermite_basis b;
    int32_t i;
    basis_at(p, s, &b, 0);
    for (i = 0; i < p->dim; ++i) {
        hermite(p->path, EBP_PATH_COLUMNS, p->dim, &b, 0, i, &f[i], NULL);
        hermite(p->path, EBP_PATH_COLUMNS, p->dim, &b, 1, i, &fp[i], NULL);
        hermite(p->path, EBP_PATH_COLUMNS, p->dim, &b, 2, i, &fpp[i], NULL);
    }
}

void ebp_path_setpoint(const ebp_params *p, double s, double sd, double sdd, ebp_output *out) {
    double fp[EBP_MAX_DIM], fpp[EBP_MAX_DIM];
    int32_t i;
    ebp_path_eval(p, s, out->q, fp, fpp);
    for (i = 0; i < p->dim; ++i) {
        out->qd[i] = fp[i] * sd;
        out->qdd[i] = fpp[i] * sd * sd + fp[i] * sdd;
    }
}

int32_t ebp_safe_setpoint(const ebp_params *p, const double *q_safe, int32_t have_safe, double s_path, double s_out,
                          double v, int32_t status, ebp_output *out) {
    int32_t i;
    if (have_safe) {
        for (i = 0; i < p->dim; ++i) out->q[i] = q_safe[i];
    } else {
        /* no good setpoint yet: where the path state says the robot is */
        double fp[EBP_MAX_DIM], fpp[EBP_MAX_DIM];
        ebp_path_eval(p, s_path, out->q, fp, fpp);
    }
    for (i = 0; i < p->dim; ++i) { out->qd[i] = 0.0; out->qdd[i] = 0.0; }
    out->s = s_out;
    out->sd = 0.0;
    out->sdd = 0.0;
    out->v = isfinite(v) ? v : 0.0;
    out->energy_tick = 0.0;
    out->status = status;
    return status;
}

/* ------------------------------------------------------------------------------------------ */
/* One horizon sample: the summand g_j of J and its partial derivative in v (horizon fixed).  */

static double sample_term(const ebp_params *p, const double z[3], const double *gam, double *dg) {
    const double s = z[0], sd = z[1], sdd = z[2];
    const int32_t n = p->dim;
    const int want = dg != NULL;
    const double sv = want ? gam[0] : 0.0, sdv = want ? gam[1] : 0.0, sddv = want ? gam[2] : 0.0;
    ebp_hermite_basis b;
    double E = 0.0, dE = 0.0;
    int32_t i;
    basis_at(p, s, &b, want || p->energy_model == EBP_ENERGY_DYNAMIC);
    if (p->energy_model == EBP_ENERGY_LINEARIZED) {
        for (i = 0; i < n; ++i) {
            double fp, fp_s = 0.0, fpp, fpp_s = 0.0, a;
            hermite(p->path, EBP_PATH_COLUMNS, n, &b, 1, i, &fp, want ? &fp_s : NULL);
            hermite(p->path, EBP_PATH_COLUMNS, n, &b, 2, i, &fpp, want ? &fpp_s : NULL);
            a = fpp * sd * sd + fp * sdd; /* qdd_d of the unit-mass model */
            E += fabs(fp) * fabs(a);
            if (want) {
                const double dfp = fp_s * sv, dfpp = fpp_s * sv;
                const double da = dfpp * sd * sd + 2.0 * fpp * sd * sdv + dfp * sdd + fp * sddv;
                dE += sgn(fp) * dfp * fabs(a) + fabs(fp) * sgn(a) * da;
            }
        }
        if (p->energy_sum == EBP_SUM_INTEGRAL) {
            if (want) *dg = (sdv * E + sd * dE) * p->dt;
            return sd * E * p->dt;
        }
        if (want) *dg = dE;
        return E;
    }
    /* Full dynamics along the path: tau = m sdd + c sd^2 + b sd + g (b: viscous friction
     * B f'; g: gravity plus Coulomb friction Tc sign(f'), valid for sd > 0 -- or, with the
     * coulomb array, Tc tanh(f' sd / v_c) as the plant's smoothed friction); power
     * P = f' sd tau [W]. */
    for (i = 0; i < n; ++i) {
        double fp, fp_s, m, m_s, c, c_s, g, g_s, bv, bv_s, tau, P, cost, th = 0.0;
        hermite(p->path, EBP_PATH_COLUMNS, n, &b, 1, i, &fp, &fp_s);
        hermite(p->dyn, EBP_DYN_ROWS, n, &b, 0, i, &m, &m_s);
        hermite(p->dyn, EBP_DYN_ROWS, n, &b, 2, i, &c, &c_s);
        hermite(p->dyn, EBP_DYN_ROWS, n, &b, 4, i, &g, &g_s);
        hermite(p->dyn, EBP_DYN_ROWS, n, &b, 6, i, &bv, &bv_s);
        tau = m * sdd + c * sd * sd + bv * sd + g;
        if (p->coulomb) {
            th = tanh(fp * sd / p->coulomb_velocity);
            tau += p->coulomb[i] * th;
        }
        P = fp * sd * tau;
        if (p->regeneration) cost = P > 0.0 ? P : p->regen_efficiency * P;
        else cost = fabs(P);
        if (p->copper) cost += p->copper[i] * tau * tau;
        E += cost;
        if (want) {
            double dtau = m_s * sv * sdd + m * sddv + c_s * sv * sd * sd
                          + 2.0 * c * sd * sdv + bv_s * sv * sd + bv * sdv + g_s * sv;
            if (p->coulomb)
                dtau += p->coulomb[i] * (1.0 - th * th) * (fp_s * sv * sd + fp * sdv) / p->coulomb_velocity;
            const double dP = fp_s * sv * sd * tau + fp * sdv * tau + fp * sd * dtau;
            double dcost;
            if (p->regeneration) dcost = P > 0.0 ? dP : p->regen_efficiency * dP;
            else dcost = sgn(P) * dP;
            if (p->copper) dcost += 2.0 * p->copper[i] * tau * dtau;
            dE += dcost;
        }
    }
    if (want) *dg = dE * p->dt;
    return E * p->dt;
}

double ebp_tick_energy(const ebp_params *p, const double z[3]) {
    return sample_term(p, z, NULL, NULL);
}

/* z_j = Phi_j z + Gamma_j v */
static void state_at(const ebp_params *p, int32_t j, const double z[3], double v, double zj[3]) {
    const double *P = p->phi + (size_t)j * 9;
    const double *G = p->gamma + (size_t)j * 3;
    zj[0] = P[0] * z[0] + P[1] * z[1] + P[2] * z[2] + G[0] * v;
    zj[1] = P[3] * z[0] + P[4] * z[1] + P[5] * z[2] + G[1] * v;
    zj[2] = P[6] * z[0] + P[7] * z[1] + P[8] * z[2] + G[2] * v;
}

static double s_at(const ebp_params *p, int32_t j, const double z[3], double v) {
    const double *P = p->phi + (size_t)j * 9;
    return P[0] * z[0] + P[1] * z[1] + P[2] * z[2] + p->gamma[(size_t)j * 3] * v;
}

/* Accumulates the summand at sample j with quadrature weight w. */
static void add_node(const ebp_params *p, int32_t j, const double z[3], double v, double w,
                     int want, double *J, double *dJ, double *g_out) {
    double zj[3], dg = 0.0, g;
    state_at(p, j, z, v, zj);
    g = sample_term(p, zj, p->gamma + (size_t)j * 3, want ? &dg : NULL);
    *J += w * g;
    if (want) *dJ += w * dg;
    if (g_out) *g_out = g;
}

/* Derivative of the horizon end: m moves when v moves (the total derivative adds -g_end ds/dv /
 * (ds/dj) at the crossing of s = 1, found by linear interpolation between samples m-1 and m). */
static double end_term(const ebp_params *p, int32_t m, const double z[3], double v, double g_end) {
    const double sa = s_at(p, m - 1, z, v), sb = s_at(p, m, z, v);
    const double ds = sb - sa;
    double frac, sv;
    if (!(ds > 0.0)) return 0.0;
    frac = (1.0 - sa) / ds;
    sv = p->gamma[(size_t)(m - 1) * 3] + frac * (p->gamma[(size_t)m * 3] - p->gamma[(size_t)(m - 1) * 3]);
    return -g_end * sv / ds;
}

/* Advances a node by the q-sample transition: z_{c+q} = Phi_q z_c + Gamma_q v and
 * Gamma_{c+q} = Phi_q Gamma_c + Gamma_q (no scattered table reads along the horizon). */
static void advance(const double *Pq, const double *Gq, double v, double zc[3], double gc[3]) {
    double zn[3], gn[3];
    int32_t r;
    for (r = 0; r < 3; ++r) {
        zn[r] = Pq[3 * r] * zc[0] + Pq[3 * r + 1] * zc[1] + Pq[3 * r + 2] * zc[2] + Gq[r] * v;
        gn[r] = Pq[3 * r] * gc[0] + Pq[3 * r + 1] * gc[1] + Pq[3 * r + 2] * gc[2] + Gq[r];
    }
    for (r = 0; r < 3; ++r) { zc[r] = zn[r]; gc[r] = gn[r]; }
}

/* Strided quadrature of sum_{j=0}^{L} g_j (derivative = 0) or of its v-derivative
 * (derivative = 1) on about `nodes` nodes spaced q = L / nodes samples apart.
 * sum_{j=0}^{L} g_j = int_0^L g dj + (g_0 + g_L)/2 + O(g') (Euler-Maclaurin): composite Simpson
 * on [0, 2Kq], the trapezoid on the remaining (< 2q) stretch to L, plus the half end values.
 * Simpson matters: the summand is a sum of |.| humps (40 on the ten-turn RR path) and the
 * trapezoid's O(h^2) error on them is ten times Simpson's at 1024 nodes. With q = 1 the
 * samples are summed exactly. Writes the summand at L into *g_end. */
static double strided_sum(const ebp_params *p, const double z[3], double v, int32_t L,
                          int32_t nodes, int derivative, double *g_end) {
    double acc = 0.0, zc[3], gc[3], val, dval, first, last;
    int32_t q = L / nodes, k, pairs, j;
    const double *Pq, *Gq;
#define TERM() (val = sample_term(p, zc, gc, derivative ? &dval : NULL), derivative ? dval : val)
    zc[0] = z[0]; zc[1] = z[1]; zc[2] = z[2];
    gc[0] = gc[1] = gc[2] = 0.0;
    first = TERM();
    if (L == 0) { *g_end = val; return first; }
    if (q <= 1) { /* exact sum */
        acc = first;
        for (j = 1; j <= L; ++j) {
            state_at(p, j, z, v, zc);
            val = sample_term(p, zc, p->gamma + (size_t)j * 3, derivative ? &dval : NULL);
            acc += derivative ? dval : val;
        }
        *g_end = val;
        return acc;
    }
    Pq = p->phi + (size_t)q * 9;
    Gq = p->gamma + (size_t)q * 3;
    pairs = (L / q) / 2;
    last = first;
    j = 0;
    if (pairs >= 1) {
        acc += first;
        for (k = 1; k <= 2 * pairs; ++k) {
            advance(Pq, Gq, v, zc, gc);
            last = TERM();
            acc += (k == 2 * pairs ? 1.0 : (k & 1 ? 4.0 : 2.0)) * last;
        }
        acc *= (double)q / 3.0;
        j = 2 * pairs * q;
    }
    while (j < L) {
        const int32_t step = q < L - j ? q : L - j;
        double now;
        if (j + step == L) {
            state_at(p, L, z, v, zc);
            gc[0] = p->gamma[(size_t)L * 3];
            gc[1] = p->gamma[(size_t)L * 3 + 1];
            gc[2] = p->gamma[(size_t)L * 3 + 2];
        } else {
            advance(Pq, Gq, v, zc, gc);
        }
        now = TERM();
        acc += 0.5 * (double)step * (last + now);
        last = now;
        j += step;
    }
#undef TERM
    *g_end = val;
    return acc + 0.5 * (first + last);
}

/* Strided energy: locates the horizon end m (first s_j >= 1) on a coarse grid of about
 * m_hint / nodes samples (bisection inside the bracketing segment), then sums the summand on
 * about `nodes` quadrature nodes. *m_out is -1 when s stays below 1 within horizon_max. */
static double strided_energy(const ebp_params *p, const double z[3], double v, int32_t m_hint,
                             int32_t nodes, int32_t *m_out) {
    const int32_t M = p->horizon_max;
    int32_t r = (m_hint > 0 ? m_hint : M) / nodes, lo = 0, hi = -1, c, L;
    double g_end;
    if (r < 1) r = 1;
    if (s_at(p, 0, z, v) >= 1.0) {
        hi = 0;
    } else {
        /* coarse search by the r-step recursion: rows of Phi_j r samples apart are scattered
         * over the whole table (megabytes at long horizons), the recursion touches none */
        const double *Pr = p->phi + (size_t)r * 9, *Gr = p->gamma + (size_t)r * 3;
        double zc[3], gc[3] = {0.0, 0.0, 0.0};
        zc[0] = z[0]; zc[1] = z[1]; zc[2] = z[2];
        for (c = r;; c += r) {
            double s;
            if (c >= M) {
                c = M;
                s = s_at(p, M, z, v);
            } else {
                advance(Pr, Gr, v, zc, gc);
                s = zc[0];
            }
            if (s >= 1.0) { hi = c; break; }
            lo = c;
            if (c == M) break;
        }
    }
    if (hi > 0) {
        while (hi - lo > 1) {
            const int32_t mid = lo + (hi - lo) / 2;
            if (s_at(p, mid, z, v) >= 1.0) hi = mid; else lo = mid;
        }
    }
    *m_out = hi;
    L = (hi >= 0 ? hi : M + 1) - 1; /* last summed sample */
    return L >= 0 ? strided_sum(p, z, v, L, nodes, 0, &g_end) : 0.0;
}

void ebp_predict(const ebp_params *p, const double z[3], double v, int32_t m_hint,
                 ebp_prediction *out) {
    const int32_t M = p->horizon_max;
    const int want = p->update_rule == EBP_UPDATE_NEWTON;
    int want_end = 1;
    double J = 0.0, dJ = 0.0, g_last = 0.0;
    int32_t m = -1, j, flags = 0;

    out->evaluations = 1;
    if (p->stride_nodes <= 0) {
        /* Exact: every sample until s reaches 1 (Algorithm 1, line 2-3). */
        for (j = 0; j <= M; ++j) {
            if (s_at(p, j, z, v) >= 1.0) { m = j; break; }
            add_node(p, j, z, v, 1.0, want, &J, &dJ, &g_last);
        }
    } else {
        /* Strided: the energy on about stride_nodes quadrature nodes. dJ/dv is the central
         * secant of that energy over v(1 +- 1%), on a quarter as many nodes: the pointwise derivative
         * of a coarse quadrature is noisy, because every |.| kink of the summand that a node
         * crosses changes its slope, while the secant is smooth and includes the motion of the
         * horizon end (so no end term is added). */
        J = strided_energy(p, z, v, m_hint, p->stride_nodes, &m);
        if (want) {
            int32_t m_plus, m_minus, nd = p->stride_nodes / 4;
            const double dv = 0.01 * fabs(v) + 1e-12;
            if (nd < 16) nd = 16;
            dJ = (strided_energy(p, z, v + dv, m, nd, &m_plus)
                  - strided_energy(p, z, v - dv, m, nd, &m_minus)) / (2.0 * dv);
            want_end = 0;
        }
    }
    if (m < 0) {
        m = M + 1;
        flags |= EBP_FLAG_HORIZON_TRUNCATED;
    } else if (want && want_end && p->derivative == EBP_DERIV_TOTAL && m >= 1) {
        dJ += end_term(p, m, z, v, g_last);
    }
    out->J = J;
    out->dJ = dJ;
    out->m = m;
    out->flags = flags;
    out->e = 0.0;
    out->mu = 0.0;
}

static double clamp_v(const ebp_params *p, double v, int32_t *flags) {
    if (v <= p->v_min) { *flags |= EBP_FLAG_V_AT_MIN; return p->v_min; }
    if (v >= p->v_max) { *flags |= EBP_FLAG_V_AT_MAX; return p->v_max; }
    return v;
}

int32_t ebp_update(const ebp_params *p, const double z[3], double *v, double budget,
                   int32_t m_hint, ebp_prediction *out) {
    double e, step, mu = p->mu, v0 = *v, vc = v0;
    int32_t flags, b, evaluations = 1;
    if (!(isfinite(budget) && budget >= 0.0)) return EBP_ERR_INVALID_BUDGET;
    if (!(finite3(z) && isfinite(v0))) return EBP_ERR_INVALID_STATE;
    ebp_predict(p, z, v0, m_hint, out);
    e = out->J - budget;
    out->e = e;
    flags = out->flags;
    if (!isfinite(e)) { out->flags = flags; return EBP_ERR_NUMERIC; }
    if (p->freeze_ticks > 0 && out->m < p->freeze_ticks) {
        /* Terminal phase: J and dJ/dv both tend to 0, so e/dJ is ill-conditioned and the
         * measured budget lags the motion by a tick or two; keep the pace to the end. */
        out->flags = flags | EBP_FLAG_FROZEN;
        out->mu = 0.0;
        return 0;
    }
    if (p->update_rule == EBP_UPDATE_NEWTON) {
        if (!(out->dJ > 0.0 && isfinite(out->dJ))) {
            /* The pointwise derivative is unusable where J(v) is nearly flat (e.g. gravity work
             * that does not depend on speed): every |.| kink a sample crosses bends J, and the
             * noise then swamps the true slope. Fall back to the central secant over
             * v(1 +- 1 %), which averages the kinks out. */
            ebp_prediction up, down;
            const double dv = 0.01 * fabs(v0) + 1e-12;
            double dJ;
            ebp_predict(p, z, v0 + dv, out->m, &up);
            ebp_predict(p, z, v0 - dv, out->m, &down);
            evaluations += 2;
            dJ = (up.J - down.J) / (2.0 * dv);
            flags |= EBP_FLAG_SECANT;
            if (!(dJ > 0.0 && isfinite(dJ))) {
                out->flags = flags | EBP_FLAG_BAD_DERIVATIVE;
                out->evaluations = evaluations;
                out->mu = 0.0;
                return 0;
            }
            out->dJ = dJ;
        }
        step = e / out->dJ;
    } else {
        step = e;
    }
    if (!p->armijo) {
        vc = clamp_v(p, v0 - mu * step, &flags);
    } else if (e != 0.0) {
        /* Backtracking on the predicted error at the same state and budget (eq. 3.27-3.28). */
        int accepted = 0;
        ebp_prediction trial;
        for (b = 0; b <= p->armijo_max_backtracks; ++b) {
            int32_t cflags = 0;
            vc = clamp_v(p, v0 - mu * step, &cflags);
            if (vc == v0) { flags |= cflags; accepted = 1; break; } /* pinned at a bound */
            ebp_predict(p, z, vc, out->m, &trial);
            ++evaluations;
            if (fabs(trial.J - budget) < (1.0 - p->armijo_delta * mu) * fabs(e)) {
                flags |= cflags;
                accepted = 1;
                break;
            }
            mu *= p->armijo_sigma;
        }
        if (!accepted) { vc = v0; flags |= EBP_FLAG_ARMIJO_REJECTED; mu = 0.0; }
    }
    *v = vc;
    out->mu = mu;
    out->flags = flags;
    out->evaluations = evaluations;
    return 0;
}

int32_t ebp_check_params(const ebp_params *p) {
    int32_t k;
    if (!p || p->dim < 1 || p->dim > EBP_MAX_DIM || p->grid_n < 2 || p->horizon_max < 1)
        return EBP_ERR_INVALID_PARAMS;
    if (p->timing == EBP_TIMING_OPTIMAL) /* the optimal timing's own checks (timing.c) */
        return ebt_check_params(p) == 0 && p->phi && p->gamma ? 0 : EBP_ERR_INVALID_PARAMS;
    if (p->timing != EBP_TIMING_THESIS) return EBP_ERR_INVALID_PARAMS;
    if (!p->path || !p->phi || !p->gamma) return EBP_ERR_INVALID_PARAMS;
    if (p->predict_every < 1 || p->stride_nodes < 0 || p->armijo_max_backtracks < 0 || p->freeze_ticks < 0)
        return EBP_ERR_INVALID_PARAMS;
    if (!(p->dt > 0.0) || !(p->mu > 0.0) || !isfinite(p->mu)) return EBP_ERR_INVALID_PARAMS;
    if (!(p->v_min < p->v_max) || !isfinite(p->v_min) || !isfinite(p->v_max))
        return EBP_ERR_INVALID_PARAMS;
    if (p->armijo && !(p->armijo_sigma > 0.0 && p->armijo_sigma < 1.0 && p->armijo_delta >= 0.0))
        return EBP_ERR_INVALID_PARAMS;
    if (p->energy_model == EBP_ENERGY_DYNAMIC) {
        if (!p->dyn || p->energy_sum != EBP_SUM_INTEGRAL) return EBP_ERR_INVALID_PARAMS;
        if (!(p->regen_efficiency >= 0.0 && p->regen_efficiency <= 1.0)) return EBP_ERR_INVALID_PARAMS;
        if (p->coulomb) {
            if (!(p->coulomb_velocity > 0.0 && isfinite(p->coulomb_velocity))) return EBP_ERR_INVALID_PARAMS;
            for (k = 0; k < p->dim; ++k)
                if (!(p->coulomb[k] >= 0.0 && isfinite(p->coulomb[k]))) return EBP_ERR_INVALID_PARAMS;
        }
    } else if (p->energy_model != EBP_ENERGY_LINEARIZED) {
        return EBP_ERR_INVALID_PARAMS;
    }
    for (k = 0; k < 9; ++k) if (!isfinite(p->ad[k])) return EBP_ERR_INVALID_PARAMS;
    for (k = 0; k < 3; ++k) if (!isfinite(p->bd[k])) return EBP_ERR_INVALID_PARAMS;
    return 0;
}

int32_t ebp_reset(const ebp_params *p, ebp_state *st, const double z[3], double v) {
    int32_t i;
    if (!(finite3(z) && isfinite(v))) return EBP_ERR_INVALID_STATE;
    st->z[0] = z[0];
    st->z[1] = z[1];
    st->z[2] = z[2];
    st->v = v;
    st->tick = 0;
    st->finished = z[0] >= 1.0;
    st->m_prev = 0;
    st->have_safe = 0;
    for (i = 0; i < EBP_MAX_DIM; ++i) st->q_safe[i] = 0.0;
    (void)p;
    return 0;
}

/* Error exit: hold the last good position at rest (or the start or end of the path, which the
 * robot is at, before any good setpoint). */
static int32_t safe_output(const ebp_params *p, const ebp_state *st, ebp_output *out,
                           int32_t status) {
    const double s_path = (isfinite(st->z[0]) && st->z[0] >= 1.0) ? 1.0 : 0.0;
    return ebp_safe_setpoint(p, st->q_safe, st->have_safe, s_path, isfinite(st->z[0]) ? st->z[0] : 0.0, st->v,
                             status, out);
}

int32_t ebp_step(const ebp_params *p, ebp_state *st, double budget, ebp_output *out) {
    const int32_t n = p->dim;
    double fp[EBP_MAX_DIM], fpp[EBP_MAX_DIM], znew[3];
    int32_t i, status = EBP_OK, rc;
    const double *A = p->ad;

    out->flags = 0;
    if (!(isfinite(budget) && budget >= 0.0)) return safe_output(p, st, out, EBP_ERR_INVALID_BUDGET);
    if (!(finite3(st->z) && isfinite(st->v))) return safe_output(p, st, out, EBP_ERR_INVALID_STATE);

    if (st->finished || st->z[0] >= 1.0) {
        /* End of the path: hold f(1) at rest. */
        st->finished = 1;
        ebp_path_eval(p, 1.0, out->q, fp, fpp);
        for (i = 0; i < n; ++i) { out->qd[i] = 0.0; out->qdd[i] = 0.0; st->q_safe[i] = out->q[i]; }
        st->have_safe = 1;
        out->s = 1.0;
        out->sd = 0.0;
        out->sdd = 0.0;
        out->v = st->v;
        out->energy_tick = 0.0;
        out->status = EBP_FINISHED;
        st->tick += 1;
        return EBP_FINISHED;
    }

    /* Setpoint from z_k (eq. 2.18 / 2.22, 4.4). */
    ebp_path_setpoint(p, st->z[0] < 0.0 ? 0.0 : st->z[0], st->z[1], st->z[2], out);
    out->s = st->z[0];
    out->sd = st->z[1];
    out->sdd = st->z[2];
    out->energy_tick = ebp_tick_energy(p, st->z);

    /* A prediction every predict_every ticks updates v (Algorithm 1 line 2-7, Remark 7). */
    if (st->tick % p->predict_every == 0) {
        double v = st->v;
        rc = ebp_update(p, st->z, &v, budget, st->m_prev, &out->pred);
        if (rc < 0) return safe_output(p, st, out, rc);
        st->v = v;
        st->m_prev = out->pred.m;
        out->flags = out->pred.flags;
        status = EBP_PREDICTED;
    }
    out->v = st->v;

    /* Never emit NaN or inf. */
    for (i = 0; i < n; ++i)
        if (!(isfinite(out->q[i]) && isfinite(out->qd[i]) && isfinite(out->qdd[i])))
            return safe_output(p, st, out, EBP_ERR_NUMERIC);
    if (!isfinite(out->energy_tick)) return safe_output(p, st, out, EBP_ERR_NUMERIC);

    /* z_{k+1} = A_d z_k + B_d v, with the updated v held over the coming period. */
    znew[0] = A[0] * st->z[0] + A[1] * st->z[1] + A[2] * st->z[2] + p->bd[0] * st->v;
    znew[1] = A[3] * st->z[0] + A[4] * st->z[1] + A[5] * st->z[2] + p->bd[1] * st->v;
    znew[2] = A[6] * st->z[0] + A[7] * st->z[1] + A[8] * st->z[2] + p->bd[2] * st->v;
    if (!finite3(znew)) return safe_output(p, st, out, EBP_ERR_NUMERIC);
    st->z[0] = znew[0];
    st->z[1] = znew[1];
    st->z[2] = znew[2];
    for (i = 0; i < n; ++i) st->q_safe[i] = out->q[i];
    st->have_safe = 1;
    st->tick += 1;
    out->status = status;
    return status;
}
