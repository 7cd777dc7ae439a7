/*
 * The controller's math in C99 (see fpt_controller.h). Each function names
 * the numba function it transliterates; the expressions keep their order and
 * grouping (Python's left-to-right evaluation written out with brackets).
 */
#include "fpt_controller.h"

#include <math.h>
#include <stddef.h>

/* ------------------------------------------------------------------ powers */

/* _kernels._whole */
static int whole(double p)
{
    if (0.0 <= p && p <= 64.0 && p == floor(p)) return (int)p;
    return -1;
}

/* _kernels._ipow */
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

/* _kernels._apow2 */
static double apow2(double x, double alpha, int k)
{
    if (x == 0.0) return alpha == 2.0 ? 1.0 : 0.0;
    if (k >= 0) return ipow(fabs(x), k);
    return pow(fabs(x), alpha - 2.0);
}

/* ------------------------------------------------------------------ the model */

/* value and partials (value, d/dx, d/dv, d2/dx2, d2/dxdv, d2/dv2) */
typedef struct { double v[6]; } Partials;

/* _kernels._polynomial */
static Partials polynomial(const double c[], int k, double a, double v)
{
    Partials p;
    const double x2 = a * a, xv = a * v, v2 = v * v;
    const int d = k + 13;
    p.v[0] = (((c[k] + c[k + 1] * a) + (c[k + 2] * v + c[k + 3] * x2))
              + ((c[k + 4] * xv + c[k + 5] * v2) + (c[k + 6] * (x2 * a) + c[k + 7] * (x2 * v))))
             + (c[k + 8] * (a * v2) + c[k + 9] * (v2 * v));
    p.v[1] = ((c[k + 1] + c[d] * a) + (c[k + 4] * v + c[d + 2] * x2))
             + (c[d + 4] * xv + c[k + 8] * v2);
    p.v[2] = ((c[k + 2] + c[k + 4] * a) + (c[d + 1] * v + c[k + 7] * x2))
             + (c[d + 5] * xv + c[d + 6] * v2);
    p.v[3] = (c[d] + c[d + 3] * a) + c[d + 4] * v;
    p.v[4] = (c[k + 4] + c[d + 4] * a) + c[d + 5] * v;
    p.v[5] = (c[d + 1] + c[d + 5] * a) + c[d + 7] * v;
    return p;
}

/* _kernels._shape9 */
static Partials shape9(const double c[], int k, double a, double v)
{
    Partials p;
    const double x2 = a * a, xv = a * v;
    const int d = k + 13;
    p.v[0] = ((c[k] + c[k + 1] * a) + c[k + 2] * v) + (c[k + 6] * (x2 * a) + c[k + 7] * (x2 * v));
    p.v[1] = (c[k + 1] + c[d + 2] * x2) + c[d + 4] * xv;
    p.v[2] = c[k + 2] + c[k + 7] * x2;
    p.v[3] = c[d + 3] * a + c[d + 4] * v;
    p.v[4] = c[d + 4] * a;
    p.v[5] = 0.0;
    return p;
}

/* _kernels._combination */
static Partials combination(const double c[], int k, double a, double v, double sn, double cs,
                            double t, double d1, double d2)
{
    Partials p = polynomial(c, k, a, v);
    p.v[0] = p.v[0] + ((c[k + 10] * sn + c[k + 11] * cs) + c[k + 12] * t);
    p.v[1] = p.v[1] + (c[k + 10] * cs - c[k + 11] * sn);
    p.v[2] = p.v[2] + c[k + 12] * d1;
    p.v[3] = p.v[3] - (c[k + 10] * sn + c[k + 11] * cs);
    p.v[5] = p.v[5] + c[k + 12] * d2;
    return p;
}

/* f, f_x, f_xd, f_u, f_xx, f_xxd, f_xdxd, f_xu, f_xdu */
typedef struct { double f, fx, fxd, fu, fxx, fxxd, fxdxd, fxu, fxdu; } Model;

