/*
 * The solvers' code that evaluates the model, compiled once per mask of the
 * family's terms (family.h): solvers.c includes this file with MASK and
 * NAMED(f) defined, once for eq. (9)'s terms (FAMILY_EQ9, names ending _eq9)
 * and once for every term (FAMILY_ALL, _all). Not a header of its own.
 */

/* grad Psi into g and the coefficients of the Hessian into co; returns ||grad Psi||.
 * With whole_powers, whole exponents are raised by repeated multiplication. Always
 * inlined: fpt's whole powers and the other constant arguments fold into each caller. */
FAMILY_INLINE double NAMED(gradient_coefficients)(const FptcProblem *p, int gvar, const double X[],
                                                  int n, double x1, double x2, const double xn[],
                                                  double g[], double co[], int whole_powers)
{
    const int m = n / 3;
    const double dt = p->dt, ax = p->a_x, alx = p->alpha_x, au = p->a_u, alu = p->alpha_u,
                 bu = p->b_u, wt = p->terminal_weight;
    const double dt2 = dt * dt;
    const double cx = (alx * (alx - 1.0)) / (ax * ax);
    const double cu = ((bu * alu) * (alu - 1.0)) / (au * au);
    const int kx = whole_powers ? whole(alx - 2.0) : -1;
    const int ku = whole_powers ? whole(alu - 2.0) : -1;
    double acc = 0.0, a = x1, b = x2;
    int j, i;
    for (j = 0; j < m; j++) {
        const double c = X[j], u = X[m + j], lam = X[2 * m + j];
        const double v = (b - a) / dt;
        const Model md = family_model(&p->model, gvar, a, v, u, MASK);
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

/* The dynamics residuals c_j into res and the cost terms at X. */
static void NAMED(finish)(const FptcProblem *p, const double X[], int n, double x1, double x2,
                          const double xn[], double res[], FptcSolve *out)
{
    const int m = n / 3;
    const double dt = p->dt, ax = p->a_x, alx = p->alpha_x, au = p->a_u, alu = p->alpha_u,
                 wt = p->terminal_weight;
    const int gvar = family_g_varies(&p->model);
    double tr = 0.0, ct = 0.0, l = 0.0;
    int j;
    for (j = 0; j < m; j++) {
        const double a = j == 0 ? x1 : (j == 1 ? x2 : X[j - 2]);
        const double b = j == 0 ? x2 : X[j - 1];
        const double c = X[j], u = X[m + j];
        const double v = (b - a) / dt;
        const double f = family_model(&p->model, gvar, a, v, u, MASK).f;
        double w;
        res[j] = ((c - b) - (b - a)) - (dt * dt) * f;
        w = j == m - 1 ? 1.0 + wt : 1.0;
        tr += w * pow(fabs((xn[j + 2] - c) / ax), alx);
        ct += pow(fabs(u / au), alu);
        l += X[2 * m + j] * res[j];
    }
    out->tracking = tr;
    out->control = p->b_u * ct;
    out->lambda_c = l;
}

/* Eq. (8a) with a linear phi on h = J^T g (or g), in place on X. Work: 2 n + 10 m. */
static void NAMED(fpt)(const FptcProblem *p, const FptcFptOptions *o, double X[], int n, double x1,
                       double x2, const double xn[], double work[], double hist[], double xhist[],
                       FptcSolve *out)
{
    const int m = n / 3, gvar = family_g_varies(&p->model);
    const int jacobian = o->preconditioner == FPTC_PRECONDITIONER_JACOBIAN_T;
    double *g = work, *h = jacobian ? work + n : work, *co = work + 2 * n;
    double gn = NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, g, co, 1);
    int k = 0, code = FPTC_STATUS_MAX_ITER, it, i;
    out->grad_norm0 = gn;
    record(hist, xhist, 0, gn, X, n);
    if (!isfinite(gn)) {
        code = FPTC_STATUS_DIVERGED;
    } else if (o->tol >= 0.0 && gn <= o->tol) {
        code = FPTC_STATUS_CONVERGED;
    } else {
        const double limit = o->divergence_factor * (gn >= 1e-300 ? gn : 1e-300);
        for (it = 0; it < o->iterations; it++) {
            const double hn = jacobian ? hess_vec(m, co, g, h) : gn;
            if (hn > 0.0) {
                const double s = ((o->slope * (o->a_opt * hn + o->xi_star) + o->offset)
                                  - o->xi_star) / hn;
                for (i = 0; i < n; i++) X[i] += s * h[i];
            }
            gn = NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, g, co, 1);
            k = it + 1;
            record(hist, xhist, k, gn, X, n);
            if (!isfinite(gn) || gn > limit) {
                code = FPTC_STATUS_DIVERGED;
                break;
            }
            if (o->tol >= 0.0 && gn <= o->tol) {
                code = FPTC_STATUS_CONVERGED;
                break;
            }
        }
    }
    out->iterations = k;
    out->status = code;
    out->grad_norm = gn;
}

