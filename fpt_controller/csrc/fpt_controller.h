/*
 * The controller's math in C99: the FPT and Newton horizon solvers and one
 * tick of the receding-horizon controller with the adaptive tracker.
 *
 * The same operations in the same order as the numba code they transliterate
 * (fpt_controller/solvers/_kernels.py: fpt_solve_kernel, newton_solve_kernel
 * and what they call;
 * cosim/compiled_loop.py: one step of _chunk without the plant), so that compiled
 * with -O2 -ffp-contract=off (never -ffast-math) the results round the same
 * way. Nothing here knows of FMI or of files: the settings arrive as the
 * arrays the Python side makes (cfg and opt of the kernels, ip, fp and mp of
 * the compiled loop), with the layouts below.
 */
#ifndef FPT_CONTROLLER_H
#define FPT_CONTROLLER_H

#include <stdint.h>

/* Solver statuses (fpt_controller.solvers._kernels). */
#define FPTC_CONVERGED 0
#define FPTC_MAX_ITER 1
#define FPTC_DIVERGED 2
#define FPTC_SINGULAR 3
#define FPTC_FLOOR 4     /* converged at the round-off floor */

/* cfg: dt, A_x, alpha_x, A_u, alpha_u, B_u, w_T, then the model block
 * (_kernels.model_block), then the control bounds. */
#define FPTC_EPS 7
#define FPTC_TRIG 8
#define FPTC_TANH 9
#define FPTC_GVAR 10
#define FPTC_GTRANS 11
#define FPTC_SHAPE9 12
#define FPTC_F0 13
#define FPTC_BLOCK 21
#define FPTC_G0 (FPTC_F0 + FPTC_BLOCK)
#define FPTC_BOUNDS (FPTC_G0 + FPTC_BLOCK)
#define FPTC_CFG_SIZE (FPTC_BOUNDS + 2)

/* opt of the fpt kernel (_kernels.fpt_options). */
#define FPTC_A 0
#define FPTC_SLOPE 1
#define FPTC_OFFSET 2
#define FPTC_XI 3
#define FPTC_ITERATIONS 4
#define FPTC_TOL 5
#define FPTC_PRECONDITIONER 6
#define FPTC_DIVERGENCE 7
#define FPTC_OPT_SIZE 8

/* opt of the newton kernel (_kernels.newton_options). */
#define FPTC_NT_TOL 0
#define FPTC_NT_MAX_ITER 1
#define FPTC_NT_ARMIJO 2
#define FPTC_NT_MIN_STEP 3
#define FPTC_NT_DIVERGENCE 4
#define FPTC_NT_POLISH 5
#define FPTC_NT_POLISH_CAP 6
#define FPTC_NT_FLOOR 7
/* Half band width of the newton kernel's KKT matrix (fpt_controller.problem.BANDWIDTH). */
#define FPTC_BANDWIDTH 5

/* ip, the integer settings of the compiled loop (cosim.compiled_loop I_*). */
#define FPTC_I_N 0
#define FPTC_I_G 1
#define FPTC_I_R 2
#define FPTC_I_CHAINED 3
#define FPTC_I_SHIFT 4
#define FPTC_I_ADAPTIVE 5
#define FPTC_I_TANH 6
#define FPTC_I_LIMITED 7
#define FPTC_I_SOLVER 12
#define FPTC_I_MODEL 13
#define FPTC_I_BOUNDED 14
#define FPTC_IP_SIZE 16

/* fp, the float settings of the compiled loop (cosim.compiled_loop F_*). */
#define FPTC_F_DT 0
#define FPTC_F_T0 1
#define FPTC_F_INV_DT 2
#define FPTC_F_INV_DT2 3
#define FPTC_F_LAMBDA 4
#define FPTC_F_A_DC 5
#define FPTC_F_T_ON 6
#define FPTC_F_SLOPE 7
#define FPTC_F_OFFSET 8
#define FPTC_F_XI 9
#define FPTC_F_TANH_K 10
#define FPTC_F_TANH_B 11
#define FPTC_F_TANH_A 12
#define FPTC_F_U_MIN 13
#define FPTC_F_U_MAX 14
#define FPTC_F_DU_MAX 15
#define FPTC_F_P_DT 16
#define FPTC_F_P_U_MIN 17
#define FPTC_F_P_U_MAX 18
#define FPTC_FP_SIZE 19

/* mp: VanDerPol (ip[I_MODEL] 0) m, k, b, d, c, e; AffineModel (1) eps, the 13
 * coefficients of f, the 13 of g. */
#define FPTC_MP_SIZE 27

