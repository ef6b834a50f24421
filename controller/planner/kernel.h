/*
 * ebplan planner kernel: one RHPC-Newton step of Cunha 2020 (chapters 2-4), allocation-free.
 *
 * This is the single implementation of the planner's numerics. Python loads it with ctypes
 * (controller/planner/_kernel.py) and the native FMU (fmu/) compiles the same file, so the two
 * cannot drift. Everything the kernel reads lives in caller-owned memory: the path table, the
 * horizon transitions Phi_j, Gamma_j and, optionally, the full-dynamics torque tables. The kernel
 * never allocates, never blocks, and reports through status codes.
 *
 * Conventions
 *   z = [s, sd, sdd] is the state of the lifted system z' = A_z z + B_z v (eq. 2.27), sampled at
 *   the control period dt; z_{k+j} = Phi_j z_k + Gamma_j v (Phi_0 = I, Gamma_0 = 0).
 *   The path f(s), s in [0, 1], of dimension n (joints or task entries) is tabulated on a uniform
 *   grid of G nodes with columns f, f', f'', f''' and evaluated by cubic Hermite interpolation.
 */
#ifndef EBPLAN_KERNEL_H
#define EBPLAN_KERNEL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define EBP_KERNEL_VERSION 2
#define EBP_MAX_DIM 16

/* ---- status codes (>= 0: a valid setpoint was produced; < 0: error, safe setpoint) ---- */
#define EBP_OK 0                 /* setpoint produced, no prediction this tick */
#define EBP_PREDICTED 1          /* setpoint produced and v updated by a prediction */
#define EBP_FINISHED 2           /* s reached 1: holding the end of the path at rest */
#define EBP_ERR_INVALID_BUDGET (-1) /* remaining budget NaN, inf or negative */
#define EBP_ERR_INVALID_STATE (-2)  /* z or v non-finite (e.g. a bad reset) */
#define EBP_ERR_NUMERIC (-3)        /* a computed setpoint was not finite */
#define EBP_ERR_INVALID_PARAMS (-4) /* parameter block inconsistent (caught at init) */

/* ---- flag bits reported beside the status ---- */
#define EBP_FLAG_HORIZON_TRUNCATED 0x01 /* s did not reach 1 within horizon_max samples */
#define EBP_FLAG_ARMIJO_REJECTED 0x02   /* no step passed the Armijo test: v kept */
#define EBP_FLAG_V_AT_MIN 0x04          /* v clamped at v_min */
#define EBP_FLAG_V_AT_MAX 0x08          /* v clamped at v_max */
#define EBP_FLAG_BAD_DERIVATIVE 0x10    /* dJ/dv not positive/finite: v kept (newton) */
#define EBP_FLAG_FROZEN 0x20            /* horizon shorter than freeze_ticks: v kept */
#define EBP_FLAG_SECANT 0x40            /* newton used the secant: the pointwise dJ/dv was unusable */

/* ---- enumerations of the parameter block ---- */
#define EBP_SUM_PER_SAMPLE 0 /* J = sum_j E_j (eq. 4.2 as printed; reproduces the thesis) */
#define EBP_SUM_INTEGRAL 1   /* J = sum_j sd_j E_j dt (work of the linearized system, eq. 3.21) */

#define EBP_UPDATE_FIXED_GAIN 0 /* v <- v - mu e (eq. 4.5, 3.29) */
#define EBP_UPDATE_NEWTON 1     /* v <- v - mu e / (dJ/dv) (eq. 3.3, 3.25) */

#define EBP_DERIV_TOTAL 0         /* dJ/dv including the motion of the horizon end */
#define EBP_DERIV_FIXED_HORIZON 1 /* dJ/dv with the horizon length m held (thesis ex. 1-3) */

#define EBP_ENERGY_LINEARIZED 0 /* E = |f'|^T |f'' sd^2 + f' sdd| (unit-mass model, eq. 3.19) */
#define EBP_ENERGY_DYNAMIC 1    /* E = sum_i cost(f'_i sd tau_i) dt, tau = m sdd + c sd^2 + b sd + g */