/* grad Psi into g (exact powers); returns its norm */
static double NAMED(gradient)(const FptcProblem *p, int gvar, const double X[], int n, double x1,
                              double x2, const double xn[], double g[])
{
    const int m = n / 3;
    const double dt = p->dt, ax = p->a_x, alx = p->alpha_x, au = p->a_u, alu = p->alpha_u,
                 bu = p->b_u, wt = p->terminal_weight;
    const double dt2 = dt * dt;
    double a = x1, b = x2, acc = 0.0;
    int i, j;
    for (i = 0; i < m; i++) g[i] = 0.0;
    for (j = 0; j < m; j++) {
        const double c = X[j], u = X[m + j], lam = X[2 * m + j];
        const double v = (b - a) / dt;
        const Model md = family_model(&p->model, gvar, a, v, u, MASK);
        const double s = u / au;
        if (j >= 2) g[j - 2] += lam * ((-dt2) * md.fx + dt * md.fxd);
        if (j >= 1) g[j - 1] += lam * ((-dt) * md.fxd);
        g[m + j] = ((bu * alu) / au) * spow(s, alu - 1.0) - (lam * dt2) * md.fu;
        g[2 * m + j] = ((c - b) - (b - a)) - dt2 * md.f;
        a = b;
        b = c;
    }
    for (i = 0; i < m; i++) {
        const double e = (xn[i + 2] - X[i]) / ax;
        const double w = i == m - 1 ? 1.0 + wt : 1.0;
        const double l2 = i + 2 < m ? X[2 * m + i + 2] : 0.0;
        const double l1 = i + 1 < m ? X[2 * m + i + 1] : 0.0;
        const double l0 = X[2 * m + i];
        g[i] += (((-w) * alx) / ax) * spow(e, alx - 1.0);
        g[i] += (l2 - l1) - (l1 - l0);
    }
    for (i = 0; i < n; i++) acc += g[i] * g[i];
    return sqrt(acc);
}

/* The round-off floor of ||grad Psi|| at X (HorizonProblem.gradient_floor); rx has m doubles. */
static double NAMED(floor_into)(const FptcProblem *p, int gvar, const double X[], int n, double x1,
                                double x2, const double xn[], double rx[])
{
    const int m = n / 3;
    const double dt = p->dt, ax = p->a_x, alx = p->alpha_x, au = p->a_u, alu = p->alpha_u,
                 bu = p->b_u, wt = p->terminal_weight;
    const double dt2 = dt * dt;
    double acc = 0.0;
    int j;
    for (j = 0; j < m; j++) rx[j] = 0.0;
    for (j = 0; j < m; j++) {
        const double a = j == 0 ? x1 : (j == 1 ? x2 : X[j - 2]);
        const double b = j == 0 ? x2 : X[j - 1];
        const double c = X[j], u = X[m + j], lam = X[2 * m + j];
        const double v = (b - a) / dt;
        const Model md = family_model(&p->model, gvar, a, v, u, MASK);
        const double w = j == m - 1 ? 1.0 + wt : 1.0;
        double ru, rc;
        if (j >= 2) rx[j - 2] += fabs(lam * ((1.0 - dt2 * md.fx) + dt * md.fxd));
        if (j >= 1) rx[j - 1] += fabs(lam * (2.0 + dt * md.fxd));
        rx[j] += fabs(lam) + ((w * alx) / ax) * pow(fabs((xn[j + 2] - c) / ax), alx - 1.0);
        ru = ((bu * alu) / au) * pow(fabs(u / au), alu - 1.0) + fabs((lam * dt2) * md.fu);
        rc = ((fabs(c) + 2.0 * fabs(b)) + fabs(a)) + dt2 * fabs(md.f);
        acc += ru * ru + rc * rc;
    }
    for (j = 0; j < m; j++) acc += rx[j] * rx[j];
    return 2.220446049250313e-16 * sqrt(acc);
}

