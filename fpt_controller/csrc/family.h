/*
 * The model family xdd = f(x, v) + g(x, v) u in C: the one C rendering of the
 * terms (fptc_layout.h, FPTC_TERM_*) and their partials, for the solvers and
 * the tracker of this core. The numpy rendering is
 * fpt_controller.models._combination; both evaluate every term and sum in the
 * same short trees, so they give the same values up to the C library's sin,
 * cos and tanh.
 *
 * The trees are written once, over a mask of the terms a sum may hold: with
 * FAMILY_ALL every term is evaluated, as in numpy; a solver that knows its
 * model has only the terms of eq. (9) (FAMILY_EQ9) is compiled a second time
 * with that mask, and the absent terms drop out of the trees (a sum of a term
 * with a term known to be absent is the term itself: the same value, but for
 * the sign of a zero).
 *
 * Internal to the core (inlined into each solver's loops).
 */
#ifndef FPTC_FAMILY_H
#define FPTC_FAMILY_H

#include <math.h>

#include "fptc_layout.h"

#if defined(__GNUC__) || defined(__clang__)
#define FAMILY_INLINE static inline __attribute__((always_inline))
#else
#define FAMILY_INLINE static inline
#endif

#define TERM_BIT(t) (1u << FPTC_TERM_##t)
/* every term */
#define FAMILY_ALL ((1u << FPTC_N_TERM) - 1u)
/* the terms of eq. (9) as a member of the family (VanDerPol.as_affine) */
#define FAMILY_EQ9 (TERM_BIT(ONE) | TERM_BIT(X) | TERM_BIT(V) | TERM_BIT(X3) | TERM_BIT(X2V))

/* A partial sum and whether it can hold a term under the mask. */
typedef struct {
    double v;
    int on;
} Sum;

FAMILY_INLINE Sum term(unsigned mask, int t, double value)
{
    Sum s;
    s.on = (int)((mask >> t) & 1u);
    s.v = s.on ? value : 0.0;
    return s;
}

FAMILY_INLINE Sum plus(Sum a, Sum b)
{
    Sum s;
    s.on = a.on | b.on;
    s.v = a.on ? (b.on ? a.v + b.v : a.v) : b.v;
    return s;
}

FAMILY_INLINE Sum minus(Sum a, Sum b)
{
    Sum s;
    s.on = a.on | b.on;
    s.v = a.on ? (b.on ? a.v - b.v : a.v) : (b.on ? -b.v : 0.0);
    return s;
}

/* A sum over the terms and its partials: value, d/dx, d/dv, d2/dx2, d2/dxdv, d2/dv2. */
typedef struct {
    double v, x, d, xx, xd, dd;
} Partials;

/* sum_k c[k] term_k(x, v) over the terms in mask and, for order 2, its partials
 * (order 0: the value only). */
