/* Benchmark only: fptc_solve / fptc_newton on the same horizon `repeats` times,
 * X reset from X0 before each, timed inside C (no ctypes call per solve);
 * seconds per solve. */
#define _POSIX_C_SOURCE 199309L
#include <string.h>
#include <time.h>

#include "fpt_controller.h"

/* Seconds from a to b, per solve of `repeats`. */
static double per_solve(struct timespec a, struct timespec b, int repeats)
{
    return ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / repeats;
}

double fptc_bench_solve(const double X0[], double X[], int n, double x1, double x2,
                        const double xn[], const double cfg[], const double opt[], double vec[],
                        double co[], double res[], int repeats)
{
    struct timespec a, b;
    int r, status;
    double g0, gn, tr, ct, lc;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (r = 0; r < repeats; r++) {
        memcpy(X, X0, sizeof(double) * (size_t)n);
        fptc_solve(X, n, x1, x2, xn, cfg, opt, vec, co, NULL, res, &status, &g0, &gn, &tr, &ct,
                   &lc);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    return per_solve(a, b, repeats);
}

double fptc_bench_newton(const double X0[], double X[], int n, double x1, double x2,
                         const double xn[], const double cfg[], const double opt[],
                         const double regs[], int nregs, double vec[], double co[],
                         double band[], char flags[], double res[], int repeats)
{
    struct timespec a, b;
    int r, status;
    double g0, gn, tr, ct, lc;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (r = 0; r < repeats; r++) {
        memcpy(X, X0, sizeof(double) * (size_t)n);
        fptc_newton(X, n, x1, x2, xn, cfg, opt, regs, nregs, vec, co, band, FPTC_BANDWIDTH,
                    flags, NULL, res, &status, &g0, &gn, &tr, &ct, &lc);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    return per_solve(a, b, repeats);
}