/* The residual Newton drives to zero: grad Psi, or with bounds the natural residual. */
static double NAMED(residual)(const FptcProblem *p, int gvar, const double X[], int n, double x1,
                              double x2, const double xn[], double g[], char active[])
{
    double gn = NAMED(gradient)(p, gvar, X, n, x1, x2, xn, g);
    if (bounded(p)) gn = box(p, X, n, g, active);
    return gn;
}

/* One Newton step on the position rows in the positions alone (a tridiagonal solve): taken
 * when it lowers the residual and leaves the dynamics residuals below max(before, cap). */
static double NAMED(polish)(const FptcProblem *p, int gvar, double X[], int n, double g[],
                            double gn, double x1, double x2, const double xn[], const double co[],
                            double Xp[], double gp[], double diag[], double off[], double rhs[],
                            double cap, char active[])
{
    const int m = n / 3;
    double gpn, cmax_old = 0.0, cmax_new = 0.0;
    int i, j;
    for (i = 0; i < m; i++) {
        diag[i] = (CO(0, i) + (i + 2 < m ? CO(4, i + 2) : 0.0)) + (i + 1 < m ? CO(7, i + 1) : 0.0);
        off[i] = i + 2 < m ? CO(5, i + 2) : 0.0;
        rhs[i] = -g[i];
    }
    for (i = 1; i < m; i++) {
        double w;
        if (diag[i - 1] == 0.0) return gn;
        w = off[i - 1] / diag[i - 1];
        diag[i] -= w * off[i - 1];
        rhs[i] -= w * rhs[i - 1];
    }
    if (diag[m - 1] == 0.0) return gn;
    rhs[m - 1] /= diag[m - 1];
    for (i = m - 2; i >= 0; i--) rhs[i] = (rhs[i] - off[i] * rhs[i + 1]) / diag[i];
    for (i = 0; i < n; i++) Xp[i] = X[i];
    for (i = 0; i < m; i++) {
        if (!isfinite(rhs[i])) return gn;
        Xp[i] += rhs[i];
    }
    gpn = NAMED(residual)(p, gvar, Xp, n, x1, x2, xn, gp, active);
    for (j = 0; j < m; j++) {
        const double o = fabs(g[2 * m + j]), w = fabs(gp[2 * m + j]);
        cmax_old = o > cmax_old ? o : cmax_old;
        cmax_new = w > cmax_new ? w : cmax_new;
    }
    if (isfinite(gpn) && gpn < gn && cmax_new <= (cap > cmax_old ? cap : cmax_old)) {
        for (i = 0; i < n; i++) {
            X[i] = Xp[i];
            g[i] = gp[i];
        }
        return gpn;
    }
    return gn;
}

/* Damped Newton (semismooth with bounds) on grad Psi = 0, in place on X.
 * Work: 8 n + 10 m + n (3 KL + 1) + m (two flag rows of m chars). */
