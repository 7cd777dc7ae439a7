/*
 * One step of the receding-horizon controller (fptc.h): every R steps a new
 * horizon is planned (its start as fpt_controller.problem.initial_guess /
 * warm_start, the solve, the plan's differences as cosim.master's loop takes
 * them), then the adaptive tracker (fpt_controller.tracker.AdaptiveTracker:
 * the PD law, the fpt or tanh deformation, the inverse dynamics, the force
 * limits without wind-up). The operations and their order are the Python
 * code's, so a run gives the same forces bit for bit either way.
 */
#define FPTC_LAYOUT_SIZES /* this file defines fptc_layout_size */

#include <math.h>
#include <string.h>

#include "family.h"
#include "fptc.h"

/* eq. (9): VanDerPol.f and VanDerPol.inverse */
static double vdp_f(const double p[], double x, double xd, double u)
{
    const double m = p[0], k = p[1], b = p[2], d = p[3], c = p[4], e = p[5];
    return ((((-k) * x - (b * (x * x - d)) * xd) - ((c * x) * x) * x) + e * u) / m;
}

static double vdp_inverse(const double p[], double x, double xd, double xdd)
{
    const double m = p[0], k = p[1], b = p[2], d = p[3], c = p[4], e = p[5];
    return (((m * xdd + k * x) + (b * (x * x - d)) * xd) + ((c * x) * x) * x) / e;
}

/* the tracker's model: f(x, xd, u) and the force that gives xdd */
static double model_f(const FptcController *c, double x, double xd, double u)
{
    if (c->model == FPTC_MODEL_EQ9) return vdp_f(c->vdp, x, xd, u);
    return family_value(&c->problem.model, x, xd, u, FAMILY_ALL);
}

static double model_inverse(const FptcController *c, double x, double xd, double xdd)
{
    const FptcFamily *m = &c->problem.model;
    if (c->model == FPTC_MODEL_EQ9) return vdp_inverse(c->vdp, x, xd, xdd);
    return (xdd - family_sum(m->f, m->eps, x, xd, 0, FAMILY_ALL).v)
           / family_sum(m->g, m->eps, x, xd, 0, FAMILY_ALL).v;
}

/* np.minimum(np.maximum(u, lo), hi) of one value */
static double clip(double u, double lo, double hi)
{
    u = u >= lo ? u : lo;
    return u <= hi ? u : hi;
}

/* The start of a solve into X0: initial_guess (first) or warm_start from the last plan X. */
static void start(const FptcController *c, int first, double X0[], const double X[], double x1,
                  double x2)
{
    const FptcProblem *p = &c->problem;
    const int m = c->G - 2, shift = c->warm_shift;
    const int box = p->u_min > -INFINITY || p->u_max < INFINITY;
    const double dt = p->dt, dt2 = dt * dt;
    int finite = 1, j;
    double a, b;
    for (j = 0; j < m; j++) {
        if (first) {
            X0[m + j] = box ? clip(0.0, p->u_min, p->u_max) : 0.0;
            X0[2 * m + j] = 0.0;
        } else {
            const int i = j + shift < m - 1 ? j + shift : m - 1;
            X0[m + j] = X[m + i];
            X0[2 * m + j] = X[2 * m + i];
            if (!(isfinite(X0[m + j]) && isfinite(X0[2 * m + j]))) finite = 0;
        }
    }
    if (!finite) {
        for (j = 0; j < m; j++) {
            X0[m + j] = 0.0;
            X0[2 * m + j] = 0.0;
        }
    }
    if (box && !first)
        for (j = 0; j < m; j++) X0[m + j] = clip(X0[m + j], p->u_min, p->u_max);
    a = x1;
    b = x2;
    for (j = 0; j < m; j++) { /* positions from the discrete model under these forces */
        const double next = (b + (b - a)) + dt2 * model_f(c, a, (b - a) / dt, X0[m + j]);
        X0[j] = next;
        a = b;
        b = next;
    }
}

