/*
 * The master's fixed-step loop compiled, for a Co-Simulation FMU: each step
 * the controller's step (the core's fptc_tick: a re-plan every R steps, the
 * adaptive tracker, the limits), the FMU's own calls through their function
 * pointers (set the force, read the acceleration, doStep, read position and
 * velocity) and the recorder's rows. The same steps as the Python loop of
 * cosim.master, in the same order, so steps.csv is the same bit for bit but
 * for the timing columns.
 *
 * cosim_chunk runs steps until its last one, the end of the run, or anything
 * that ends the run; the Python side (cosim.compiled_loop) then reports it as
 * the Python loop does. Between chunks the interpreter runs: the progress bar
 * moves and a Ctrl-C stops the run within a chunk's time.
 */
#define COSIM_LAYOUT_SIZES /* this file defines cosim_layout_size */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif

#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "cosim_layout.h"
#include "fmi_calls.h"
#include "fptc.h"

#ifdef _WIN32
#include <windows.h>
static double now(void)
{
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
}
#else
#include <time.h>
/* CLOCK_MONOTONIC: on Linux also Python's time.perf_counter */
static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}
#endif

/* the controller's functions (fptc.h), as the loop is given their addresses */
typedef int (*Tick)(const FptcController *, FptcMemory *, double[], double[], const double[],
                    int64_t, double, double, double[], FptcTick *);
typedef void (*Commit)(FptcMemory *, double);

static int set_force(CosimLoop *L, double u)
{
    return L->fmi3 ? ((FmiSet3)L->set_real)(L->component, &L->vr_u, 1, &u, 1)
                   : ((FmiSet2)L->set_real)(L->component, &L->vr_u, 1, &u);
}

static int get(CosimLoop *L, const uint32_t vr[], size_t n, double out[])
{
    return L->fmi3 ? ((FmiGet3)L->get_real)(L->component, vr, n, out, n)
                   : ((FmiGet2)L->get_real)(L->component, vr, n, out);
}

/* status OK or Warning: go on */
static int ok(int status) { return status == FMI_OK || status == FMI_WARNING; }

/* a Warning is counted (the plant reports them after the run) */
static void count(CosimLoop *L, int status)
{
    if (status == FMI_WARNING) L->warnings += 1;
}

/* The end of a chunk: the next step to run is k, from the measured state x, xd. */
static int stop(CosimLoop *L, int64_t k, double x, double xd, int code)
{
    L->k = k;
    L->x = x;
    L->xd = xd;
    return code;
}

/* The horizon just planned into the records (HorizonResult as the recorder keeps it). */
static void record_horizon(CosimLoop *L, double t, const FptcTick *tk, double solve_time)
{
    const FptcController *c = L->ctrl;
    const int G = c->G, m = G - 2;
    const int64_t row = L->h - L->h0;
    const FptcPlanLayout P = *L->parts;
    int nn = tk->solve.iterations + 1, i;
    if (nn > L->hist_len) nn = L->hist_len;
    memcpy(L->h_grad + row * L->hist_len, L->hist, (size_t)nn * sizeof(double));
    L->h_ngrad[row] = nn;
    for (i = 0; i < m; i++) {
        L->h_u[row * m + i] = L->plan[P.X + m + i];
        L->h_lambda[row * m + i] = L->plan[P.X + 2 * m + i];
        L->h_residuals[row * m + i] = L->plan[P.residuals + i];
    }
    memcpy(L->h_x + row * G, L->plan + P.x, (size_t)G * sizeof(double));
    L->h_scalars[row * 4] = t;
    L->h_scalars[row * 4 + 1] = tk->solve.iterations;
    L->h_scalars[row * 4 + 2] = solve_time;
    L->h_scalars[row * 4 + 3] = (tk->solve.tracking + tk->solve.control) + tk->solve.lambda_c;
    L->h_codes[row] = tk->solve.status;
    L->h += 1;
}

/* The step's row (all but the realised acceleration, which the plant gives next). */
static double *record_step(CosimLoop *L, int64_t k, double t, double x, double xd,
                           const FptcTick *tk, double ctime)
{
    const int32_t *col = L->cols;
    double *row = L->steps + (k - L->steps_k0) * L->n_cols;
    row[col[COSIM_COLUMN_TIME]] = t;
    row[col[COSIM_COLUMN_X_NOM]] = L->nominal[k];
    row[col[COSIM_COLUMN_X_OPT]] = tk->x_opt;
    row[col[COSIM_COLUMN_XD_OPT]] = tk->xd_opt;
    row[col[COSIM_COLUMN_XDD_OPT]] = tk->xdd_opt;
    row[col[COSIM_COLUMN_X]] = x;
    row[col[COSIM_COLUMN_XD]] = xd;
    row[col[COSIM_COLUMN_XDD_DES]] = tk->xdd_des;
    row[col[COSIM_COLUMN_R]] = tk->r;
    row[col[COSIM_COLUMN_U]] = tk->u;
    row[col[COSIM_COLUMN_CONTROLLER_TIME]] = ctime;
    row[col[COSIM_COLUMN_HORIZON]] = (double)L->mem->horizon;
    row[col[COSIM_COLUMN_SATURATED]] = tk->saturated ? 1.0 : 0.0;
    return row;
}

