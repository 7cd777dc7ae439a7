/*
 * The controller's compiled core (C99): the horizon solvers of eq. (10a), one
 * step of the receding-horizon controller with the adaptive tracker of
 * section 4, and the integration of the paper's nominal generator.
 *
 * The structs and codes are generated from layout.toml into fptc_layout.h
 * (plant_fmu.layout); Python fills and reads the same structs through ctypes
 * (fpt_controller.core). Nothing here knows of FMI, files or Python: the
 * co-simulation loop (cosim/csrc) and the controller FMU (cosim/export) call
 * these functions.
 *
 * Compiled with -O2 -ffp-contract=off (never -ffast-math), so the results
 * round as the numpy reference's operations do, in the same order.
 */
#ifndef FPTC_H
#define FPTC_H

#include <stdint.h>

#include "fptc_layout.h"

/* Doubles of work space a solve or a controller step of horizon G needs. */
int64_t fptc_work_size(int32_t G);

/* Solve eq. (10a) on one horizon of G points in place on X (3 (G - 2) unknowns, the block
 * layout), from the fixed positions x1, x2 and the nominal positions xn at the grid points
 * 1..G. hist (room for the solver's iterations + 1 norms) gets ||grad Psi|| of each iterate,
 * xhist (the same number of rows of 3 (G - 2)) the iterates themselves; either may be NULL.
 * res (G - 2) gets the dynamics residuals of the final iterate, out how the solve ended. */
void fptc_solve(const FptcProblem *p, const FptcSolver *s, int32_t G, double x1, double x2,
                const double xn[], double X[], double work[], double hist[], double xhist[],
                double res[], FptcSolve *out);

/* fptc_solve with the arguments of a call struct (Python's entry: one pointer, x1, x2). */
void fptc_solve_call(const FptcSolveCall *c, double x1, double x2);

/* The round-off floor of ||grad Psi|| at X (work: G - 2 doubles). */
double fptc_floor(const FptcProblem *p, int32_t G, double x1, double x2, const double xn[],
                  const double X[], double work[]);

/* Whether a model has only the terms of eq. (9) and a constant g: the solvers then run a
 * shorter evaluation of the sums, without their zero terms (the same values). */
int32_t fptc_is_eq9(const FptcFamily *m);

/* The solvers' pieces at X, for tests against the numpy reference: grad Psi by the fpt
 * solver's powers (g_fpt) and by the newton solver's (g), the Hessian's coefficients (co: 10
 * rows of G - 2) and its product with y (hy), the KKT matrix in the per-grid-point order as
 * a band (band: 3 (G - 2) rows of 3 FPTC_BANDWIDTH + 1, row r column c at
 * [r (3 BW + 1) + c - r + BW]), the round-off floor, the dynamics residuals and the costs;
 * eq9 takes the shorter evaluation (for a model fptc_is_eq9 accepts). Returns ||g||. */
double fptc_pieces(const FptcProblem *p, int32_t G, double x1, double x2, const double xn[],
                   const double X[], const double y[], int32_t eq9, double g_fpt[], double g[],
                   double co[], double hy[], double band[], double res[], double *floor,
                   FptcSolve *costs);

/* Where the parts of a controller's plan array lie, for horizon G. */
void fptc_plan_layout(int32_t G, FptcPlanLayout *out);

/* A controller's memory before its first step. */
void fptc_reset(FptcMemory *mem);

/* One step k (time t0 + k dt) of the controller from the measured x, xd and the nominal
 * window xn (G positions from step k): re-plan when k % R == 0, then the tracker and the
 * limits. plan (fptc_plan_layout's size) holds the plan between steps, work is scratch,
 * hist (or NULL) gets a re-plan's ||grad Psi|| history. The plant's acceleration under the
 * force comes in later, through fptc_commit. Returns 0, or 1 when the horizon could not be
 * planned (a start or nominal not finite, or a diverged solve: out says which). */
int fptc_tick(const FptcController *c, FptcMemory *mem, double plan[], double work[],
              const double xn[], int64_t k, double x, double xd, double hist[], FptcTick *out);

/* The plant's acceleration under the last step's force (the next step's adaptation). */
void fptc_commit(FptcMemory *mem, double xdd);

/* out[0] = x, then the position after each further `substeps` RK4 steps of size h of eq. (9)
 * (parameters p = m, k, b, d, c, e) under the constant force u: n positions. */
void fptc_vdp_positions(double out[], int64_t n, double x, double v, double u, double h,
                        int32_t substeps, const double p[6]);

#endif /* FPTC_H */
