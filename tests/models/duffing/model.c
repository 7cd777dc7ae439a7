/* Test model: Duffing oscillator, m*acc + c*vel + k*pos + k3*pos^3 = F. */
#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->pos = mv->pos0;
    mv->vel = mv->vel0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->acc = (mv->F - mv->c * mv->vel - mv->k * mv->pos - mv->k3 * mv->pos * mv->pos * mv->pos) / mv->m;
    mv->der_pos = mv->vel;
    mv->der_vel = mv->acc;
}
