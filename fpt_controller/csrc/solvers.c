/*
 * The horizon solvers of the core: eq. (10a) on one horizon solved by the
 * paper's fixed point iteration (eq. (8a) on h = J^T grad Psi), by damped
 * Newton on grad Psi = 0 (semismooth, on the natural residual, with control
 * bounds) or by projected Newton on the controls with the dynamics eliminated
 * (a trust region in units of A_x and A_u). The readable specification and the
 * tests' oracle is the numpy code: fpt_controller.problem.HorizonProblem and
 * the _solve_impl of fpt_controller.solvers.fpt / .newton / .projected; the
 * operations here follow it in the same order, so both agree to round-off.
 *
 * The unknowns X use the block layout (x_3..x_G, u_1..u_{G-2},
 * lambda_1..lambda_{G-2}), n = 3 m, m = G - 2. Newton's KKT matrix is banded
 * in the per-grid-point order (u_j, lambda_j, x_{j+2}) and factorised by a
 * banded LU with partial pivoting, O(G) per iteration.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "family.h"
#include "fptc.h"

/* ------------------------------------------------------------------ powers */

/* p as an int when it is a whole number in [0, 64], else -1 */
static int whole(double p)
{
    if (0.0 <= p && p <= 64.0 && p == floor(p)) return (int)p;
    return -1;
}

/* x^k by repeated squaring */
static double ipow(double x, int k)
{
    double r = 1.0;
    while (k > 0) {
        if (k & 1) r *= x;
        x *= x;
        k >>= 1;
    }
    return r;
}

/* |x|^(alpha - 2), with the reference's convention at x = 0; k = whole(alpha - 2) */
static double apow2(double x, double alpha, int k)
{
    if (x == 0.0) return alpha == 2.0 ? 1.0 : 0.0;
    if (k >= 0) return ipow(fabs(x), k);
    return pow(fabs(x), alpha - 2.0);
}

/* sign(x) |x|^p, 0 at 0 */
static double spow(double x, double p)
{
    if (x == 0.0) return 0.0;
    if (x > 0.0) return pow(x, p);
    return -pow(-x, p);
}

/* ------------------------------------------------------------------ gradient and Hessian */

/* The Hessian's coefficients per constraint j, row r, at co[r * m + j]. */
#define N_COEFFICIENTS 10
#define CO(r, j) co[(r) * m + (j)]


/* out = H y from the coefficients; returns ||out|| */
static double hess_vec(int m, const double co[], const double y[], double out[])
{
    double acc = 0.0;
    int j, i;
    for (j = 0; j < m; j++) {
        const int ia = j - 2, ib = j - 1, ic = j, iu = m + j, il = 2 * m + j;
        double rl, ru;
        out[ic] = CO(0, j) * y[ic] + y[il];
        rl = y[ic] + CO(6, j) * y[iu];
        ru = CO(1, j) * y[iu] + CO(6, j) * y[il];
        if (ib >= 0) {
            out[ib] += (CO(3, j) * y[il] + CO(7, j) * y[ib]) + CO(9, j) * y[iu];
            rl += CO(3, j) * y[ib];
            ru += CO(9, j) * y[ib];
        }
        if (ia >= 0) {
            const double ra = out[ia] + (((CO(4, j) * y[ia] + CO(5, j) * y[ib]) + CO(2, j) * y[il])
                                         + CO(8, j) * y[iu]);
            out[ia] = ra;
            acc += ra * ra;
            out[ib] += CO(5, j) * y[ia];
            rl += CO(2, j) * y[ia];
            ru += CO(8, j) * y[ia];
        }
        out[il] = rl;
        out[iu] = ru;
        acc += rl * rl + ru * ru;
    }
    for (i = m - 2 > 0 ? m - 2 : 0; i < m; i++) acc += out[i] * out[i];
    return sqrt(acc);
}


/* the iterate k into the recorded history (when one is kept) */
static void record(double hist[], double xhist[], int k, double gn, const double X[], int n)
{
    if (hist) hist[k] = gn;
    if (xhist) memcpy(xhist + (size_t)k * n, X, (size_t)n * sizeof(double));
}


static int bounded(const FptcProblem *p) { return p->u_min > -INFINITY || p->u_max < INFINITY; }