/* _kernels._affine */
static Model affine(Partials F, Partials G, double u, int gvar)
{
    Model m;
    if (!gvar) {
        const double g = G.v[0];
        m.f = F.v[0] + g * u; m.fx = F.v[1]; m.fxd = F.v[2]; m.fu = g;
        m.fxx = F.v[3]; m.fxxd = F.v[4]; m.fxdxd = F.v[5]; m.fxu = 0.0; m.fxdu = 0.0;
        return m;
    }
    m.f = F.v[0] + G.v[0] * u;
    m.fx = F.v[1] + G.v[1] * u;
    m.fxd = F.v[2] + G.v[2] * u;
    m.fu = G.v[0];
    m.fxx = F.v[3] + G.v[3] * u;
    m.fxxd = F.v[4] + G.v[4] * u;
    m.fxdxd = F.v[5] + G.v[5] * u;
    m.fxu = G.v[1];
    m.fxdu = G.v[2];
    return m;
}

static Partials constant(double g)
{
    Partials p = {{g, 0.0, 0.0, 0.0, 0.0, 0.0}};
    return p;
}

/* _kernels._model */
static Model model(double a, double v, double u, const double cfg[])
{
    int gvar;
    double sn = 0.0, cs = 0.0, t = 0.0, d1 = 0.0, d2 = 0.0;
    Partials G;
    if (cfg[FPTC_SHAPE9] != 0.0)
        return affine(shape9(cfg, FPTC_F0, a, v), constant(cfg[FPTC_G0]), u, 0);
    gvar = cfg[FPTC_GVAR] != 0.0;
    if (cfg[FPTC_TRIG] == 0.0 && cfg[FPTC_TANH] == 0.0) {
        G = gvar ? polynomial(cfg, FPTC_G0, a, v) : constant(cfg[FPTC_G0]);
        return affine(polynomial(cfg, FPTC_F0, a, v), G, u, gvar);
    }
    if (cfg[FPTC_TRIG] != 0.0) {
        sn = sin(a);
        cs = cos(a);
    }
    if (cfg[FPTC_TANH] != 0.0) {
        const double eps = cfg[FPTC_EPS];
        t = tanh(v / eps);
        d1 = (1.0 - t * t) / eps;
        d2 = ((-2.0 * t) * d1) / eps;
    }
    if (!gvar) G = constant(cfg[FPTC_G0]);
    else if (cfg[FPTC_GTRANS] == 0.0) G = polynomial(cfg, FPTC_G0, a, v);
    else G = combination(cfg, FPTC_G0, a, v, sn, cs, t, d1, d2);
    return affine(combination(cfg, FPTC_F0, a, v, sn, cs, t, d1, d2), G, u, gvar);
}

/* ------------------------------------------------------------------ the FPT kernel */

#define CO(r, j) co[(r) * m + (j)]

