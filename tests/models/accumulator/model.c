/*
 * Test model: a discrete-time accumulator (see variables.toml).
 */
#include <math.h>
#include <stdio.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->memory.sum = 0.0;
    mv->memory.steps = 0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->y = mv->memory.sum + mv->gain * mv->w;
    mv->steps = mv->memory.steps;
}

ModelStatus model_do_step(ModelVariables *mv, double time, double h, const char **message)
{
    (void)time;
    (void)message;
    mv->memory.sum += mv->w * h;
    mv->memory.steps += 1;
    return MODEL_OK;
}

ModelStatus model_output_status(const ModelVariables *mv, const char **message)
{
    if (fabs(mv->y) > mv->limit) {
        *message = "accumulator: |y| is beyond limit";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}