typedef struct {
    int32_t dim;            /* n: path dimension */
    int32_t grid_n;         /* G >= 2: path table nodes on s in [0, 1] */
    int32_t horizon_max;    /* M: Phi_j, Gamma_j are stored for j = 0..M */
    int32_t stride_nodes;   /* 0: exact (every sample); P > 0: about P quadrature nodes */
    int32_t energy_sum;     /* EBP_SUM_* */
    int32_t update_rule;    /* EBP_UPDATE_* */
    int32_t derivative;     /* EBP_DERIV_* (newton only) */
    int32_t armijo;         /* 0 off, 1 on (eq. 3.27-3.28) */
    int32_t armijo_max_backtracks;
    int32_t predict_every;  /* a prediction every N control ticks (Remark 7) */
    int32_t energy_model;   /* EBP_ENERGY_* */
    int32_t regeneration;   /* dynamic model: 0 cost |P| (thesis), 1 cost P+ - eta P- */
    double dt;              /* control period [s] */
    double mu;              /* step gain: fixed-gain in [v/J], newton dimensionless */
    double armijo_delta;    /* delta of eq. 3.27 */
    double armijo_sigma;    /* sigma of eq. 3.28 */
    double v_min, v_max;    /* bounds on v; v_min > 1/K_dc keeps s reaching 1 */
    double regen_efficiency;/* dynamic model: fraction of negative power recovered, in [0, 1] */
    double ad[9];           /* ZOH state matrix, row-major */
    double bd[3];           /* ZOH input vector */
    const double *path;     /* [G][4][n]: f, f', f'', f''' at node g */
    const double *phi;      /* [M+1][9] row-major Phi_j */
    const double *gamma;    /* [M+1][3] Gamma_j */
    const double *dyn;      /* dynamic model: [G][8][n]: m, m', c, c', g, g', b, b' at node g */
    const double *copper;   /* dynamic model: [n] R/(kt G)^2 per joint [W/(N m)^2], or NULL */
    int32_t freeze_ticks;   /* hold v once the predicted horizon is shorter (0: never, thesis) */
    int32_t _pad3;
    /* dynamic model: smoothed Coulomb friction Tc_i tanh(f'_i sd / coulomb_velocity) added to
     * tau (then not in the g rows), or NULL (Coulomb, if any, is in g as Tc sign(f')) */
    const double *coulomb;  /* [n] Tc per joint [N m] */
    double coulomb_velocity;/* [rad/s] > 0 when coulomb is set */
} ebp_params;

typedef struct {
    double z[3];            /* lifted state at the current tick */
    double v;               /* decision variable */
    int64_t tick;           /* control ticks done */
    int32_t finished;       /* 1 once s >= 1 */
    int32_t m_prev;         /* horizon length of the last prediction (strided mode) */
    double q_safe[EBP_MAX_DIM]; /* last good setpoint position */
    int32_t have_safe;
    int32_t _pad1;
} ebp_state;

typedef struct {
    double J;      /* predicted energy of the remaining path (planner units) */
    double dJ;     /* dJ/dv used by the update */
    double e;      /* J - budget */
    double mu;     /* step gain accepted (after Armijo) */
    int32_t m;     /* horizon length in samples (first j with s_j >= 1) */
    int32_t flags; /* EBP_FLAG_* */
    int32_t evaluations; /* horizon evaluations spent (1 + Armijo trials) */
    int32_t _pad2;
} ebp_prediction;

typedef struct {
    double s, sd, sdd, v;          /* lifted state the setpoint was computed from, and v */
    double q[EBP_MAX_DIM];         /* f(s) */
    double qd[EBP_MAX_DIM];        /* f'(s) sd */
    double qdd[EBP_MAX_DIM];       /* f''(s) sd^2 + f'(s) sdd */
    double energy_tick;            /* predicted energy of this tick (planner units) */
    ebp_prediction pred;           /* last prediction (valid when status == EBP_PREDICTED) */
    int32_t status;
    int32_t flags;
} ebp_output;

/* Sizes, so that bindings can check their struct layouts against the compiled library. */
int32_t ebp_sizeof_params(void);
int32_t ebp_sizeof_state(void);
int32_t ebp_sizeof_output(void);
int32_t ebp_version(void);

/* Checks a parameter block; returns 0 or EBP_ERR_INVALID_PARAMS. */
int32_t ebp_check_params(const ebp_params *p);

/* Starts a run at z with decision variable v. Returns 0 or EBP_ERR_INVALID_STATE. */
int32_t ebp_reset(const ebp_params *p, ebp_state *st, const double z[3], double v);

/* Evaluates the remaining-path energy J and dJ/dv from state z with input v held. */
void ebp_predict(const ebp_params *p, const double z[3], double v, int32_t m_hint,
                 ebp_prediction *out);

/* One update of v from state z and budget (prediction + rule + Armijo + bounds).
 * Writes the new v in *v and the prediction in *out. Returns 0, or an error code. */
int32_t ebp_update(const ebp_params *p, const double z[3], double *v, double budget,
                   int32_t m_hint, ebp_prediction *out);

/* One control tick: setpoint from z_k, a prediction every predict_every ticks, z_{k+1}. */
int32_t ebp_step(const ebp_params *p, ebp_state *st, double budget, ebp_output *out);

/* Path evaluation at one s (clamped to [0, 1]): f, f', f'' into caller buffers of size n. */
void ebp_path_eval(const ebp_params *p, double s, double *f, double *fp, double *fpp);

/* Energy (planner units) of one tick at lifted state z, as the prediction counts it. */
double ebp_tick_energy(const ebp_params *p, const double z[3]);

#ifdef __cplusplus
}
#endif
#endif