/* The natural residual's control rows u - clip(u - g_u) in place of g_u, active[j] for the
 * controls held at a bound; returns the residual's norm. */
static double box(const FptcProblem *p, const double X[], int n, double g[], char active[])
{
    const int m = n / 3;
    const double lo = p->u_min, hi = p->u_max;
    double acc = 0.0;
    int i, j;
    for (j = 0; j < m; j++) {
        const double u = X[m + j];
        const double v = u - g[m + j];
        active[j] = 1;
        if (v < lo) g[m + j] = u - lo;
        else if (v > hi) g[m + j] = u - hi;
        else active[j] = 0;
    }
    for (i = 0; i < n; i++) acc += g[i] * g[i];
    return sqrt(acc);
}


/* the band storage: row r, column c of the matrix at B(r, c - r + kl) */
#define KL FPTC_BANDWIDTH
#define BW (3 * KL + 1)
#define B(r, c) Bm[(r) * BW + (c)]

static void band_add(double Bm[], int r, int c, double v) { B(r, c - r + KL) += v; }

/* The KKT matrix (the Hessian of Psi) in the per-grid-point order from the coefficients. */
static void assemble(const double co[], int m, double Bm[])
{
    const int n = 3 * m;
    int i, j;
    for (i = 0; i < n * BW; i++) Bm[i] = 0.0;
    for (j = 0; j < m; j++) {
        const int pu = 3 * j, pl = 3 * j + 1, pc = 3 * j + 2;
        band_add(Bm, pc, pc, CO(0, j));
        band_add(Bm, pu, pu, CO(1, j));
        band_add(Bm, pl, pc, 1.0);
        band_add(Bm, pc, pl, 1.0);
        band_add(Bm, pl, pu, CO(6, j));
        band_add(Bm, pu, pl, CO(6, j));
        if (j >= 1) {
            const int pb = 3 * (j - 1) + 2;
            band_add(Bm, pl, pb, CO(3, j));
            band_add(Bm, pb, pl, CO(3, j));
            band_add(Bm, pb, pb, CO(7, j));
            band_add(Bm, pb, pu, CO(9, j));
            band_add(Bm, pu, pb, CO(9, j));
        }
        if (j >= 2) {
            const int pa = 3 * (j - 2) + 2, pb = 3 * (j - 1) + 2;
            band_add(Bm, pa, pa, CO(4, j));
            band_add(Bm, pa, pb, CO(5, j));
            band_add(Bm, pb, pa, CO(5, j));
            band_add(Bm, pl, pa, CO(2, j));
            band_add(Bm, pa, pl, CO(2, j));
            band_add(Bm, pa, pu, CO(8, j));
            band_add(Bm, pu, pa, CO(8, j));
        }
    }
}

/* Solve the banded system in place (LU with partial pivoting); 0 if singular. */
static int band_solve(double Bm[], int n, double rhs[], double x[])
{
    const int ku = KL;
    int ju = 0, k, i, j;
    for (k = 0; k < n; k++) {
        const int last = n - 1 < k + KL ? n - 1 : k + KL;
        int p = k;
        double best = fabs(B(k, KL)), piv;
        for (i = k + 1; i <= last; i++) {
            const double val = fabs(B(i, k - i + KL));
            if (val > best) {
                best = val;
                p = i;
            }
        }
        if (!(best > 0.0) || !isfinite(best)) return 0;
        {
            const int reach = n - 1 < p + ku ? n - 1 : p + ku;
            ju = ju > reach ? ju : reach;
        }
        if (p != k) {
            double t;
            for (j = k; j <= ju; j++) {
                t = B(k, j - k + KL);
                B(k, j - k + KL) = B(p, j - p + KL);
                B(p, j - p + KL) = t;
            }
            t = rhs[k];
            rhs[k] = rhs[p];
            rhs[p] = t;
        }
        piv = B(k, KL);
        for (i = k + 1; i <= last; i++) {
            const double l = B(i, k - i + KL) / piv;
            if (l != 0.0) {
                B(i, k - i + KL) = 0.0;
                for (j = k + 1; j <= ju; j++) B(i, j - i + KL) -= l * B(k, j - k + KL);
                rhs[i] -= l * rhs[k];
            }
        }
    }
    for (k = n - 1; k >= 0; k--) {
        double acc = rhs[k];
        const int jmax = n - 1 < k + KL + ku ? n - 1 : k + KL + ku;
        for (j = k + 1; j <= jmax; j++) acc -= B(k, j - k + KL) * x[j];
        x[k] = acc / B(k, KL);
    }
    return 1;
}