/* _kernels._gradient_coefficients (whole = true) */
static double gradient_coefficients(const double X[], int n, double x1, double x2,
                                    const double xn[], const double cfg[], double g[],
                                    double co[])
{
    const int m = n / 3;
    const double dt = cfg[0], ax = cfg[1], alx = cfg[2], au = cfg[3], alu = cfg[4], bu = cfg[5],
                 wt = cfg[6];
    const double dt2 = dt * dt;
    const double cx = (alx * (alx - 1.0)) / (ax * ax);
    const double cu = ((bu * alu) * (alu - 1.0)) / (au * au);
    const int kx = whole(alx - 2.0), ku = whole(alu - 2.0);
    double acc = 0.0, a = x1, b = x2;
    int j, i;
    for (j = 0; j < m; j++) {
        const double c = X[j], u = X[m + j], lam = X[2 * m + j];
        const double v = (b - a) / dt;
        const Model md = model(a, v, u, cfg);
        double s, ps, gu, gc, w, e, pe;
        if (j >= 2) {
            double r = g[j - 2] + lam * ((-dt2) * md.fx + dt * md.fxd);
            const double l1 = X[2 * m + j - 1];
            r += (lam - l1) - (l1 - X[2 * m + j - 2]);
            g[j - 2] = r;
            acc += r * r;
        }
        if (j >= 1) g[j - 1] += lam * ((-dt) * md.fxd);
        s = u / au;
        ps = apow2(s, alu, ku);
        gu = ((bu * alu) / au) * (s * ps) - (lam * dt2) * md.fu;
        gc = ((c - b) - (b - a)) - dt2 * md.f;
        g[m + j] = gu;
        g[2 * m + j] = gc;
        acc += gu * gu + gc * gc;
        a = b;
        b = c;
        w = j == m - 1 ? 1.0 + wt : 1.0;
        e = (xn[j + 2] - c) / ax;
        pe = apow2(e, alx, kx);
        g[j] = (((-w) * alx) / ax) * (e * pe);
        CO(0, j) = (w * cx) * pe;
        CO(1, j) = cu * ps;
        CO(2, j) = (1.0 - dt2 * md.fx) + dt * md.fxd;
        CO(3, j) = -2.0 - dt * md.fxd;
        CO(4, j) = lam * (((-dt2) * md.fxx + (2.0 * dt) * md.fxxd) - md.fxdxd);
        CO(5, j) = lam * ((-dt) * md.fxxd + md.fxdxd);
        CO(6, j) = (-dt2) * md.fu;
        CO(7, j) = lam * (-md.fxdxd);
        CO(8, j) = lam * ((-dt2) * md.fxu + dt * md.fxdu);
        CO(9, j) = lam * ((-dt) * md.fxdu);
    }
    for (i = m - 2 > 0 ? m - 2 : 0; i < m; i++) {
        const double l1 = i + 1 < m ? X[2 * m + i + 1] : 0.0;
        const double r = g[i] + ((0.0 - l1) - (l1 - X[2 * m + i]));
        g[i] = r;
        acc += r * r;
    }
    return sqrt(acc);
}

/* _kernels._hess_vec */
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

/* _kernels._finish */
static void finish(const double X[], int n, double x1, double x2, const double xn[],
                   const double cfg[], double res[], double *tracking, double *control,
                   double *lc)
{
    const int m = n / 3;
    const double dt = cfg[0], ax = cfg[1], alx = cfg[2], au = cfg[3], alu = cfg[4], bu = cfg[5],
                 wt = cfg[6];
    double tr = 0.0, ct = 0.0, l = 0.0;
    int j;
    for (j = 0; j < m; j++) {
        const double a = j == 0 ? x1 : (j == 1 ? x2 : X[j - 2]);
        const double b = j == 0 ? x2 : X[j - 1];
        const double c = X[j], u = X[m + j];
        const double v = (b - a) / dt;
        const double f = model(a, v, u, cfg).f;
        double w;
        res[j] = ((c - b) - (b - a)) - (dt * dt) * f;
        w = j == m - 1 ? 1.0 + wt : 1.0;
        tr += w * pow(fabs((xn[j + 2] - c) / ax), alx);
        ct += pow(fabs(u / au), alu);
        l += X[2 * m + j] * res[j];
    }
    *tracking = tr;
    *control = bu * ct;
    *lc = l;
}