static void NAMED(newton)(const FptcProblem *p, const FptcNewtonOptions *o, double X[], int n,
                          double x1, double x2, const double xn[], double work[], double hist[],
                          double xhist[], FptcSolve *out)
{
    const int m = n / 3, gvar = family_g_varies(&p->model);
    const double tol = o->tol, armijo = o->armijo, min_step = o->min_step;
    double *g = work, *gt = work + n, *Xt = work + 2 * n, *rhs = work + 3 * n,
           *dp = work + 4 * n, *sign = work + 5 * n, *diag = work + 6 * n, *off = work + 7 * n;
    double *co = work + 8 * n, *Bw = co + N_COEFFICIENTS * m;
    char *active = (char *)(Bw + (size_t)n * BW), *act_t = active + m;
    const int box_on = bounded(p);
    const double lo = p->u_min, hi = p->u_max;
    int max_iter = o->max_iter;
    double gn, limit;
    int it = 0, code = -1, i, j, r, q;
    for (j = 0; j < m; j++) {
        sign[3 * j] = 1.0;
        sign[3 * j + 1] = -1.0;
        sign[3 * j + 2] = 1.0;
    }
    gn = NAMED(residual)(p, gvar, X, n, x1, x2, xn, g, active);
    out->grad_norm0 = gn;
    record(hist, xhist, 0, gn, X, n);
    if (!isfinite(gn)) {
        code = FPTC_STATUS_DIVERGED;
        max_iter = 0;
    }
    limit = o->divergence_factor * (gn >= 1e-300 ? gn : 1e-300);
    while (it < max_iter) { /* every pass accepts a step or ends with a status */
        int accepted = 0;
        double gtn = 0.0;
        if (gn <= tol) {
            code = FPTC_STATUS_CONVERGED;
            break;
        }
        NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, g, co, 0);
        if (box_on) box(p, X, n, g, active);
        for (r = 0; r < o->n_shifts + 1; r++) {
            const double delta = r == 0 ? 0.0 : o->shifts[r - 1];
            int finite = 1;
            double t;
            /* assembled again for each shift (the factorisation overwrites it) */
            assemble(co, m, Bw);
            if (box_on) { /* held controls: identity rows, step -r */
                for (j = 0; j < m; j++) {
                    if (active[j]) {
                        const int pr = 3 * j;
                        const int q0 = pr - KL > 0 ? pr - KL : 0;
                        const int q1 = n < pr + KL + 1 ? n : pr + KL + 1;
                        for (q = q0; q < q1; q++) Bw[pr * BW + q - pr + KL] = 0.0;
                        Bw[pr * BW + KL] = 1.0;
                    }
                }
            }
            if (delta != 0.0) {
                for (i = 0; i < n; i++) Bw[i * BW + KL] += delta * sign[i];
                if (box_on)
                    for (j = 0; j < m; j++)
                        if (active[j]) Bw[3 * j * BW + KL] = 1.0;
            }
            for (i = 0; i < m; i++) { /* rhs = -g in the banded order */
                rhs[3 * i + 2] = -g[i];
                rhs[3 * i] = -g[m + i];
                rhs[3 * i + 1] = -g[2 * m + i];
            }
            if (!band_solve(Bw, n, rhs, dp)) continue;
            for (i = 0; i < n; i++) {
                if (!isfinite(dp[i])) {
                    finite = 0;
                    break;
                }
            }
            if (!finite) continue;
            t = 1.0;
            while (t >= min_step) {
                for (i = 0; i < m; i++) {
                    Xt[i] = X[i] + t * dp[3 * i + 2];
                    Xt[m + i] = X[m + i] + t * dp[3 * i];
                    Xt[2 * m + i] = X[2 * m + i] + t * dp[3 * i + 1];
                }
                if (box_on) {
                    for (i = 0; i < m; i++) {
                        if (Xt[m + i] < lo) Xt[m + i] = lo;
                        if (Xt[m + i] > hi) Xt[m + i] = hi;
                    }
                }
                gtn = NAMED(residual)(p, gvar, Xt, n, x1, x2, xn, gt, act_t);
                if (isfinite(gtn) && gtn * gtn <= ((1.0 - (2.0 * armijo) * t) * gn) * gn) {
                    accepted = 1;
                    break;
                }
                t *= 0.5;
            }
            if (accepted) break;
        }
        if (accepted) {
            const int slow = gtn > 0.5 * gn;
            for (i = 0; i < n; i++) {
                X[i] = Xt[i];
                g[i] = gt[i];
            }
            gn = gtn;
            it += 1;
            record(hist, xhist, it, gn, X, n);
            if (gn > limit) {
                code = FPTC_STATUS_DIVERGED;
                break;
            }
            if (!slow || gn <= tol || it >= max_iter) continue;
        }
        /* stalled: no step, or a step that gained less than half */
        if (o->polish && gn <= NAMED(floor_into)(p, gvar, X, n, x1, x2, xn, diag)) {
            double gpn;
            NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, g, co, 0);
            if (box_on) box(p, X, n, g, active);
            gpn = NAMED(polish)(p, gvar, X, n, g, gn, x1, x2, xn, co, Xt, gt, diag, off, rhs,
                         o->polish_cap, act_t);
            if (gpn < 0.5 * gn) {
                gn = gpn;
                it += 1;
                record(hist, xhist, it, gn, X, n);
                continue;
            }
        }
        if (o->roundoff_floor && gn <= NAMED(floor_into)(p, gvar, X, n, x1, x2, xn, diag)) {
            code = FPTC_STATUS_FLOOR;
            break;
        }
        if (!accepted) {
            code = FPTC_STATUS_SINGULAR;
            break;
        }
    }
    if (code < 0) code = gn <= tol ? FPTC_STATUS_CONVERGED : FPTC_STATUS_MAX_ITER;
    out->iterations = it;
    out->status = code;
    out->grad_norm = gn;
}