/* ------------------------------------------------------------------ projected: mask-free parts */

/* What a computed cost cannot resolve near X (the reference's _Run.cost_floor). */
static double cost_floor(const FptcProblem *p, const double X[], int m, const double xn[],
                         double cost)
{
    const double ax = p->a_x, au = p->a_u, alx = p->alpha_x, alu = p->alpha_u;
    double dx = 0.0, du = 0.0;
    int j;
    for (j = 0; j < m; j++) {
        const double w = j == m - 1 ? 1.0 + p->terminal_weight : 1.0;
        const double e = (xn[j + 2] - X[j]) / ax, s = X[m + j] / au;
        dx += (((w * alx) / ax) * pow(fabs(e), alx - 1.0)) * (fabs(X[j]) + fabs(xn[j + 2]));
        du += (((p->b_u * alu) / au) * pow(fabs(s), alu - 1.0)) * fabs(X[m + j]);
    }
    return (2.220446049250313e-16 * (m + 2)) * ((fabs(cost) + dx) + du);
}


/* The units of the unknowns in the per-grid-point order into units (n doubles): A_u
 * (u_j), 1 / A_x (lambda_j), A_x (x_{j+2}). */
static void unknown_units(const FptcProblem *p, int m, double units[])
{
    const double ax = p->a_x, au = p->a_u, inv = 1.0 / ax;
    int j;
    for (j = 0; j < m; j++) {
        units[3 * j] = au;
        units[3 * j + 1] = inv;
        units[3 * j + 2] = ax;
    }
}


/* The projected solver's KKT matrix into Bw, in units of A_x and A_u (D H D, D = units):
 * the held rows identity rows and the trust-region shift mu on the free positions' and
 * controls' diagonal. Returns the largest diagonal entry there (before the shift). */
static double projected_system(const double co[], int m, const double units[],
                               const char held[], double mu, double Bw[])
{
    const int n = 3 * m;
    double scale = 0.0;
    int j, q, r;
    assemble(co, m, Bw);
    for (r = 0; r < n; r++) {
        const double dr = units[r];
        const int q0 = r - KL > 0 ? r - KL : 0, q1 = n - 1 < r + KL ? n - 1 : r + KL;
        for (q = q0; q <= q1; q++) Bw[r * BW + q - r + KL] *= dr * units[q];
    }
    for (j = 0; j < m; j++) {
        const int pu = 3 * j, pc = 3 * j + 2;
        double d;
        if (held[j]) {
            const int q0 = pu - KL > 0 ? pu - KL : 0, q1 = n < pu + KL + 1 ? n : pu + KL + 1;
            for (q = q0; q < q1; q++) Bw[pu * BW + q - pu + KL] = 0.0;
            Bw[pu * BW + KL] = 1.0;
        } else {
            d = fabs(Bw[pu * BW + KL]);
            scale = d > scale ? d : scale;
            Bw[pu * BW + KL] += mu;
        }
        d = fabs(Bw[pc * BW + KL]);
        scale = d > scale ? d : scale;
        Bw[pc * BW + KL] += mu;
    }
    return scale > 0.0 ? scale : 1.0;
}


/* One trial of the projected solver (the reference's _Run.trial and judge). */
typedef struct {
    double cost, predicted, rho;
    int clipped, small;
} Trial;


enum { TRIAL_REJECTED, TRIAL_TAKEN, TRIAL_CONVERGED, TRIAL_FLOOR };


/* What to do with a trial (the reference's _Run.judge); sets t->rho. */
static int projected_judge(const FptcProjectedOptions *o, Trial *t, double cost, int full,
                           double floor)
{
    const double pr = t->predicted;
    if (full && (t->small || (!t->clipped && pr <= o->tol * fabs(cost)))) {
        t->rho = 1.0;
        return TRIAL_CONVERGED;
    }
    if (fabs(pr) <= floor) {
        t->rho = 1.0;
        if (t->small) return TRIAL_FLOOR;
        return t->cost <= cost + floor ? TRIAL_TAKEN : TRIAL_REJECTED;
    }
    t->rho = (cost - t->cost) / pr;
    if (isfinite(t->cost) && pr > 0.0 && t->rho > o->accept) return TRIAL_TAKEN;
    t->rho = 0.0;
    return TRIAL_REJECTED;
}


