/*
 * Test model: linear mass-spring-damper, m*s_ddot + c*s_dot + k*s = F_act.
 * Input F_act (N); states s (m), s_dot (m/s); output s_ddot (m/s2).
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->s = mv->s0;
    mv->s_dot = mv->s_dot0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->s_ddot = (mv->F_act - mv->c * mv->s_dot - mv->k * mv->s) / mv->m;
    mv->der_s = mv->s_dot;
    mv->der_s_dot = mv->s_ddot;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->s) || !isfinite(mv->s_dot)) {
        *message = "msd: the state (s, s_dot) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