static double NAMED(pieces)(const FptcProblem *p, int G, double x1, double x2, const double xn[],
                            const double X[], const double y[], double g_fpt[], double g[],
                            double co[], double hy[], double band[], double res[], double *floor,
                            FptcSolve *costs)
{
    const int m = G - 2, n = 3 * m, gvar = family_g_varies(&p->model);
    double gn;
    NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, g_fpt, co, 1);
    gn = NAMED(gradient)(p, gvar, X, n, x1, x2, xn, g);
    NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, hy, co, 0); /* exact powers */
    hess_vec(m, co, y, hy);
    assemble(co, m, band);
    *floor = NAMED(floor_into)(p, gvar, X, n, x1, x2, xn, res);
    NAMED(finish)(p, X, n, x1, x2, xn, res, costs);
    return gn;
}

/* The free positions of X from its controls by the discrete model (HorizonProblem.propagate)
 * and the cost J = tracking + control at them (HorizonProblem.cost_terms). */
static double NAMED(propagate_cost)(const FptcProblem *p, double X[], int m, double x1, double x2,
                                    const double xn[])
{
    const double dt = p->dt, dt2 = dt * dt, ax = p->a_x, au = p->a_u;
    double a = x1, b = x2, tr = 0.0, ct = 0.0;
    int j;
    for (j = 0; j < m; j++) {
        const double u = X[m + j];
        const double next =
            (b + (b - a)) + dt2 * family_value(&p->model, a, (b - a) / dt, u, MASK);
        const double w = j == m - 1 ? 1.0 + p->terminal_weight : 1.0;
        X[j] = next;
        a = b;
        b = next;
        tr += w * pow(fabs((xn[j + 2] - next) / ax), p->alpha_x);
        ct += pow(fabs(u / au), p->alpha_u);
    }
    return tr + p->b_u * ct;
}