/* The relative shift after a taken step (the reference's _shrunk). */
static double shrunk(double rel, double rho, double smallest)
{
    double f, r;
    if (rel == 0.0) return 0.0;
    f = 1.0 - ((2.0 * rho - 1.0) * (2.0 * rho - 1.0)) * (2.0 * rho - 1.0);
    r = rel * (f > 1.0 / 3.0 ? f : 1.0 / 3.0);
    return r > smallest ? r : smallest;
}


/* ------------------------------------------------------------------ the solvers, per term mask */

#define MASK FAMILY_EQ9
#define NAMED(f) f##_eq9
#include "solvers_masked.h"
#undef MASK
#undef NAMED

#define MASK FAMILY_ALL
#define NAMED(f) f##_all
#include "solvers_masked.h"
#undef MASK
#undef NAMED

/* ------------------------------------------------------------------ entry points */

int64_t fptc_work_size(int32_t G)
{
    const int64_t m = G - 2, n = 3 * m;
    /* the tick's working copy of X, then the largest solver's work (projected's; newton's
     * is 8 n + 10 m + n BW + m) */
    return n + 11 * n + N_COEFFICIENTS * m + n * BW + m;
}

void fptc_solve(const FptcProblem *p, const FptcSolver *s, int32_t G, double x1, double x2,
                const double xn[], double X[], double work[], double hist[], double xhist[],
                double res[], FptcSolve *out)
{
    const int n = 3 * (G - 2);
    /* the solvers compiled twice: for eq. (9)'s terms alone, and for every term */
    if (family_is_eq9(&p->model)) {
        if (s->kind == FPTC_SOLVER_FPT)
            fpt_eq9(p, &s->fpt, X, n, x1, x2, xn, work, hist, xhist, out);
        else if (s->kind == FPTC_SOLVER_PROJECTED)
            projected_eq9(p, &s->projected, X, n, x1, x2, xn, work, hist, xhist, out);
        else
            newton_eq9(p, &s->newton, X, n, x1, x2, xn, work, hist, xhist, out);
        finish_eq9(p, X, n, x1, x2, xn, res, out);
    } else {
        if (s->kind == FPTC_SOLVER_FPT)
            fpt_all(p, &s->fpt, X, n, x1, x2, xn, work, hist, xhist, out);
        else if (s->kind == FPTC_SOLVER_PROJECTED)
            projected_all(p, &s->projected, X, n, x1, x2, xn, work, hist, xhist, out);
        else
            newton_all(p, &s->newton, X, n, x1, x2, xn, work, hist, xhist, out);
        finish_all(p, X, n, x1, x2, xn, res, out);
    }
}

void fptc_solve_call(const FptcSolveCall *c, double x1, double x2)
{
    fptc_solve(c->problem, c->solver, c->G, x1, x2, c->xn, c->X, c->work, c->hist, c->xhist,
               c->res, c->out);
}

double fptc_floor(const FptcProblem *p, int32_t G, double x1, double x2, const double xn[],
                  const double X[], double work[])
{
    return floor_into_all(p, family_g_varies(&p->model), X, 3 * (G - 2), x1, x2, xn, work);
}

/* ------------------------------------------------------------------ inspection */

int32_t fptc_is_eq9(const FptcFamily *m) { return family_is_eq9(m); }


double fptc_pieces(const FptcProblem *p, int32_t G, double x1, double x2, const double xn[],
                   const double X[], const double y[], int32_t eq9, double g_fpt[], double g[],
                   double co[], double hy[], double band[], double res[], double *floor,
                   FptcSolve *costs)
{
    if (eq9) return pieces_eq9(p, G, x1, x2, xn, X, y, g_fpt, g, co, hy, band, res, floor, costs);
    return pieces_all(p, G, x1, x2, xn, X, y, g_fpt, g, co, hy, band, res, floor, costs);
}