/* _kernels.fpt_solve_kernel (record = false) */
int fptc_solve(double X[], int n, double x1, double x2, const double xn[], const double cfg[],
               const double opt[], double vec[], double co[], double hist[], double res[],
               int *status, double *g0, double *gn_out, double *tracking, double *control,
               double *lc)
{
    const int m = n / 3;
    const double a_opt = opt[FPTC_A], slope = opt[FPTC_SLOPE], offset = opt[FPTC_OFFSET],
                 xi = opt[FPTC_XI], tol = opt[FPTC_TOL];
    const int iters = (int)opt[FPTC_ITERATIONS];
    const int jacobian = opt[FPTC_PRECONDITIONER] == 0.0;
    double *g = vec, *h = jacobian ? vec + n : vec;
    double gn = gradient_coefficients(X, n, x1, x2, xn, cfg, g, co);
    int k = 0, code = FPTC_MAX_ITER, it, i;
    *g0 = gn;
    if (hist) hist[0] = gn;
    if (!isfinite(gn)) {
        code = FPTC_DIVERGED;
    } else if (tol >= 0.0 && gn <= tol) {
        code = FPTC_CONVERGED;
    } else {
        const double limit = opt[FPTC_DIVERGENCE] * (gn >= 1e-300 ? gn : 1e-300);
        for (it = 0; it < iters; it++) {
            const double hn = jacobian ? hess_vec(m, co, g, h) : gn;
            if (hn > 0.0) {
                const double s = ((slope * (a_opt * hn + xi) + offset) - xi) / hn;
                for (i = 0; i < n; i++) X[i] += s * h[i];
            }
            gn = gradient_coefficients(X, n, x1, x2, xn, cfg, g, co);
            k = it + 1;
            if (hist) hist[k] = gn;
            if (!isfinite(gn) || gn > limit) {
                code = FPTC_DIVERGED;
                break;
            }
            if (tol >= 0.0 && gn <= tol) {
                code = FPTC_CONVERGED;
                break;
            }
        }
    }
    finish(X, n, x1, x2, xn, cfg, res, tracking, control, lc);
    *status = code;
    *gn_out = gn;
    return k;
}

/* ------------------------------------------------------------------ one tick */

/* _generator_kernel.vdp_f / VanDerPol.f */
static double vdp_f(const double p[], double x, double xd, double u)
{
    const double m = p[0], k = p[1], b = p[2], d = p[3], c = p[4], e = p[5];
    return ((((-k) * x - (b * (x * x - d)) * xd) - ((c * x) * x) * x) + e * u) / m;
}

/* _generator_kernel.vdp_inverse / VanDerPol.inverse */
static double vdp_inverse(const double p[], double x, double xd, double xdd)
{
    const double m = p[0], k = p[1], b = p[2], d = p[3], c = p[4], e = p[5];
    return (((m * xdd + k * x) + (b * (x * x - d)) * xd) + ((c * x) * x) * x) / e;
}

/* fastloop._value: sum_k c[k] TERMS[k](x, v) for the 13 coefficients at mp[o:] */
static double value(const double mp[], int o, double eps, double x, double v)
{
    double sn = 0.0, cs = 0.0, t = 0.0;
    double x2, xv, v2;
    if (mp[o + 10] != 0.0 || mp[o + 11] != 0.0) {
        sn = sin(x);
        cs = cos(x);
    }
    if (mp[o + 12] != 0.0) t = tanh(v / eps);
    x2 = x * x;
    xv = x * v;
    v2 = v * v;
    return ((((mp[o] + mp[o + 1] * x) + (mp[o + 2] * v + mp[o + 3] * x2))
             + ((mp[o + 4] * xv + mp[o + 5] * v2) + (mp[o + 6] * (x2 * x) + mp[o + 7] * (x2 * v))))
            + (mp[o + 8] * (x * v2) + mp[o + 9] * (v2 * v)))
           + ((mp[o + 10] * sn + mp[o + 11] * cs) + mp[o + 12] * t);
}

/* fastloop._model_f */
static double model_f(int kind, const double mp[], double x, double xd, double u)
{
    if (kind == 0) return vdp_f(mp, x, xd, u);
    return value(mp, 1, mp[0], x, xd) + value(mp, 14, mp[0], x, xd) * u;
}

/* fastloop._model_inverse */
static double model_inverse(int kind, const double mp[], double x, double xd, double xdd)
{
    if (kind == 0) return vdp_inverse(mp, x, xd, xdd);
    return (xdd - value(mp, 1, mp[0], x, xd)) / value(mp, 14, mp[0], x, xd);
}

/* fastloop._clip */
static double clip(double u, double lo, double hi)
{
    u = u >= lo ? u : lo;
    return u <= hi ? u : hi;
}