/* dc_j/dx_j and dc_j/dx_{j+1} of the constraints at X into ca, cb (m each). */
static void NAMED(constraint_slopes)(const FptcProblem *p, int gvar, const double X[], int m,
                                     double x1, double x2, double ca[], double cb[])
{
    const double dt = p->dt, dt2 = dt * dt;
    double a = x1, b = x2;
    int j;
    for (j = 0; j < m; j++) {
        const Model md = family_model(&p->model, gvar, a, (b - a) / dt, X[m + j], MASK);
        ca[j] = (1.0 - dt2 * md.fx) + dt * md.fxd;
        cb[j] = -2.0 - dt * md.fxd;
        a = b;
        b = X[j];
    }
}


/* The multipliers that zero the position rows of grad Psi at X's positions and controls
 * into X (HorizonProblem.multipliers); ca, cb: m doubles of work each. */
static void NAMED(multipliers)(const FptcProblem *p, int gvar, double X[], int m, double x1,
                               double x2, const double xn[], double ca[], double cb[])
{
    const double ax = p->a_x, alx = p->alpha_x;
    double *lam = X + 2 * m;
    int k;
    NAMED(constraint_slopes)(p, gvar, X, m, x1, x2, ca, cb);
    for (k = m - 1; k >= 0; k--) {
        const double w = k == m - 1 ? 1.0 + p->terminal_weight : 1.0;
        double acc = (((-w) * alx) / ax) * spow((xn[k + 2] - X[k]) / ax, alx - 1.0);
        if (k + 1 < m) acc += lam[k + 1] * cb[k + 1];
        if (k + 2 < m) acc += lam[k + 2] * ca[k + 2];
        lam[k] = -acc;
    }
}


/* The projected solver's iterate: its point's gradient g (held control rows 0), the
 * Hessian's coefficients co, the held controls; returns the gradient's norm. */
static double NAMED(projected_point)(const FptcProblem *p, int gvar, double X[], int n, double x1,
                                     double x2, const double xn[], double g[], double scratch[],
                                     double co[], char held[])
{
    const int m = n / 3;
    double acc = 0.0;
    int i, j;
    NAMED(multipliers)(p, gvar, X, m, x1, x2, xn, scratch, scratch + m);
    NAMED(gradient_coefficients)(p, gvar, X, n, x1, x2, xn, scratch, co, 0);
    NAMED(gradient)(p, gvar, X, n, x1, x2, xn, g);
    for (j = 0; j < m; j++) {
        const double u = X[m + j], gu = g[m + j];
        held[j] = (char)((u <= p->u_min && gu > 0.0) || (u >= p->u_max && gu < 0.0));
        if (held[j]) g[m + j] = 0.0;
    }
    for (i = 0; i < n; i++) acc += g[i] * g[i];
    return sqrt(acc);
}


/* The control step du clipped to the box from X into Xt (positions propagated), its cost,
 * predicted fall and size; y and hy: n doubles of work each. */
static Trial NAMED(projected_trial)(const FptcProblem *p, const FptcProjectedOptions *o,
                                    const double X[], const double g[], const double co[],
                                    const double du[], double slope, double dmd, double mu, int m,
                                    double x1, double x2, const double xn[], double Xt[],
                                    double y[], double hy[])
{
    const int n = 3 * m;
    const double lo = p->u_min, hi = p->u_max;
    Trial t;
    int j;
    t.clipped = 0;
    for (j = 0; j < m; j++) {
        const double free = X[m + j] + du[j];
        double c = free >= lo ? free : lo;
        c = c <= hi ? c : hi;
        if (c != free) t.clipped = 1;
        Xt[m + j] = c;
        Xt[2 * m + j] = 0.0;
    }
    t.cost = NAMED(propagate_cost)(p, Xt, m, x1, x2, xn);
    t.small = 1;
    for (j = 0; j < m; j++) {
        if (!(fabs(Xt[m + j] - X[m + j]) <= o->tol * p->a_u)) t.small = 0;
        if (!(fabs(Xt[j] - X[j]) <= o->tol * p->a_x)) t.small = 0;
    }
    if (t.clipped) { /* the model along the clipped step: the linearised positions */
        double gs = 0.0, q = 0.0, d0 = 0.0, d1 = 0.0;
        for (j = 0; j < m; j++) {
            const double s = Xt[m + j] - X[m + j];
            const double d2 = -((CO(2, j) * d0 + CO(3, j) * d1) + CO(6, j) * s);
            y[j] = d2;
            y[m + j] = s;
            y[2 * m + j] = 0.0;
            gs += g[m + j] * s;
            d0 = d1;
            d1 = d2;
        }
        hess_vec(m, co, y, hy);
        for (j = 0; j < n; j++) q += y[j] * hy[j];
        t.predicted = -(gs + 0.5 * q);
    } else {
        t.predicted = -0.5 * slope + 0.5 * mu * dmd;
    }
    t.rho = 0.0;
    return t;
}


