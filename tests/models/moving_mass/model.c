/*
 * Test model: mass-spring-damper starting off its equilibrium and moving,
 * OpenModelica-style names, mass.m*der(mass.v) + damper.d*mass.v + spring.c*mass.s = F.
 * Input F (N); states and outputs mass.s (m), mass.v (m/s).
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->mass_s = mv->s_start;
    mv->mass_v = mv->v_start;
}

void model_evaluate(ModelVariables *mv)
{
    mv->der_mass_s = mv->mass_v;
    mv->der_mass_v = (mv->F - mv->damper_d * mv->mass_v - mv->spring_c * mv->mass_s) / mv->mass_m;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->mass_s) || !isfinite(mv->mass_v)) {
        *message = "moving_mass: the state (mass.s, mass.v) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
