/*
 * One full life cycle of a plant FMU binary, for valgrind memcheck:
 * Co-Simulation instantiate / initialise / step / get+set+serialise state /
 * a handful of rejected calls / reset / terminate / free, then a short Model
 * Exchange cycle. The library is dlopen'ed like an importer would.
 *
 * Value references and the instantiation token come from the FMU's own
 * generated sources/model_variables.h, so the driver cannot drift from the
 * variable table either.
 *
 * usage: fmu_cycle LIBRARY   (exit 0 when every call returned as expected)
 * build: cc -I<FMU>/sources -I<FMI headers> fmu_cycle.c -o fmu_cycle -ldl
 */
#include <math.h>
#include <string.h>

#include "driver.h"

int main(int argc, char **argv)
{
    const unsigned vr_in = vr_u, vr_start = vr_x0, vr_out[3] = {vr_x, vr_v, vr_a}, bad_vr = 999;
    double out[3], value, t = 0.0, before[3], after[3];
    const double h = 1e-3, nan_value = NAN;
    int i;
    size_t size = 0;
    unsigned char *bytes;

    open_library(argc, argv);

#if FMI_VERSION == 2
    {
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        fmi2Component c = F(fmi2Instantiate)("cycle", fmi2CoSimulation, MODEL_TOKEN, "", &cb, fmi2False, fmi2False);
        fmi2FMUstate s1 = NULL, s2 = NULL;
        fmi2Real derivs[2], states[2] = {0.1, 0.2};
        fmi2Boolean enter_event, terminate;
        fmi2EventInfo info;
        if (!c) return 3;
        EXPECT(F(fmi2SetDebugLogging)(c, fmi2True, 0, NULL), fmi2OK);
        EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        value = 0.1;
        EXPECT(F(fmi2SetReal)(c, &vr_start, 1, &value), fmi2OK);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
        for (i = 0; i < 100; i++) {
            value = 300.0;
            EXPECT(F(fmi2SetReal)(c, &vr_in, 1, &value), fmi2OK);
            EXPECT(F(fmi2DoStep)(c, t, h, fmi2True), fmi2OK);
            t += h;
            EXPECT(F(fmi2GetReal)(c, vr_out, 3, out), fmi2OK);
        }
        EXPECT(F(fmi2GetFMUstate)(c, &s1), fmi2OK);
        EXPECT(F(fmi2GetFMUstate)(c, &s1), fmi2OK); /* reuse of an existing state */
        EXPECT(F(fmi2DoStep)(c, t, h, fmi2True), fmi2OK);
        EXPECT(F(fmi2GetReal)(c, vr_out, 3, before), fmi2OK);
        EXPECT(F(fmi2SetFMUstate)(c, s1), fmi2OK);
        EXPECT(F(fmi2SerializedFMUstateSize)(c, s1, &size), fmi2OK);
        bytes = (unsigned char *)malloc(size);
        EXPECT(F(fmi2SerializeFMUstate)(c, s1, (fmi2Byte *)bytes, size), fmi2OK);
        EXPECT(F(fmi2DeSerializeFMUstate)(c, (const fmi2Byte *)bytes, size, &s2), fmi2OK);
        EXPECT(F(fmi2SetFMUstate)(c, s2), fmi2OK);
        EXPECT(F(fmi2DoStep)(c, t, h, fmi2True), fmi2OK);
        EXPECT(F(fmi2GetReal)(c, vr_out, 3, after), fmi2OK);
        if (memcmp(before, after, sizeof before) != 0) failures++;
        free(bytes);
        EXPECT(F(fmi2FreeFMUstate)(c, &s1), fmi2OK);
        EXPECT(F(fmi2FreeFMUstate)(c, &s2), fmi2OK);
        /* rejected calls */
        EXPECT(F(fmi2GetReal)(c, NULL, 1, out), fmi2Error);
        EXPECT(F(fmi2GetReal)(c, &bad_vr, 1, out), fmi2Error);
        EXPECT(F(fmi2SetReal)(c, &vr_in, 1, &nan_value), fmi2Error);
        EXPECT(F(fmi2DoStep)(c, t + h, -h, fmi2True), fmi2Error);
        EXPECT(F(fmi2DoStep)(c, t + 1.0, h, fmi2True), fmi2Error);
        EXPECT(F(fmi2SetFMUstate)(c, NULL), fmi2Error);
        EXPECT(F(fmi2DeSerializeFMUstate)(c, (const fmi2Byte *)"xx", 2, &s1), fmi2Error);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2Error);
        EXPECT(F(fmi2Reset)(c), fmi2OK);
        EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2DoStep)(c, 0.0, h, fmi2True), fmi2OK);
        EXPECT(F(fmi2Terminate)(c), fmi2OK);
        F(fmi2FreeInstance)(c);
        F(fmi2FreeInstance)(NULL);

        /* Model Exchange */
        c = F(fmi2Instantiate)("cycle-me", fmi2ModelExchange, MODEL_TOKEN, "", &cb, fmi2False, fmi2False);
        if (!c) return 3;
        EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2NewDiscreteStates)(c, &info), fmi2OK);
        EXPECT(F(fmi2EnterContinuousTimeMode)(c), fmi2OK);
        EXPECT(F(fmi2SetTime)(c, 0.5), fmi2OK);
        EXPECT(F(fmi2SetContinuousStates)(c, states, 2), fmi2OK);
        EXPECT(F(fmi2GetDerivatives)(c, derivs, 2), fmi2OK);
        EXPECT(F(fmi2GetDerivatives)(c, derivs, 3), fmi2Error);
        EXPECT(F(fmi2CompletedIntegratorStep)(c, fmi2True, &enter_event, &terminate), fmi2OK);
        EXPECT(F(fmi2Terminate)(c), fmi2OK);
        F(fmi2FreeInstance)(c);
        /* a wrong GUID is refused with a message, and nothing leaks */
        if (F(fmi2Instantiate)("bad", fmi2CoSimulation, "{wrong}", "", &cb, fmi2False, fmi2False)) failures++;
    }