/* The trial Xt (cost *cost) doubled while the cost falls (the reference's
 * _Run.extrapolated); Xc: n doubles of work. */
static void NAMED(extrapolate)(const FptcProblem *p, const FptcProjectedOptions *o,
                               const double X[], const double du[], int m, double x1, double x2,
                               const double xn[], double Xt[], double *cost, double Xc[])
{
    const double lo = p->u_min, hi = p->u_max;
    double t = 1.0;
    int d, j;
    for (d = 0; d < o->max_doublings; d++) {
        int clipped = 0;
        double c;
        t *= 2.0;
        for (j = 0; j < m; j++) {
            const double free = X[m + j] + t * du[j];
            double v = free >= lo ? free : lo;
            v = v <= hi ? v : hi;
            if (v != free) clipped = 1;
            Xc[m + j] = v;
            Xc[2 * m + j] = 0.0;
        }
        c = NAMED(propagate_cost)(p, Xc, m, x1, x2, xn);
        if (!(c < *cost)) break;
        memcpy(Xt, Xc, (size_t)(3 * m) * sizeof(double));
        *cost = c;
        if (clipped) break;
    }
}


/* Projected Newton on the controls, the dynamics eliminated, in place on X (the reference:
 * fpt_controller.solvers.projected). Work: 11 n + 10 m + n (3 KL + 1) + m chars. */
