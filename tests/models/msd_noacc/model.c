/* Test model: mass-spring-damper, m*der(ydot) + c*ydot + k*y = force_in. */
#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->y = mv->y0;
    mv->ydot = mv->ydot0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->der_y = mv->ydot;
    mv->der_ydot = (mv->force_in - mv->c * mv->ydot - mv->k * mv->y) / mv->m;
}