/* The controller's state between ticks: scalars, then the plan (3 (G - 2)
 * unknowns) and its positions px (G), velocities pxd and accelerations pxdd
 * (G each, R used). */
#define FPTC_S_XDD_PREV 0
#define FPTC_S_HAS_XDD_PREV 1
#define FPTC_S_R_PREV 2
#define FPTC_S_HAS_R_PREV 3
#define FPTC_S_T_PREV 4
#define FPTC_S_HAS_T_PREV 5
#define FPTC_S_U_PREV 6
#define FPTC_S_HAS_PLAN 7
#define FPTC_S_HORIZON 8
#define FPTC_S_SCALARS 9
#define FPTC_STATE_SIZE(G) (FPTC_S_SCALARS + 3 * ((G) - 2) + 3 * (G))
/* Work space of a tick: the start, the iterate (n each), vec (8 n), co (10 m),
 * res (m), the newton kernel's band (n (3 kl + 1)) and flags (2 m chars, in m
 * doubles). */
#define FPTC_WORK_SIZE(G) (10 * 3 * ((G) - 2) + 10 * ((G) - 2) + ((G) - 2) \
                           + 3 * ((G) - 2) * (3 * FPTC_BANDWIDTH + 1) + ((G) - 2))

/* What one tick gives. */
typedef struct {
    double u;           /* the force */
    double x_opt, xd_opt, xdd_opt; /* the plan at this step */
    double xdd_des, r;  /* desired and deformed acceleration */
    int saturated;      /* the force was clipped to the limits */
    int replanned;      /* this tick planned a horizon */
    int solved;         /* ... and ran the solver (its start and nominal were finite) */
    int iterations;     /* of the last solve */
    int status;         /* solver status of the last solve (FPTC_CONVERGED ...) */
    double psi;         /* Psi of the last solve */
    double grad_norm0;  /* ||grad Psi|| at its start */
    double grad_norm;   /* ||grad Psi|| at its end */
} FptcTick;

/* The FPT solver on one horizon, in place on X (n = 3 (G - 2) unknowns, block
 * layout), as _kernels.fpt_solve_kernel: hist (iterations + 1 entries, or
 * NULL) gets ||grad Psi|| of each iterate, res (G - 2) the dynamics residuals
 * of the last; vec has 2 n, co 10 (G - 2) doubles. Returns the iterations
 * done; *status, *g0, *gn, *tracking, *control, *lc as the kernel's tuple. */
int fptc_solve(double X[], int n, double x1, double x2, const double xn[], const double cfg[],
               const double opt[], double vec[], double co[], double hist[], double res[],
               int *status, double *g0, double *gn, double *tracking, double *control,
               double *lc);

/* The damped (with control bounds in cfg, semismooth) Newton solver on one
 * horizon, as _kernels.newton_solve_kernel: opt from newton_options, regs the
 * nregs regularisation shifts; vec has 8 n doubles, co 10 (G - 2), band
 * n (3 kl + 1) (kl the half band width, FPTC_BANDWIDTH), flags 2 (G - 2)
 * chars. The rest as fptc_solve. */
int fptc_newton(double X[], int n, double x1, double x2, const double xn[], const double cfg[],
                const double opt[], const double regs[], int nregs, double vec[], double co[],
                double band[], int kl, char flags[], double hist[], double res[], int *status,
                double *g0, double *gn, double *tracking, double *control, double *lc);

/* Clear the state of a controller of horizon G before its first tick. */
void fptc_reset(double state[], int G);

/* One tick at step k (time t = t0 + k dt) from the measured x, xd and the
 * nominal window xn (G positions from step k): re-plan when k % R == 0 (with
 * the fpt solver, ip[I_SOLVER] 0, or the newton solver, 1, its nregs
 * regularisation shifts regs), then the tracker. Updates state (the plan, the tracker's memory); the plant's
 * realised acceleration comes in later through fptc_commit. Returns 0, or 1
 * when the horizon could not be planned (a start or nominal not finite, or a
 * diverged solve: out->status says which). */
int fptc_tick(const int64_t ip[], const double fp[], const double mp[], const double cfg[],
              const double opt[], const double regs[], int nregs, const double xn[], int64_t k,
              double x, double xd, double state[], double work[], FptcTick *out);

/* The plant's acceleration in response to this tick's force (the next tick's
 * xdd_{n-1}). */
void fptc_commit(double state[], double xdd);

/* The state and work sizes (doubles) for horizon G, for callers without the
 * macros (ctypes). */
int fptc_state_size(int G);
int fptc_work_size(int G);

#endif /* FPT_CONTROLLER_H */
