/*
 * Test model: first-order position drive, tau_e*der(q) + q = K*V_in.
 * Input V_in (V); state q (m); output q_dot (m/s). Relative degree 1.
 */
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->q = mv->q0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->q_dot = (mv->K * mv->V_in - mv->q) / mv->tau_e;
    mv->der_q = mv->q_dot;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->q)) {
        *message = "firstorder: the state q is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