#else
    {
        fmi3Instance c = F(fmi3InstantiateCoSimulation)("cycle", MODEL_TOKEN, "", fmi3False, fmi3False, fmi3False,
                                                        fmi3False, NULL, 0, NULL, logger, NULL);
        fmi3FMUState s1 = NULL, s2 = NULL;
        fmi3Boolean ev, term, early, dsnu, nocs, vocs, netd;
        fmi3Float64 last, derivs[2], states[2] = {0.1, 0.2}, net;
        if (!c) return 3;
        EXPECT(F(fmi3SetDebugLogging)(c, fmi3True, 0, NULL), fmi3OK);
        value = 0.1;
        EXPECT(F(fmi3SetFloat64)(c, &vr_start, 1, &value, 1), fmi3OK);
        EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
        EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
        for (i = 0; i < 100; i++) {
            value = 300.0;
            EXPECT(F(fmi3SetFloat64)(c, &vr_in, 1, &value, 1), fmi3OK);
            EXPECT(F(fmi3DoStep)(c, t, h, fmi3True, &ev, &term, &early, &last), fmi3OK);
            t += h;
            EXPECT(F(fmi3GetFloat64)(c, vr_out, 3, out, 3), fmi3OK);
        }
        EXPECT(F(fmi3GetFMUState)(c, &s1), fmi3OK);
        EXPECT(F(fmi3GetFMUState)(c, &s1), fmi3OK);
        EXPECT(F(fmi3DoStep)(c, t, h, fmi3True, &ev, &term, &early, &last), fmi3OK);
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 3, before, 3), fmi3OK);
        EXPECT(F(fmi3SetFMUState)(c, s1), fmi3OK);
        EXPECT(F(fmi3SerializedFMUStateSize)(c, s1, &size), fmi3OK);
        bytes = (unsigned char *)malloc(size);
        EXPECT(F(fmi3SerializeFMUState)(c, s1, bytes, size), fmi3OK);
        EXPECT(F(fmi3DeserializeFMUState)(c, bytes, size, &s2), fmi3OK);
        EXPECT(F(fmi3SetFMUState)(c, s2), fmi3OK);
        EXPECT(F(fmi3DoStep)(c, t, h, fmi3True, &ev, &term, &early, &last), fmi3OK);
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 3, after, 3), fmi3OK);
        if (memcmp(before, after, sizeof before) != 0) failures++;
        free(bytes);
        EXPECT(F(fmi3FreeFMUState)(c, &s1), fmi3OK);
        EXPECT(F(fmi3FreeFMUState)(c, &s2), fmi3OK);
        EXPECT(F(fmi3GetFloat64)(c, NULL, 1, out, 1), fmi3Error);
        EXPECT(F(fmi3GetFloat64)(c, &bad_vr, 1, out, 1), fmi3Error);
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 3, out, 2), fmi3Error);
        EXPECT(F(fmi3SetFloat64)(c, &vr_in, 1, &nan_value, 1), fmi3Error);
        EXPECT(F(fmi3DoStep)(c, t + h, 0.0, fmi3True, &ev, &term, &early, &last), fmi3Error);
        EXPECT(F(fmi3DoStep)(c, t + h, h, fmi3True, NULL, NULL, NULL, NULL), fmi3Error);
        EXPECT(F(fmi3SetFMUState)(c, NULL), fmi3Error);
        EXPECT(F(fmi3DeserializeFMUState)(c, (const fmi3Byte *)"xx", 2, &s1), fmi3Error);
        EXPECT(F(fmi3Reset)(c), fmi3OK);
        EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
        EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
        EXPECT(F(fmi3DoStep)(c, 0.0, h, fmi3True, &ev, &term, &early, &last), fmi3OK);
        EXPECT(F(fmi3Terminate)(c), fmi3OK);
        F(fmi3FreeInstance)(c);
        F(fmi3FreeInstance)(NULL);

        c = F(fmi3InstantiateModelExchange)("cycle-me", MODEL_TOKEN, "", fmi3False, fmi3False, NULL, logger);
        if (!c) return 3;
        EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
        EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
        EXPECT(F(fmi3UpdateDiscreteStates)(c, &dsnu, &term, &nocs, &vocs, &netd, &net), fmi3OK);
        EXPECT(F(fmi3EnterContinuousTimeMode)(c), fmi3OK);
        EXPECT(F(fmi3SetTime)(c, 0.5), fmi3OK);
        EXPECT(F(fmi3SetContinuousStates)(c, states, 2), fmi3OK);
        EXPECT(F(fmi3GetContinuousStateDerivatives)(c, derivs, 2), fmi3OK);
        EXPECT(F(fmi3GetContinuousStateDerivatives)(c, derivs, 3), fmi3Error);
        EXPECT(F(fmi3CompletedIntegratorStep)(c, fmi3True, &ev, &term), fmi3OK);
        EXPECT(F(fmi3Terminate)(c), fmi3OK);
        F(fmi3FreeInstance)(c);
        if (F(fmi3InstantiateCoSimulation)("bad", "{wrong}", "", fmi3False, fmi3False, fmi3False, fmi3False,
                                           NULL, 0, NULL, logger, NULL)) failures++;
    }
#endif
    dlclose(lib);
    if (failures) fprintf(stderr, "%d unexpected results\n", failures);
    return failures ? 1 : 0;
}