/* fastloop._start: initial_guess (first) or warm_start into X0 */
static void start(int first, double X0[], const double planX[], double x1, double x2, int m,
                  int shift, int bounded, double lo, double hi, int kind, const double mp[],
                  double dt)
{
    int finite = 1, j;
    double dt2, a, b;
    for (j = 0; j < m; j++) {
        if (first) {
            X0[m + j] = bounded ? clip(0.0, lo, hi) : 0.0;
            X0[2 * m + j] = 0.0;
        } else {
            const int i = j + shift < m - 1 ? j + shift : m - 1;
            X0[m + j] = planX[m + i];
            X0[2 * m + j] = planX[2 * m + i];
            if (!(isfinite(X0[m + j]) && isfinite(X0[2 * m + j]))) finite = 0;
        }
    }
    if (!finite) {
        for (j = 0; j < m; j++) {
            X0[m + j] = 0.0;
            X0[2 * m + j] = 0.0;
        }
    }
    if (bounded && !first)
        for (j = 0; j < m; j++) X0[m + j] = clip(X0[m + j], lo, hi);
    dt2 = dt * dt;
    a = x1;
    b = x2;
    for (j = 0; j < m; j++) {
        const double c = (b + (b - a)) + dt2 * model_f(kind, mp, a, (b - a) / dt, X0[m + j]);
        X0[j] = c;
        a = b;
        b = c;
    }
}

int fptc_state_size(int G) { return FPTC_STATE_SIZE(G); }
int fptc_work_size(int G) { return FPTC_WORK_SIZE(G); }

void fptc_reset(double state[], int G)
{
    int i;
    for (i = 0; i < FPTC_STATE_SIZE(G); i++) state[i] = 0.0;
    state[FPTC_S_U_PREV] = NAN;
    state[FPTC_S_HORIZON] = -1.0;
}

void fptc_commit(double state[], double xdd)
{
    state[FPTC_S_XDD_PREV] = xdd;
    state[FPTC_S_HAS_XDD_PREV] = 1.0;
}

