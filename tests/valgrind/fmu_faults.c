/*
 * The fault paths of the `faulty` test FMU (tests/models/faulty), for valgrind
 * memcheck, with the call sequences cosim.plants.FMUPlant makes after each
 * failure (its FMI state machine):
 *
 *   initialisation returns Error     -> FreeInstance only
 *   a step returns Error             -> Reset, a new run, Terminate, FreeInstance
 *   a step returns Error             -> FreeInstance only
 *   a step returns Discard           -> (FMI 2) GetBooleanStatus(fmi2Terminated),
 *                                       Terminate, FreeInstance
 *   Model Exchange step returns Error -> FreeInstance only
 *   initialisation / a step returns Fatal -> no call at all, the library stays
 *                                       loaded (the instance is kept reachable)
 *
 * usage: fmu_faults LIBRARY   (exit 0 when every call returned as expected)
 * build: cc -I<FMU>/sources -I<FMI headers> fmu_faults.c -o fmu_faults -ldl
 */
#include "driver.h"

/* instances after Fatal: never called again, never freed (kept reachable) */
static void *abandoned[4];
static int n_abandoned = 0;

static const double H = 1e-3;

#if FMI_VERSION == 2
static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

/* Instantiate, set one fault parameter (a Real, or a Boolean when is_bool),
 * initialise; returns the status of ExitInitializationMode. */
static fmi2Status start(fmi2Component *out, fmi2Type type, unsigned vr, double value, int is_bool)
{
    fmi2Component c = F(fmi2Instantiate)("faults", type, MODEL_TOKEN, "", &cb, fmi2False, fmi2False);
    fmi2Boolean b = fmi2True;
    *out = c;
    if (!c) {
        fprintf(stderr, "instantiation failed\n");
        exit(3);
    }
    EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    if (is_bool)
        EXPECT(F(fmi2SetBoolean)(c, &vr, 1, &b), fmi2OK);
    else
        EXPECT(F(fmi2SetReal)(c, &vr, 1, &value), fmi2OK);
    EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
    return F(fmi2ExitInitializationMode)(c);
}

/* Co-Simulation steps until one does not return OK; its status. */
static fmi2Status step_until_failure(fmi2Component c)
{
    const unsigned vr_in = vr_u, vr_out[3] = {vr_x, vr_v, vr_a};
    double out[3], u = 1.0, t = 0.0;
    int i;
    for (i = 0; i < 1000; i++, t += H) {
        fmi2Status st;
        EXPECT(F(fmi2SetReal)(c, &vr_in, 1, &u), fmi2OK);
        st = F(fmi2DoStep)(c, t, H, fmi2True);
        if (st != fmi2OK) return st;
        EXPECT(F(fmi2GetReal)(c, vr_out, 3, out), fmi2OK);
    }
    return fmi2OK;
}

static void run_faults(void)
{
    fmi2Component c;
    fmi2Boolean terminated = fmi2True;
    fmi2Real states[2] = {0.0, 0.0}, derivs[2];
    fmi2Boolean enter_event, terminate;
    fmi2EventInfo info;
    const unsigned vr_err = vr_error_at;
    double never = 1e300;
    int i;

    /* initialisation returns Error: FreeInstance only */
    EXPECT(start(&c, fmi2CoSimulation, vr_fail_init, 0.0, 1), fmi2Error);
    F(fmi2FreeInstance)(c);

    /* a step returns Error: Reset, a run without the fault, Terminate, FreeInstance */
    EXPECT(start(&c, fmi2CoSimulation, vr_error_at, 0.02, 0), fmi2OK);
    EXPECT(step_until_failure(c), fmi2Error);
    EXPECT(F(fmi2Reset)(c), fmi2OK);
    EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT(F(fmi2SetReal)(c, &vr_err, 1, &never), fmi2OK);
    EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
    EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
    EXPECT(F(fmi2DoStep)(c, 0.0, H, fmi2True), fmi2OK);
    EXPECT(F(fmi2Terminate)(c), fmi2OK);
    F(fmi2FreeInstance)(c);

    /* a step returns Error: FreeInstance only */
    EXPECT(start(&c, fmi2CoSimulation, vr_error_at, 0.02, 0), fmi2OK);
    EXPECT(step_until_failure(c), fmi2Error);
    F(fmi2FreeInstance)(c);

    /* a step returns Discard: ask fmi2Terminated, Terminate, FreeInstance */
    EXPECT(start(&c, fmi2CoSimulation, vr_discard_at, 0.02, 0), fmi2OK);
    EXPECT(step_until_failure(c), fmi2Discard);
    EXPECT(F(fmi2GetBooleanStatus)(c, fmi2Terminated, &terminated), fmi2OK);
    if (terminated != fmi2False) failures++;
    EXPECT(F(fmi2Terminate)(c), fmi2OK);
    F(fmi2FreeInstance)(c);

    /* Model Exchange: a completed integrator step returns Error: FreeInstance only */
    EXPECT(start(&c, fmi2ModelExchange, vr_error_at, 0.01, 0), fmi2OK);
    EXPECT(F(fmi2NewDiscreteStates)(c, &info), fmi2OK);
    EXPECT(F(fmi2EnterContinuousTimeMode)(c), fmi2OK);
    for (i = 1; i <= 100; i++) {
        fmi2Status st;
        EXPECT(F(fmi2GetDerivatives)(c, derivs, 2), fmi2OK);
        states[0] += H * derivs[0];
        states[1] += H * derivs[1];
        EXPECT(F(fmi2SetTime)(c, i * H), fmi2OK);
        EXPECT(F(fmi2SetContinuousStates)(c, states, 2), fmi2OK);
        st = F(fmi2CompletedIntegratorStep)(c, fmi2True, &enter_event, &terminate);
        if (st != fmi2OK) {
            EXPECT(st, fmi2Error);
            break;
        }
    }
    if (i > 100) failures++;
    F(fmi2FreeInstance)(c);

    /* Fatal in initialisation, then in a step: no further call */
    EXPECT(start(&c, fmi2CoSimulation, vr_fatal_init, 0.0, 1), fmi2Fatal);
    abandoned[n_abandoned++] = c;
    EXPECT(start(&c, fmi2CoSimulation, vr_fatal_at, 0.02, 0), fmi2OK);
    EXPECT(step_until_failure(c), fmi2Fatal);
    abandoned[n_abandoned++] = c;
}

