/*
 * Test model: PD position controller with no state, u = kp*(x_ref - x) - kd*v.
 * Inputs x (m), v (m/s), a (m/s2, not used); output u (N).
 */
#include "model.h"

void model_initialize(ModelVariables *mv)
{
    (void)mv;
}

void model_evaluate(ModelVariables *mv)
{
    mv->u = mv->kp * (mv->x_ref - mv->x) - mv->kd * mv->v;
}