void fptc_plan_layout(int32_t G, FptcPlanLayout *out)
{
    const int64_t m = G - 2, n = 3 * m;
    out->X = 0;
    out->X0 = n;
    out->x = 2 * n;
    out->xd = 2 * n + G;
    out->xdd = 2 * n + 2 * G;
    out->residuals = 2 * n + 3 * G;
    out->size = 2 * n + 3 * G + m;
    out->work = fptc_work_size(G);
}

void fptc_reset(FptcMemory *mem)
{
    memset(mem, 0, sizeof *mem);
    mem->u_prev = NAN;
    mem->horizon = -1;
}

void fptc_commit(FptcMemory *mem, double xdd)
{
    mem->xdd_prev = xdd;
    mem->has_xdd_prev = 1;
}

/* Plan the horizon at step k from (x1, x2); 0 on success. */
static int replan(const FptcController *c, FptcMemory *mem, double plan[], double work[],
                  const double xn[], double x1, double x2, double hist[], FptcTick *out)
{
    const int G = c->G, R = c->R, m = G - 2, n = 3 * m;
    const double inv_dt = 1.0 / c->dt, inv_dt2 = 1.0 / (c->dt * c->dt);
    FptcPlanLayout L;
    double *X, *X0, *px, *pxd, *pxdd, *Xw = work;
    int ok = isfinite(x1) && isfinite(x2), i;
    fptc_plan_layout(G, &L);
    X = plan + L.X;
    X0 = plan + L.X0;
    px = plan + L.x;
    pxd = plan + L.xd;
    pxdd = plan + L.xdd;
    out->x1 = x1;
    out->x2 = x2;
    if (ok) {
        start(c, !mem->has_plan, X0, X, x1, x2);
        for (i = 0; i < n; i++)
            if (!isfinite(X0[i])) ok = 0;
        for (i = 0; i < G; i++)
            if (!isfinite(xn[i])) ok = 0;
    }
    mem->horizon += 1;
    out->replanned = 1;
    if (!ok) {
        out->solve.status = FPTC_STATUS_DIVERGED;
        out->solve.iterations = 0;
        out->solve.grad_norm0 = out->solve.grad_norm = NAN;
        out->solve.tracking = out->solve.control = out->solve.lambda_c = NAN;
        return 1;
    }
    memcpy(Xw, X0, (size_t)n * sizeof(double));
    fptc_solve(&c->problem, &c->solver, G, x1, x2, xn, Xw, work + n, hist, NULL,
               plan + L.residuals, &out->solve);
    out->solved = 1;
    ok = out->solve.status != FPTC_STATUS_DIVERGED
         && isfinite((out->solve.tracking + out->solve.control) + out->solve.lambda_c);
    for (i = 0; i < n; i++)
        if (!isfinite(Xw[i])) ok = 0;
    if (!ok) return 1;
    memcpy(X, Xw, (size_t)n * sizeof(double));
    px[0] = x1;
    px[1] = x2;
    for (i = 0; i < m; i++) px[2 + i] = Xw[i];
    for (i = 0; i < R; i++) {
        pxd[i] = (px[i + 1] - px[i]) * inv_dt;
        pxdd[i] = ((px[i + 2] - 2.0 * px[i + 1]) + px[i]) * inv_dt2;
    }
    mem->has_plan = 1;
    return 0;
}

/* The deformed acceleration r from the desired one (AdaptiveTracker.step). */
static double deform(const FptcController *c, const FptcMemory *mem, double t, double xdd_des)
{
    double h;
    if (!mem->has_xdd_prev || !mem->has_r_prev || !c->adaptive || t < c->t_on) return xdd_des;
    h = mem->xdd_prev - xdd_des;
    if (c->deformation == FPTC_DEFORMATION_FPT) {
        if (h == 0.0) return mem->r_prev;
        return mem->r_prev + ((c->slope * (c->a_dc * fabs(h) + c->xi_star) + c->offset)
                              - c->xi_star) * (h > 0.0 ? 1.0 : -1.0);
    }
    return (mem->r_prev + c->tanh_k) * (1.0 + c->tanh_b * tanh(c->tanh_a * h)) - c->tanh_k;
}