#else /* FMI 3 */

static fmi3Status start(fmi3Instance *out, int me, unsigned vr, double value, int is_bool)
{
    fmi3Instance c = me
        ? F(fmi3InstantiateModelExchange)("faults", MODEL_TOKEN, "", fmi3False, fmi3False, NULL, logger)
        : F(fmi3InstantiateCoSimulation)("faults", MODEL_TOKEN, "", fmi3False, fmi3False, fmi3False,
                                         fmi3False, NULL, 0, NULL, logger, NULL);
    fmi3Boolean b = fmi3True;
    *out = c;
    if (!c) {
        fprintf(stderr, "instantiation failed\n");
        exit(3);
    }
    if (is_bool)
        EXPECT(F(fmi3SetBoolean)(c, &vr, 1, &b, 1), fmi3OK);
    else
        EXPECT(F(fmi3SetFloat64)(c, &vr, 1, &value, 1), fmi3OK);
    EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
    return F(fmi3ExitInitializationMode)(c);
}

static fmi3Status step_until_failure(fmi3Instance c)
{
    const unsigned vr_in = vr_u, vr_out[3] = {vr_x, vr_v, vr_a};
    double out[3], u = 1.0, t = 0.0, last;
    fmi3Boolean ev, term, early;
    int i;
    for (i = 0; i < 1000; i++, t += H) {
        fmi3Status st;
        EXPECT(F(fmi3SetFloat64)(c, &vr_in, 1, &u, 1), fmi3OK);
        st = F(fmi3DoStep)(c, t, H, fmi3True, &ev, &term, &early, &last);
        if (st != fmi3OK) return st;
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 3, out, 3), fmi3OK);
    }
    return fmi3OK;
}

static void run_faults(void)
{
    fmi3Instance c;
    fmi3Float64 states[2] = {0.0, 0.0}, derivs[2], net;
    fmi3Boolean ev, term, dsnu, nocs, vocs, netd;
    const unsigned vr_err = vr_error_at;
    double never = 1e300;
    int i;

    EXPECT(start(&c, 0, vr_fail_init, 0.0, 1), fmi3Error);
    F(fmi3FreeInstance)(c);

    EXPECT(start(&c, 0, vr_error_at, 0.02, 0), fmi3OK);
    EXPECT(step_until_failure(c), fmi3Error);
    EXPECT(F(fmi3Reset)(c), fmi3OK);
    EXPECT(F(fmi3SetFloat64)(c, &vr_err, 1, &never, 1), fmi3OK);
    EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
    EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
    EXPECT(step_until_failure(c), fmi3OK);
    EXPECT(F(fmi3Terminate)(c), fmi3OK);
    F(fmi3FreeInstance)(c);

    EXPECT(start(&c, 0, vr_error_at, 0.02, 0), fmi3OK);
    EXPECT(step_until_failure(c), fmi3Error);
    F(fmi3FreeInstance)(c);

    /* Discard: FMI 3 keeps the instance in step mode */
    EXPECT(start(&c, 0, vr_discard_at, 0.02, 0), fmi3OK);
    EXPECT(step_until_failure(c), fmi3Discard);
    EXPECT(F(fmi3Terminate)(c), fmi3OK);
    F(fmi3FreeInstance)(c);

    EXPECT(start(&c, 1, vr_error_at, 0.01, 0), fmi3OK);
    EXPECT(F(fmi3UpdateDiscreteStates)(c, &dsnu, &term, &nocs, &vocs, &netd, &net), fmi3OK);
    EXPECT(F(fmi3EnterContinuousTimeMode)(c), fmi3OK);
    for (i = 1; i <= 100; i++) {
        fmi3Status st;
        EXPECT(F(fmi3GetContinuousStateDerivatives)(c, derivs, 2), fmi3OK);
        states[0] += H * derivs[0];
        states[1] += H * derivs[1];
        EXPECT(F(fmi3SetTime)(c, i * H), fmi3OK);
        EXPECT(F(fmi3SetContinuousStates)(c, states, 2), fmi3OK);
        st = F(fmi3CompletedIntegratorStep)(c, fmi3True, &ev, &term);
        if (st != fmi3OK) {
            EXPECT(st, fmi3Error);
            break;
        }
    }
    if (i > 100) failures++;
    F(fmi3FreeInstance)(c);

    EXPECT(start(&c, 0, vr_fatal_init, 0.0, 1), fmi3Fatal);
    abandoned[n_abandoned++] = c;
    EXPECT(start(&c, 0, vr_fatal_at, 0.02, 0), fmi3OK);
    EXPECT(step_until_failure(c), fmi3Fatal);
    abandoned[n_abandoned++] = c;
}
#endif

int main(int argc, char **argv)
{
    open_library(argc, argv);
    run_faults();
    /* after Fatal the library stays loaded, as FMUPlant leaves it */
    fprintf(stderr, "%d instances abandoned after Fatal\n", n_abandoned);
    if (failures) fprintf(stderr, "%d unexpected results\n", failures);
    return failures ? 1 : 0;
}
