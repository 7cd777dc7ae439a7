/*
 * Benchmark only: a plant FMU's calls of one communication step made from C, as
 * the compiled master loop (cosim/csrc/loop.c) makes them: set the force u, get
 * the acceleration a, doStep, get the position and velocity. The functions come
 * as the addresses FMUPlant.step_calls() gives, called with the prototypes loop.c
 * uses (cosim/csrc/fmi_calls.h). Nothing else runs between the calls, so
 * the time per step is the FMU's own plus the calls' indirection: the FMU's part
 * of the compiled loop's floor.
 */
#if !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>

#include "fmi_calls.h" /* cosim/csrc: the prototypes loop.c calls through */

static double seconds(clockid_t clock)
{
    struct timespec ts;
    clock_gettime(clock, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* One step's calls at time t; the number of calls that returned more than Warning. */
static int step_fmi2(void *c, void *set_real, void *get_real, void *do_step, uint32_t vr_u,
                     uint32_t vr_a, int has_a, const uint32_t vr_out[], size_t n_out, double u,
                     double t, double dt, double out[])
{
    double a;
    int bad = ((FmiSet2)set_real)(c, &vr_u, 1, &u) > FMI_WARNING;
    if (has_a) bad += ((FmiGet2)get_real)(c, &vr_a, 1, &a) > FMI_WARNING;
    bad += ((FmiDoStep2)do_step)(c, t, dt, 1) > FMI_WARNING;
    bad += ((FmiGet2)get_real)(c, vr_out, n_out, out) > FMI_WARNING;
    return bad;
}

static int step_fmi3(void *c, void *set_real, void *get_real, void *do_step, uint32_t vr_u,
                     uint32_t vr_a, int has_a, const uint32_t vr_out[], size_t n_out, double u,
                     double t, double dt, double out[])
{
    bool event = false, terminate = false, early = false;
    double a, last_t = 0.0;
    int bad = ((FmiSet3)set_real)(c, &vr_u, 1, &u, 1) > FMI_WARNING;
    if (has_a) bad += ((FmiGet3)get_real)(c, &vr_a, 1, &a, 1) > FMI_WARNING;
    bad += ((FmiDoStep3)do_step)(c, t, dt, true, &event, &terminate, &early, &last_t) > FMI_WARNING;
    bad += ((FmiGet3)get_real)(c, vr_out, n_out, out, n_out) > FMI_WARNING;
    return bad + (terminate ? 1 : 0);
}

/* n steps of size dt from t0 under the force u; per step, the wall time into
 * per_step[0] and the thread's CPU time into per_step[1] (s). Returns the number of
 * calls that failed (status above Warning, or an FMI 3.0 doStep asking to terminate), or -1
 * for more outputs than the position and velocity. */
int bench_fmu_calls(int fmi3, void *component, void *set_real, void *get_real, void *do_step,
                    uint32_t vr_u, uint32_t vr_a, int has_a, const uint32_t vr_out[],
                    int32_t n_out, int64_t n, double t0, double dt, double u, double per_step[2])
{
    double out[2] = {0.0, 0.0};
    int64_t k;
    int bad = 0;
    if (n_out < 1 || n_out > 2) return -1; /* the position, and the velocity if there is one */
    const double w0 = seconds(CLOCK_MONOTONIC), c0 = seconds(CLOCK_THREAD_CPUTIME_ID);
    for (k = 0; k < n; k++) {
        const double t = t0 + (double)k * dt;
        bad += (fmi3 ? step_fmi3 : step_fmi2)(component, set_real, get_real, do_step, vr_u,
                                              vr_a, has_a, vr_out, (size_t)n_out, u, t, dt,
                                              out);
    }
    per_step[0] = (seconds(CLOCK_MONOTONIC) - w0) / (double)(n > 0 ? n : 1);
    per_step[1] = (seconds(CLOCK_THREAD_CPUTIME_ID) - c0) / (double)(n > 0 ? n : 1);
    return bad;
}
