/*
 * Test model: damped pendulum without an acceleration output,
 * J*der(w) + b*w + m*g*l*sin(phi) = tau.
 * Input tau (N.m); states and outputs phi (rad), w (rad/s).
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->phi = mv->phi0;
    mv->w = mv->w0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->der_phi = mv->w;
    mv->der_w = (mv->tau - mv->b * mv->w - mv->m * mv->g * mv->l * sin(mv->phi)) / mv->J;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->phi) || !isfinite(mv->w)) {
        *message = "swing: the state (phi, w) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