/* The plant's step at t under the force u (FMUPlant.set_input, step, outputs): its new
 * position and velocity into out; COSIM_END_GO, or why the run ends (the failed call in L). */
static int step_plant(CosimLoop *L, double t, double u, double out[2])
{
    const double dt = L->dt;
    double a, fail_t;
    int status, call = COSIM_CALL_SET;
    status = set_force(L, u);
    count(L, status);
    if (ok(status) && L->has_a) {
        call = COSIM_CALL_GET_A;
        status = get(L, &L->vr_a, 1, &a);
        count(L, status);
        if (ok(status)) L->plant_a = a;
    }
    fail_t = L->plant_t;
    if (ok(status)) {
        call = COSIM_CALL_STEP;
        fail_t = t;
        if (L->fmi3) {
            bool event = false, terminate = false, early = false;
            double last_t = 0.0;
            status = ((FmiDoStep3)L->do_step)(L->component, t, dt, true, &event, &terminate,
                                              &early, &last_t);
            count(L, status);
            if (ok(status) && terminate) {
                L->fail_t = t;
                return COSIM_END_FMU_TERMINATED;
            }
        } else {
            status = ((FmiDoStep2)L->do_step)(L->component, t, dt, 1);
            count(L, status);
        }
    }
    if (ok(status)) {
        L->plant_t = t + dt;
        call = COSIM_CALL_GET;
        fail_t = t + dt;
        status = get(L, L->vr_out, (size_t)L->n_out, out);
        count(L, status);
    }
    if (!ok(status)) {
        L->fail_status = status;
        L->fail_call = call;
        L->fail_t = fail_t;
        return COSIM_END_FMU_STATUS;
    }
    return COSIM_END_GO;
}

/* The plant's measured state after its step (velocity and acceleration estimated where the
 * FMU has no such output, as FMUPlant does); 0 where it is not finite. */
static int measure(CosimLoop *L, const double out[2], double *x, double *xd, double *xdd)
{
    const double v_old = L->plant_v;
    *x = out[0];
    *xd = L->has_v ? out[1] : (*x - L->plant_x) / L->dt;
    if (!L->has_a) L->plant_a = (*xd - v_old) / L->dt;
    L->plant_x = *x;
    L->plant_v = *xd;
    *xdd = L->plant_a;
    return isfinite(*x) && isfinite(*xd);
}

/* Run steps L->k .. up to k_end (not past the run's end, nor the records' rows); returns
 * one of COSIM_END_*. Each step: the controller, its records, the plant, its response. */
int cosim_chunk(CosimLoop *L, int64_t k_end)
{
    const FptcController *c = L->ctrl;
    const Tick tick = (Tick)L->tick;
    const Commit commit = (Commit)L->commit;
    double x = L->x, xd = L->xd;
    int64_t k, last = k_end < L->n_steps ? k_end : L->n_steps;
    FptcTick tk;
    if (last > L->steps_k0 + L->steps_rows) last = L->steps_k0 + L->steps_rows;
    for (k = L->k; k < last; k++) {
        const double t = L->t0 + (double)k * L->dt;
        double *row, c0, ctime, out[2], x_next, xd_next, xdd;
        int failed, end;
        if (k % c->R == 0 && L->h - L->h0 >= L->h_rows) /* no room for its horizon */
            return stop(L, k, x, xd, COSIM_END_GO);
        c0 = now();
        failed = tick(c, L->mem, L->plan, L->work, L->nominal + k, k, x, xd, L->hist, &tk);
        ctime = now() - c0;
        if (failed) return stop(L, k, x, xd, COSIM_END_PLAN_FAILED);
        if (tk.replanned) record_horizon(L, t, &tk, ctime);
        row = record_step(L, k, t, x, xd, &tk, ctime);
        if (!isfinite(tk.u)) {
            row[L->cols[COSIM_COLUMN_XDD]] = NAN;
            return stop(L, k + 1, x, xd, COSIM_END_FORCE_NAN);
        }
        end = step_plant(L, t, tk.u, out);
        if (end != COSIM_END_GO) return stop(L, k, x, xd, end);
        failed = !measure(L, out, &x_next, &xd_next, &xdd);
        row[L->cols[COSIM_COLUMN_XDD]] = xdd;
        if (failed) {
            L->x_next = x_next;
            L->xd_next = xd_next;
            return stop(L, k + 1, x, xd, COSIM_END_PLANT_NAN);
        }
        commit(L->mem, xdd);
        x = x_next;
        xd = xd_next;
        L->k = k + 1;
    }
    return stop(L, L->k, x, xd, COSIM_END_GO);
}
