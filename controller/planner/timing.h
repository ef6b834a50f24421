/*
 * ebplan optimal timing: the least-time speed profile along the fixed path under the energy
 * budget and the joint torque / velocity / acceleration limits, from the current state (s, sd)
 * to rest at s = 1, re-planned in real time; and the tick follower that turns the plan into
 * smooth setpoints. Selected by ebp_params.timing = EBP_TIMING_OPTIMAL (see docs/optimal-timing.md).
 *
 * The structs (ebt_planner, ebt_follower, ebt_result, ebt_newton, the settings ebp_optimal held
 * by ebp_params.opt) and the EBT_* codes are generated into kernel_abi.h from
 * controller/planner/layout.py. The planner reads the same caller-owned tables as kernel.c
 * (ebp_params.path, dyn, copper, coulomb). No allocation, no I/O, no clock: every array is a
 * view on a caller-owned workspace of ebt_work_doubles() (planner) and ebt_follower_doubles()
 * (follower) doubles.
 *
 * Problem (Verscheure et al. 2009 variables, a fixed uniform grid of N = opt.nodes segments over
 * the whole path, restricted to [s0, 1] at each re-plan):
 *   unknowns b_k = sd^2 at the nodes, b linear per segment, a_k = (b_k+1 - b_k) / (2 ds_k);
 *   minimise  T = sum_k 2 ds_k / (sqrt b_k + sqrt b_k+1)          (exact for constant a)
 *   s.t.      W(b) = sum_k ds_k sum_i cost_i(tau_ik) <= E            (the energy budget)
 *             |tau_ik| <= tau_max_i, |qdd_ik| <= acc_max_i (segment midpoints),
 *             b_k <= (vel_max_i / |f'_i(s_k)|)^2 (nodes),  b_0 = sd0^2, b_end = 0,
 *   tau_ik = m_i a_k + c_i bm_k + g_i (+ viscous nu_i sqrt(bm_k) + Tc_i tanh(f'_i sqrt(bm_k)/v_c)),
 *   bm_k = (b_k + b_k+1)/2; cost = |f'_i| |tau| (no regeneration), or
 *   (1+eta)/2 f'_i tau + (1-eta)/2 |f'_i| |tau| (regeneration: max(P, eta P)/sd), plus copper
 *   kappa_i tau^2 / sqrt(bm); the linearized (unit-mass) model: tau = f''_i bm + f'_i a.
 * Algorithm: a primal-dual Newton on b with the energy price lambda (CGM sign duals for |tau|,
 * log-barrier limits, one tridiagonal factorisation per iteration), a nested price search as
 * fallback; anytime: at most opt.iter_budget iterations per control tick, resumed at the next
 * tick from the then current state while the follower keeps the previous (feasible) plan.
 */
#ifndef EBPLAN_TIMING_H
#define EBPLAN_TIMING_H

#include <stdint.h>

#include "kernel_abi.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Checks the optimal-timing part of a parameter block: 0 or EBT_ERR_PARAMS. */
int32_t ebt_check_params(const ebp_params *p);

/* Workspace doubles of the planner and of the follower for p (0: invalid p). */
int64_t ebt_work_doubles(const ebp_params *p);
int64_t ebt_follower_doubles(const ebp_params *p);

/* Carves the workspaces and samples the tables on the planner grid (0 or EBT_ERR_*). */
int32_t ebt_init(const ebp_params *p, ebt_planner *pl, double *work, int64_t work_len);
int32_t ebt_follower_init(const ebp_params *p, ebt_follower *f, double *work, int64_t work_len);

/* Before moving: the cold plan from rest at s = 0 with the budget (at most opt.cold_iter Newton
 * iterations), loaded into the follower. Returns the plan status (EBT_*): >= 0 a plan is
 * followed; EBT_ERR_SHORT (policy refuse) with res->energy_least. */
int32_t ebt_reset(const ebp_params *p, ebt_planner *pl, ebt_follower *f, double budget, ebt_result *res);

/* One control tick of the optimal mode: the setpoint (q, qd, qdd of the path state at the tick
 * start), every predict_every ticks a re-plan from that state with the remaining budget (at most
 * opt.iter_budget Newton iterations; an unfinished re-plan resumes at the next tick while the
 * follower keeps the previous plan), then the follower advances one period; energy_tick is the
 * model energy of that motion. Returns EBP_OK, EBP_PREDICTED (a plan was loaded), EBP_FINISHED
 * (at rest at s = 1), EBP_STOPPED (at rest short of it: policy stop) or EBP_ERR_* (a safe
 * setpoint: the last good position at rest). ebp_output.flags: EBT_FLAG_* of the followed plan.
 * A re-plan starts from the arm's measured state (f->meas_s, meas_sd: the caller's projection of
 * q, qd on the path) when f->meas_set is 1 at its start, else from the setpoint's state; the
 * follower joins the plan from its own state (f->meas_used: 1 when the last re-plan did). */
int32_t ebt_step(const ebp_params *p, ebt_planner *pl, ebt_follower *f, double budget, ebp_output *out);

/* One re-plan from (s0, sd0) with at most max_it Newton iterations (options: EBT_PLAN_COLD).
 * Returns res->status; EBT_IN_PROGRESS: unfinished, the next call resumes it (re-anchored to its
 * state and budget). The plan itself: ebt_plan_nodes. */
int32_t ebt_plan(const ebp_params *p, ebt_planner *pl, double s0, double sd0, double budget, int32_t options,
                 int32_t max_it, ebt_result *res);

/* The current plan (or iterate): node count, pointers to its s and b = sd^2 arrays. */
int32_t ebt_plan_nodes(const ebt_planner *pl, const double **s, const double **b);

/* Model energy of the current plan (planner units). */
double ebt_plan_energy(const ebp_params *p, ebt_planner *pl);

/* Model power at one state as the planner counts energy; the model torque into tau (n) if set. */
double ebt_power(const ebp_params *p, double s, double sd, double sdd, double *tau);

#ifdef __cplusplus
}
#endif
#endif
