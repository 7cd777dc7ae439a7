/*
 * Benchmark only: the controller core's horizon solve timed from C, and the
 * floor of the fpt iteration's non-integer powers.
 *
 * bench_solves calls fptc_solve through its address in the core's library
 * (fpt_controller.core.library(), as the compiled loop calls fptc_tick), once per
 * horizon, each from its own start, and times each call: the solver alone, with
 * no Python and no foreign-function call around it. The structs are the core's
 * (fptc.h and the header generated from its layout table).
 */
#if !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif

#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "fptc.h"

typedef void (*SolveFn)(const FptcProblem *, const FptcSolver *, int32_t, double, double,
                        const double[], double[], double[], double[], double[], double[],
                        FptcSolve *);

static double seconds(clockid_t clock)
{
    struct timespec ts;
    clock_gettime(clock, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* Horizon i (0 <= i < n) from x1[i], x2[i], the nominal xn + i * G (G positions) and the
 * start X0 + i * 3 (G - 2), solved into X (the same room for all) with the work space
 * work (fptc_work_size(G) doubles), hist (the solver's history length) and res (G - 2).
 * Per horizon: wall[i] and cpu[i] (s, the thread's CPU time), iterations[i] and
 * status[i]. */
void bench_solves(void *solve, const FptcProblem *p, const FptcSolver *s, int32_t G, int64_t n,
                  const double x1[], const double x2[], const double xn[], const double X0[],
                  double X[], double work[], double hist[], double res[], double wall[],
                  double cpu[], int32_t iterations[], int32_t status[])
{
    const size_t size = 3 * (size_t)(G - 2);
    int64_t i;
    FptcSolve out;
    for (i = 0; i < n; i++) {
        double w0, c0;
        memcpy(X, X0 + (size_t)i * size, size * sizeof(double));
        w0 = seconds(CLOCK_MONOTONIC);
        c0 = seconds(CLOCK_THREAD_CPUTIME_ID);
        ((SolveFn)solve)(p, s, G, x1[i], x2[i], xn + (size_t)i * (size_t)G, X, work, hist,
                         NULL, res, &out);
        cpu[i] = seconds(CLOCK_THREAD_CPUTIME_ID) - c0;
        wall[i] = seconds(CLOCK_MONOTONIC) - w0;
        iterations[i] = out.iterations;
        status[i] = out.status;
    }
}

/* Wall seconds of `iterations` passes of one |e_j|^(alpha - 2) per grid point (m
 * points): the non-integer powers the fpt iteration's tracking term needs, alone (e
 * varied per pass so that nothing is hoisted); the thread's CPU time into *cpu. */
double bench_powers(const double e[], int32_t m, double alpha, int32_t iterations, double *cpu)
{
    volatile double sink;
    double acc = 0.0, w0, c0;
    int32_t k, j;
    w0 = seconds(CLOCK_MONOTONIC);
    c0 = seconds(CLOCK_THREAD_CPUTIME_ID);
    for (k = 0; k < iterations; k++) {
        const double d = (double)k * 1e-12;
        for (j = 0; j < m; j++) acc += pow(fabs(e[j] + d), alpha - 2.0);
    }
    sink = acc;
    (void)sink;
    *cpu = seconds(CLOCK_THREAD_CPUTIME_ID) - c0;
    return seconds(CLOCK_MONOTONIC) - w0;
}
