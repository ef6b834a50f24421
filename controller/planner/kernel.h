/*
 * ebplan planner kernel: one RHPC-Newton step of Cunha 2020 (chapters 2-4), allocation-free.
 *
 * This is the single implementation of the planner's numerics. Python loads it with ctypes
 * (controller/planner/_binding.py) and the native FMU (fmu/) compiles the same file, so the two
 * cannot drift. Everything the kernel reads lives in caller-owned memory: the path table, the
 * horizon transitions Phi_j, Gamma_j and, optionally, the full-dynamics torque tables. The kernel
 * never allocates, never blocks, and reports through status codes.
 *
 * The structs and EBP_* defines are generated into kernel_abi.h from controller/planner/layout.py
 * (see docs/kernel-abi.md): edit the layout and regenerate, not the header.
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

#include "kernel_abi.h" /* the structs ebp_params, ebp_state, ebp_prediction, ebp_output and EBP_* */

#ifdef __cplusplus
extern "C" {
#endif

/* EBP_KERNEL_VERSION, for bindings that check the library they load. */
int32_t ebp_version(void);

/* Checks a parameter block (of either timing: thesis, or optimal, see timing.h); returns 0 or
 * EBP_ERR_INVALID_PARAMS. */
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

/* ---- shared with the optimal timing (timing.c): one evaluation of the tables, one safe setpoint */

/* Cubic Hermite basis at s (clamped to [0, 1]; NaN maps to 0) on the uniform grid of grid_n
 * nodes; with_slope: also the basis of d/ds. */
typedef struct {
    int32_t g;                 /* left node */
    double h;                  /* node spacing */
    double b00, b10, b01, b11; /* value basis (b10, b11 already scaled by h) */
    double d00, d10, d01, d11; /* d/ds basis (d00, d01 already divided by h) */
} ebp_hermite_basis;

void ebp_hermite_basis_at(int32_t grid_n, double s, ebp_hermite_basis *b, int32_t with_slope);

/* Value (and, if dval and the basis has it, s-derivative) of column k, entry i, of a
 * [G][ncol][n] table whose column k+1 is the s-derivative of column k. */
double ebp_hermite(const double *table, int32_t ncol, int32_t n, const ebp_hermite_basis *b, int32_t k, int32_t i,
                   double *dval);

/* The setpoint of path state (s, sd, sdd): q = f(s), qd = f' sd, qdd = f'' sd^2 + f' sdd (out->q,
 * qd, qdd only). */
void ebp_path_setpoint(const ebp_params *p, double s, double sd, double sdd, ebp_output *out);

/* The safe setpoint of an error exit: at rest at q_safe (the last good position) or, without
 * one, at f(s_path); out->s = s_out, out->v = v (0 if not finite), energy 0, the status. */
int32_t ebp_safe_setpoint(const ebp_params *p, const double *q_safe, int32_t have_safe, double s_path, double s_out,
                          double v, int32_t status, ebp_output *out);

#ifdef __cplusplus
}
#endif
#endif