/* One step of fastloop._chunk up to the plant's calls. */
int fptc_tick(const int64_t ip[], const double fp[], const double mp[], const double cfg[],
              const double opt[], const double xn[], int64_t k, double x, double xd,
              double state[], double work[], FptcTick *out)
{
    const int G = (int)ip[FPTC_I_G], R = (int)ip[FPTC_I_R];
    const int m = G - 2, n = 3 * m;
    const int mkind = (int)ip[FPTC_I_MODEL];
    const int bounded = ip[FPTC_I_BOUNDED] != 0;
    const double dt = fp[FPTC_F_DT], lam = fp[FPTC_F_LAMBDA];
    const double t = fp[FPTC_F_T0] + (double)k * dt;
    double *st = state;
    double *planX = state + FPTC_S_SCALARS, *px = planX + n, *pxd = px + G, *pxdd = pxd + G;
    double *X0 = work, *Xw = X0 + n, *vec = Xw + n, *co = vec + 2 * n, *res = co + 10 * m;
    const int j = (int)(k % R);
    double x_opt, xd_opt, xdd_opt, xdd_des, r, u;
    int i;
    out->replanned = 0;
    out->saturated = 0;
    if (j == 0) {
        const int first = st[FPTC_S_HAS_PLAN] == 0.0;
        double x1, x2, g0, gn, tracking, control, lc;
        int ok, code, iters;
        if (first || ip[FPTC_I_CHAINED] == 0) {
            x1 = x;
            x2 = x + dt * xd;
        } else {
            x1 = px[R];
            x2 = px[R + 1];
        }
        ok = isfinite(x1) && isfinite(x2);
        if (ok) {
            start(first, X0, planX, x1, x2, m, (int)ip[FPTC_I_SHIFT], bounded, fp[FPTC_F_P_U_MIN],
                  fp[FPTC_F_P_U_MAX], mkind, mp, fp[FPTC_F_P_DT]);
            for (i = 0; i < n; i++)
                if (!isfinite(X0[i])) ok = 0;
            for (i = 0; i < G; i++)
                if (!isfinite(xn[i])) ok = 0;
        }
        st[FPTC_S_HORIZON] += 1.0;
        out->replanned = 1;
        if (!ok) {
            out->status = FPTC_DIVERGED;
            out->iterations = 0;
            return 1;
        }
        for (i = 0; i < n; i++) Xw[i] = X0[i];
        iters = fptc_solve(Xw, n, x1, x2, xn, cfg, opt, vec, co, NULL, res, &code, &g0, &gn,
                           &tracking, &control, &lc);
        out->iterations = iters;
        out->status = code;
        out->psi = tracking + control + lc;
        out->grad_norm0 = g0;
        out->grad_norm = gn;
        ok = code != FPTC_DIVERGED && isfinite(out->psi);
        for (i = 0; i < n; i++)
            if (!isfinite(Xw[i])) ok = 0;
        if (!ok) return 1;
        for (i = 0; i < n; i++) planX[i] = Xw[i];
        px[0] = x1;
        px[1] = x2;
        for (i = 0; i < m; i++) px[2 + i] = Xw[i];
        for (i = 0; i < R; i++) {
            pxd[i] = (px[i + 1] - px[i]) * fp[FPTC_F_INV_DT];
            pxdd[i] = ((px[i + 2] - 2.0 * px[i + 1]) + px[i]) * fp[FPTC_F_INV_DT2];
        }
        st[FPTC_S_HAS_PLAN] = 1.0;
    }
    x_opt = px[j];
    xd_opt = pxd[j];
    xdd_opt = pxdd[j];
    /* the tracker (AdaptiveTracker.step) */
    xdd_des = (xdd_opt + (2.0 * lam) * (xd_opt - xd)) + (lam * lam) * (x_opt - x);
    if (st[FPTC_S_HAS_XDD_PREV] == 0.0 || st[FPTC_S_HAS_R_PREV] == 0.0
        || ip[FPTC_I_ADAPTIVE] == 0 || t < fp[FPTC_F_T_ON]) {
        r = xdd_des;
    } else {
        const double h = st[FPTC_S_XDD_PREV] - xdd_des;
        const double r_prev = st[FPTC_S_R_PREV];
        if (ip[FPTC_I_TANH] == 0) {
            if (h == 0.0) {
                r = r_prev;
            } else {
                const double a_n = fabs(h);
                r = r_prev + ((fp[FPTC_F_SLOPE] * (fp[FPTC_F_A_DC] * a_n + fp[FPTC_F_XI])
                               + fp[FPTC_F_OFFSET]) - fp[FPTC_F_XI]) * (h > 0.0 ? 1.0 : -1.0);
            }
        } else {
            const double kk = fp[FPTC_F_TANH_K];
            r = (r_prev + kk) * (1.0 + fp[FPTC_F_TANH_B] * tanh(fp[FPTC_F_TANH_A] * h)) - kk;
        }
    }
    u = model_inverse(mkind, mp, x, xd, r);
    if (ip[FPTC_I_LIMITED] != 0) {
        double lo = fp[FPTC_F_U_MIN], hi = fp[FPTC_F_U_MAX];
        int sat;
        if (st[FPTC_S_HAS_T_PREV] != 0.0 && isfinite(fp[FPTC_F_DU_MAX])) {
            const double room = fp[FPTC_F_DU_MAX] * (t - st[FPTC_S_T_PREV]);
            const double v_lo = st[FPTC_S_U_PREV] - room, v_hi = st[FPTC_S_U_PREV] + room;
            lo = v_lo > lo ? v_lo : lo;
            hi = v_hi < hi ? v_hi : hi;
        }
        st[FPTC_S_T_PREV] = t;
        st[FPTC_S_HAS_T_PREV] = 1.0;
        sat = !(lo <= u && u <= hi) && !isnan(u);
        out->saturated = sat;
        if (sat) {
            u = lo > u ? lo : u;
            u = hi < u ? hi : u;
            r = model_f(mkind, mp, x, xd, u);
        }
    }
    st[FPTC_S_R_PREV] = r;
    st[FPTC_S_HAS_R_PREV] = 1.0;
    st[FPTC_S_U_PREV] = u;
    out->u = u;
    out->x_opt = x_opt;
    out->xd_opt = xd_opt;
    out->xdd_opt = xdd_opt;
    out->xdd_des = xdd_des;
    out->r = r;
    return 0;
}
