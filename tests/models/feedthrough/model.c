/*
 * Test model: mass-spring-damper with a feedthrough position output,
 * m*z_ddot + c*z_dot + k*z = F_in, y = z + D*F_in.
 * Input F_in (N); states z (m), z_dot (m/s); outputs y (m), z_ddot (m/s2).
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->z = mv->z0;
    mv->z_dot = mv->z_dot0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->z_ddot = (mv->F_in - mv->c * mv->z_dot - mv->k * mv->z) / mv->m;
    mv->y = mv->z + mv->D * mv->F_in;
    mv->der_z = mv->z_dot;
    mv->der_z_dot = mv->z_ddot;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->z) || !isfinite(mv->z_dot)) {
        *message = "feedthrough: the state (z, z_dot) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
