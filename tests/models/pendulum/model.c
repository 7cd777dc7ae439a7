/*
 * Test model: damped pendulum driven by a pivot torque,
 * J*alpha + b*omega + m*g*l*sin(phi) = tau.
 * Input tau (N.m); states phi (rad), omega (rad/s); output alpha (rad/s2).
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->phi = mv->phi0;
    mv->omega = mv->omega0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->alpha = (mv->tau - mv->b * mv->omega - mv->m * mv->g * mv->l * sin(mv->phi)) / mv->J;
    mv->der_phi = mv->omega;
    mv->der_omega = mv->alpha;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->phi) || !isfinite(mv->omega)) {
        *message = "pendulum: the state (phi, omega) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
