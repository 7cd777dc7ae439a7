/*
 * Test model: rotating inertia with viscous friction, Dymola-style names,
 * inertia.J*der(inertia.w) + damper.d*inertia.w = torque.tau.
 * Input torque.tau (N.m); states inertia.phi (rad), inertia.w (rad/s);
 * output inertia.a (rad/s2).
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->inertia_phi = mv->phi_start;
    mv->inertia_w = mv->w_start;
}

void model_evaluate(ModelVariables *mv)
{
    mv->inertia_a = (mv->torque_tau - mv->damper_d * mv->inertia_w) / mv->inertia_J;
    mv->der_inertia_phi = mv->inertia_w;
    mv->der_inertia_w = mv->inertia_a;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->inertia_phi) || !isfinite(mv->inertia_w)) {
        *message = "rotor: the state (inertia.phi, inertia.w) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