static void NAMED(projected)(const FptcProblem *p, const FptcProjectedOptions *o, double X[],
                             int n, double x1, double x2, const double xn[], double work[],
                             double hist[], double xhist[], FptcSolve *out)
{
    const int m = n / 3, gvar = family_g_varies(&p->model);
    const double lo = p->u_min, hi = p->u_max, ax = p->a_x, au = p->a_u;
    double *g = work, *scratch = work + n, *rhs = work + 2 * n, *dp = work + 3 * n,
           *Xt = work + 4 * n, *Xc = work + 5 * n, *y = work + 6 * n, *hy = work + 7 * n,
           *du = work + 8 * n, *units = work + 9 * n, *co = work + 10 * n,
           *Bw = co + N_COEFFICIENTS * m;
    char *held = (char *)(Bw + (size_t)n * BW);
    double cost, gn, rel = 0.0, nu = 2.0;
    int k = 0, code = FPTC_STATUS_MAX_ITER, i, j;
    unknown_units(p, m, units);
    for (j = 0; j < m; j++) {
        double c = X[m + j] >= lo ? X[m + j] : lo;
        X[m + j] = c <= hi ? c : hi;
    }
    cost = NAMED(propagate_cost)(p, X, m, x1, x2, xn);
    gn = NAMED(projected_point)(p, gvar, X, n, x1, x2, xn, g, scratch, co, held);
    out->grad_norm0 = gn;
    record(hist, xhist, 0, gn, X, n);
    if (!(isfinite(cost) && isfinite(gn))) {
        code = FPTC_STATUS_DIVERGED;
    } else {
        while (k < o->max_iter) {
            int any = 0, outcome = TRIAL_REJECTED;
            double floor, scale;
            for (j = 0; j < m; j++)
                if (g[m + j] != 0.0) any = 1;
            if (!any) {
                code = FPTC_STATUS_CONVERGED;
                break;
            }
            floor = cost_floor(p, X, m, xn, cost);
            scale = projected_system(co, m, units, held, 0.0, Bw);
            while (k < o->max_iter) { /* solves until a step is taken or the solve ends */
                const double mu = rel * scale;
                const int full = rel <= o->shift;
                int found = 1;
                double slope = 0.0, dmd = 0.0;
                Trial t = {0.0, 0.0, 0.0, 0, 0};
                k += 1;
                projected_system(co, m, units, held, mu, Bw);
                for (i = 0; i < m; i++) { /* -g in units of A_x and A_u */
                    rhs[3 * i] = units[3 * i] * -g[m + i];
                    rhs[3 * i + 1] = 0.0;
                    rhs[3 * i + 2] = 0.0;
                }
                if (!band_solve(Bw, n, rhs, dp)) found = 0;
                for (i = 0; found && i < n; i++) {
                    dp[i] = units[i] * dp[i];
                    if (!isfinite(dp[i])) found = 0;
                }
                if (found) { /* controls on a bound the step pushes out: held, solved again */
                    int out = 0;
                    for (j = 0; j < m; j++) {
                        const double u = X[m + j], d = dp[3 * j];
                        if (!held[j] && ((u <= lo && d < 0.0) || (u >= hi && d > 0.0))) {
                            held[j] = 1;
                            g[m + j] = 0.0;
                            out = 1;
                        }
                    }
                    if (out) {
                        scale = projected_system(co, m, units, held, 0.0, Bw);
                        record(hist, xhist, k, gn, X, n);
                        continue;
                    }
                }
                if (found) {
                    for (j = 0; j < m; j++) {
                        const double dxj = dp[3 * j + 2] / ax, duj = dp[3 * j] / au;
                        du[j] = dp[3 * j];
                        slope += g[m + j] * dp[3 * j];
                        dmd += dxj * dxj + duj * duj;
                    }
                    if (!(slope < 0.0)) found = 0;
                }
                if (found) {
                    t = NAMED(projected_trial)(p, o, X, g, co, du, slope, dmd, mu, m, x1, x2,
                                               xn, Xt, y, hy);
                    outcome = projected_judge(o, &t, cost, full, floor);
                } else {
                    outcome = TRIAL_REJECTED;
                }
                if (outcome == TRIAL_REJECTED) {
                    rel = rel * nu > o->shift ? rel * nu : o->shift;
                    nu *= 2.0;
                    record(hist, xhist, k, gn, X, n);
                    if (!(rel <= FPTC_PROJECTED_MAX_SHIFT)) {
                        code = FPTC_STATUS_SINGULAR;
                        goto done;
                    }
                    continue;
                }
                if (outcome == TRIAL_CONVERGED || outcome == TRIAL_FLOOR) {
                    if (t.cost <= cost + floor) {
                        memcpy(X, Xt, (size_t)n * sizeof(double));
                        cost = t.cost;
                        gn = NAMED(projected_point)(p, gvar, X, n, x1, x2, xn, g, scratch, co,
                                                    held);
                    }
                    record(hist, xhist, k, gn, X, n);
                    code = outcome == TRIAL_CONVERGED ? FPTC_STATUS_CONVERGED : FPTC_STATUS_FLOOR;
                    goto done;
                }
                if (t.rho > FPTC_PROJECTED_EXTRAPOLATE && o->extrapolate && !t.clipped && full)
                    NAMED(extrapolate)(p, o, X, du, m, x1, x2, xn, Xt, &t.cost, Xc);
                rel = shrunk(rel, t.rho, o->shift);
                nu = 2.0;
                memcpy(X, Xt, (size_t)n * sizeof(double));
                cost = t.cost;
                gn = NAMED(projected_point)(p, gvar, X, n, x1, x2, xn, g, scratch, co, held);
                record(hist, xhist, k, gn, X, n);
                break;
            }
        }
    }
done:
    out->iterations = k;
    out->status = code;
    out->grad_norm = gn;
}