int fptc_tick(const FptcController *c, FptcMemory *mem, double plan[], double work[],
              const double xn[], int64_t k, double x, double xd, double hist[], FptcTick *out)
{
    const int G = c->G, R = c->R;
    const double dt = c->dt, lam = c->lambda_;
    const double t = c->t0 + (double)k * dt;
    const int j = (int)(k % R);
    FptcPlanLayout L;
    double x_opt, xd_opt, xdd_opt, xdd_des, r, u;
    fptc_plan_layout(G, &L);
    out->replanned = 0;
    out->solved = 0;
    out->saturated = 0;
    if (j == 0) {
        const double *px = plan + L.x;
        const int from_plan = mem->has_plan && c->chained;
        const double x1 = from_plan ? px[R] : x, x2 = from_plan ? px[R + 1] : x + dt * xd;
        if (replan(c, mem, plan, work, xn, x1, x2, hist, out)) return 1;
    }
    x_opt = plan[L.x + j];
    xd_opt = plan[L.xd + j];
    xdd_opt = plan[L.xdd + j];
    xdd_des = (xdd_opt + (2.0 * lam) * (xd_opt - xd)) + (lam * lam) * (x_opt - x);
    r = deform(c, mem, t, xdd_des);
    u = model_inverse(c, x, xd, r);
    if (c->limited) {
        double lo = c->u_min, hi = c->u_max;
        if (mem->has_t_prev && isfinite(c->du_max)) {
            const double room = c->du_max * (t - mem->t_prev);
            const double v_lo = mem->u_prev - room, v_hi = mem->u_prev + room;
            lo = v_lo > lo ? v_lo : lo;
            hi = v_hi < hi ? v_hi : hi;
        }
        mem->t_prev = t;
        mem->has_t_prev = 1;
        out->saturated = !(lo <= u && u <= hi) && !isnan(u);
        if (out->saturated) { /* no wind-up: the deformation goes on from what is applied */
            u = lo > u ? lo : u;
            u = hi < u ? hi : u;
            r = model_f(c, x, xd, u);
        }
    }
    mem->r_prev = r;
    mem->has_r_prev = 1;
    mem->u_prev = u;
    out->u = u;
    out->x_opt = x_opt;
    out->xd_opt = xd_opt;
    out->xdd_opt = xdd_opt;
    out->xdd_des = xdd_des;
    out->r = r;
    return 0;
}

void fptc_vdp_positions(double out[], int64_t n, double x, double v, double u, double h,
                        int32_t substeps, const double p[6])
{
    int64_t i;
    int32_t s;
    if (n < 1) return;
    out[0] = x;
    for (i = 1; i < n; i++) {
        for (s = 0; s < substeps; s++) { /* fpt_controller.models.rk4, term for term */
            const double a1 = vdp_f(p, x, v, u);
            const double x2 = x + (0.5 * h) * v, v2 = v + (0.5 * h) * a1;
            const double a2 = vdp_f(p, x2, v2, u);
            const double x3 = x + (0.5 * h) * v2, v3 = v + (0.5 * h) * a2;
            const double a3 = vdp_f(p, x3, v3, u);
            const double x4 = x + h * v3, v4 = v + h * a3;
            const double a4 = vdp_f(p, x4, v4, u);
            x += (h / 6.0) * (((v + 2.0 * v2) + 2.0 * v3) + v4);
            v += (h / 6.0) * (((a1 + 2.0 * a2) + 2.0 * a3) + a4);
        }
        out[i] = x;
    }
}