FAMILY_INLINE Partials family_sum(const double c[], double eps, double x, double v, int order,
                                  unsigned mask)
{
    Partials p;
    double sn = 0.0, cs = 0.0, t = 0.0, d1 = 0.0, d2 = 0.0;
    const double x2 = x * x, xv = x * v, v2 = v * v;
    const unsigned trig = TERM_BIT(SIN) | TERM_BIT(COS);
#define T(name, value) term(mask, FPTC_TERM_##name, value)
    if ((mask & trig) && (c[FPTC_TERM_SIN] != 0.0 || c[FPTC_TERM_COS] != 0.0)) {
        sn = sin(x);
        cs = cos(x);
    }
    if ((mask & TERM_BIT(TANH)) && c[FPTC_TERM_TANH] != 0.0) {
        t = tanh(v / eps);
        d1 = (1.0 - t * t) / eps;
        d2 = ((-2.0 * t) * d1) / eps;
    }
    p.v = plus(plus(plus(plus(plus(T(ONE, c[0]), T(X, c[1] * x)),
                              plus(T(V, c[2] * v), T(X2, c[3] * x2))),
                         plus(plus(T(XV, c[4] * xv), T(V2, c[5] * v2)),
                              plus(T(X3, c[6] * (x2 * x)), T(X2V, c[7] * (x2 * v))))),
                    plus(T(XV2, c[8] * (x * v2)), T(V3, c[9] * (v2 * v)))),
               plus(plus(T(SIN, c[10] * sn), T(COS, c[11] * cs)), T(TANH, c[12] * t))).v;
    if (order == 0) {
        p.x = p.d = p.xx = p.xd = p.dd = 0.0;
        return p;
    }
    p.x = plus(plus(plus(plus(T(X, c[1]), T(X2, (2.0 * c[3]) * x)),
                         plus(T(XV, c[4] * v), T(X3, (3.0 * c[6]) * x2))),
                    plus(T(X2V, (2.0 * c[7]) * xv), T(XV2, c[8] * v2))),
               minus(T(SIN, c[10] * cs), T(COS, c[11] * sn))).v;
    p.d = plus(plus(plus(plus(T(V, c[2]), T(XV, c[4] * x)),
                         plus(T(V2, (2.0 * c[5]) * v), T(X2V, c[7] * x2))),
                    plus(T(XV2, (2.0 * c[8]) * xv), T(V3, (3.0 * c[9]) * v2))),
               T(TANH, c[12] * d1)).v;
    p.xx = minus(plus(plus(T(X2, 2.0 * c[3]), T(X3, (6.0 * c[6]) * x)), T(X2V, (2.0 * c[7]) * v)),
                 plus(T(SIN, c[10] * sn), T(COS, c[11] * cs))).v;
    p.xd = plus(plus(T(XV, c[4]), T(X2V, (2.0 * c[7]) * x)), T(XV2, (2.0 * c[8]) * v)).v;
    p.dd = plus(plus(plus(T(V2, 2.0 * c[5]), T(XV2, (2.0 * c[8]) * x)), T(V3, (6.0 * c[9]) * v)),
                T(TANH, c[12] * d2)).v;
#undef T
    return p;
}

/* Whether g has any term but the constant (else its partials vanish and are skipped). */
static inline int family_g_varies(const FptcFamily *m)
{
    int k;
    for (k = 1; k < FPTC_N_TERM; k++)
        if (m->g[k] != 0.0) return 1;
    return 0;
}

/* Whether the model has only the terms of eq. (9) and a constant g (FAMILY_EQ9 holds). */
static inline int family_is_eq9(const FptcFamily *m)
{
    int k;
    if (family_g_varies(m)) return 0;
    for (k = 0; k < FPTC_N_TERM; k++)
        if (!((FAMILY_EQ9 >> k) & 1u) && m->f[k] != 0.0) return 0;
    return 1;
}

/* f(x, v, u) and the partials the horizon problem needs. */
typedef struct {
    double f, fx, fxd, fu, fxx, fxxd, fxdxd, fxu, fxdu;
} Model;

/* The model at (x, v, u); gvar = family_g_varies(m), mask FAMILY_ALL or (when
 * family_is_eq9) FAMILY_EQ9. */
FAMILY_INLINE Model family_model(const FptcFamily *m, int gvar, double x, double v, double u,
                                 unsigned mask)
{
    Model r;
    const Partials F = family_sum(m->f, m->eps, x, v, 2, mask);
    if (!gvar) {
        const double g = m->g[0];
        r.f = F.v + g * u;
        r.fx = F.x;
        r.fxd = F.d;
        r.fu = g;
        r.fxx = F.xx;
        r.fxxd = F.xd;
        r.fxdxd = F.dd;
        r.fxu = 0.0;
        r.fxdu = 0.0;
        return r;
    }
    {
        const Partials G = family_sum(m->g, m->eps, x, v, 2, mask);
        r.f = F.v + G.v * u;
        r.fx = F.x + G.x * u;
        r.fxd = F.d + G.d * u;
        r.fu = G.v;
        r.fxx = F.xx + G.xx * u;
        r.fxxd = F.xd + G.xd * u;
        r.fxdxd = F.dd + G.dd * u;
        r.fxu = G.x;
        r.fxdu = G.d;
    }
    return r;
}

/* f(x, v, u) alone over the terms in mask (FAMILY_ALL: the tracker's model, as
 * AffineModel.f). */
FAMILY_INLINE double family_value(const FptcFamily *m, double x, double v, double u,
                                  unsigned mask)
{
    return family_sum(m->f, m->eps, x, v, 0, mask).v
           + family_sum(m->g, m->eps, x, v, 0, mask).v * u;
}

#endif /* FPTC_FAMILY_H */
