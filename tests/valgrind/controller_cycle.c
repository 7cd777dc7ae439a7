/*
 * One life cycle of the exported controller FMU (fpt-cosim export-controller),
 * for valgrind memcheck: Co-Simulation instantiate / set parameters /
 * initialise / 100 closed-loop steps against a van der Pol plant integrated
 * here (Euler, the paper's "exact" set) with re-plans every 8 steps / get,
 * set and serialise the FMU state / a step of another size (refused) / reset
 * / a controller whose first horizon diverges (its read refused) / reset /
 * terminate / free; a Model Exchange instantiation is refused.
 *
 * usage: controller_cycle LIBRARY   (exit 0 when every call returned as expected)
 */
#include <math.h>
#include <string.h>

#include "driver.h"

static double plant_a(double x, double v, double u)
{
    return (-100.0 * x - 1.2 * (x * x - 1.0) * v - 0.5 * x * x * x + 2.0 * u) / 1.0;
}

int main(int argc, char **argv)
{
    const unsigned vr_xv[2] = {vr_x, vr_v}, vr_out[2] = {vr_u, vr_x_opt}, vr_acc = vr_a;
    const unsigned vr_aopt = vr_a_opt;
    double x = 0.0, v = 0.0, a, xv[2], out[2], t = 0.0, value;
    const double h = 1e-3;
    int i;
    size_t size = 0;
    unsigned char *bytes;

    open_library(argc, argv);
#if FMI_VERSION == 2
    {
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        fmi2Component c = F(fmi2Instantiate)("ctrl", fmi2CoSimulation, MODEL_TOKEN, "", &cb,
                                             fmi2False, fmi2False);
        fmi2FMUstate s1 = NULL, s2 = NULL;
        if (!c) return 3;
        if (F(fmi2Instantiate)("ctrl-me", fmi2ModelExchange, MODEL_TOKEN, "", &cb, fmi2False,
                               fmi2False) != NULL) failures++;
        EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
        for (i = 0; i < 100; i++) {
            xv[0] = x;
            xv[1] = v;
            EXPECT(F(fmi2SetReal)(c, vr_xv, 2, xv), fmi2OK);
            EXPECT(F(fmi2GetReal)(c, vr_out, 2, out), fmi2OK);
            a = plant_a(x, v, out[0]);
            EXPECT(F(fmi2SetReal)(c, &vr_acc, 1, &a), fmi2OK);
            EXPECT(F(fmi2DoStep)(c, t, h, fmi2True), fmi2OK);
            x += h * v;
            v += h * a;
            t += h;
        }
        EXPECT(F(fmi2GetFMUstate)(c, &s1), fmi2OK);
        EXPECT(F(fmi2SerializedFMUstateSize)(c, s1, &size), fmi2OK);
        bytes = (unsigned char *)malloc(size);
        EXPECT(F(fmi2SerializeFMUstate)(c, s1, (fmi2Byte *)bytes, size), fmi2OK);
        EXPECT(F(fmi2DeSerializeFMUstate)(c, (fmi2Byte *)bytes, size, &s2), fmi2OK);
        EXPECT(F(fmi2SetFMUstate)(c, s2), fmi2OK);
        EXPECT(F(fmi2GetReal)(c, vr_out, 2, out), fmi2OK);
        free(bytes);
        EXPECT(F(fmi2FreeFMUstate)(c, &s1), fmi2OK);
        EXPECT(F(fmi2FreeFMUstate)(c, &s2), fmi2OK);
        EXPECT(F(fmi2DoStep)(c, t, 2.0 * h, fmi2True), fmi2Error);
        EXPECT(F(fmi2Reset)(c), fmi2OK);
        value = -50.0;                       /* A_opt that makes the first horizon diverge */
        EXPECT(F(fmi2SetReal)(c, &vr_aopt, 1, &value), fmi2OK);
        EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2GetReal)(c, vr_out, 2, out), fmi2Error);
        EXPECT(F(fmi2Reset)(c), fmi2OK);
        EXPECT(F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        EXPECT(F(fmi2EnterInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2ExitInitializationMode)(c), fmi2OK);
        EXPECT(F(fmi2GetReal)(c, vr_out, 2, out), fmi2OK);
        EXPECT(F(fmi2Terminate)(c), fmi2OK);
        F(fmi2FreeInstance)(c);
    }
#else
    {
        fmi3Instance c = F(fmi3InstantiateCoSimulation)("ctrl", MODEL_TOKEN, "", fmi3False,
                                                        fmi3False, fmi3False, fmi3False, NULL, 0,
                                                        NULL, logger, NULL);
        fmi3FMUState s1 = NULL, s2 = NULL;
        fmi3Boolean event, terminate, early;
        fmi3Float64 last;
        if (!c) return 3;
        if (F(fmi3InstantiateModelExchange)("ctrl-me", MODEL_TOKEN, "", fmi3False, fmi3False,
                                            NULL, logger) != NULL) failures++;
        EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
        EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
        for (i = 0; i < 100; i++) {
            xv[0] = x;
            xv[1] = v;
            EXPECT(F(fmi3SetFloat64)(c, vr_xv, 2, xv, 2), fmi3OK);
            EXPECT(F(fmi3GetFloat64)(c, vr_out, 2, out, 2), fmi3OK);
            a = plant_a(x, v, out[0]);
            EXPECT(F(fmi3SetFloat64)(c, &vr_acc, 1, &a, 1), fmi3OK);
            EXPECT(F(fmi3DoStep)(c, t, h, fmi3True, &event, &terminate, &early, &last), fmi3OK);
            x += h * v;
            v += h * a;
            t += h;
        }
        EXPECT(F(fmi3GetFMUState)(c, &s1), fmi3OK);
        EXPECT(F(fmi3SerializedFMUStateSize)(c, s1, &size), fmi3OK);
        bytes = (unsigned char *)malloc(size);
        EXPECT(F(fmi3SerializeFMUState)(c, s1, bytes, size), fmi3OK);
        EXPECT(F(fmi3DeserializeFMUState)(c, bytes, size, &s2), fmi3OK);
        EXPECT(F(fmi3SetFMUState)(c, s2), fmi3OK);
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 2, out, 2), fmi3OK);
        free(bytes);
        EXPECT(F(fmi3FreeFMUState)(c, &s1), fmi3OK);
        EXPECT(F(fmi3FreeFMUState)(c, &s2), fmi3OK);
        EXPECT(F(fmi3DoStep)(c, t, 2.0 * h, fmi3True, &event, &terminate, &early, &last),
               fmi3Error);
        EXPECT(F(fmi3Reset)(c), fmi3OK);
        value = -50.0;                       /* A_opt that makes the first horizon diverge */
        EXPECT(F(fmi3SetFloat64)(c, &vr_aopt, 1, &value, 1), fmi3OK);
        EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
        EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 2, out, 2), fmi3Error);
        EXPECT(F(fmi3Reset)(c), fmi3OK);
        EXPECT(F(fmi3EnterInitializationMode)(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), fmi3OK);
        EXPECT(F(fmi3ExitInitializationMode)(c), fmi3OK);
        EXPECT(F(fmi3GetFloat64)(c, vr_out, 2, out, 2), fmi3OK);
        EXPECT(F(fmi3Terminate)(c), fmi3OK);
        F(fmi3FreeInstance)(c);
    }
#endif
    dlclose(lib);
    fprintf(stderr, "%d failures\n", failures);
    return failures ? 1 : 0;
}
