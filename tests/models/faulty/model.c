/*
 * Test model: the van der Pol equations of eq. (9) (the same formula as
 * plant_fmu/models/vanderpol/model.c) with faults injected on demand.
 */
#include <signal.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->x = mv->x0;
    mv->v = mv->v0;
}

void model_evaluate(ModelVariables *mv)
{
    const double x = mv->x, v = mv->v;
    mv->a = (-mv->k * x - mv->b * (x * x - mv->d) * v - mv->c * x * x * x + mv->e * mv->u) / mv->m;
    mv->der_x = mv->v;
    mv->der_v = mv->a;
}

ModelStatus model_check_initialization(const ModelVariables *mv, const char **message)
{
    if (mv->fatal_init) {
        *message = "injected fault: fatal_init is set";
        return MODEL_FATAL;
    }
    if (mv->fail_init) {
        *message = "injected fault: fail_init is set";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    if (time >= mv->crash_at)
        raise(SIGSEGV); /* an FMU that crashes its process */
    if (time >= mv->fatal_at) {
        *message = "injected fault: time >= fatal_at";
        return MODEL_FATAL;
    }
    if (time >= mv->error_at) {
        *message = "injected fault: time >= error_at";
        return MODEL_ERROR;
    }
    if (time >= mv->discard_at) {
        *message = "injected fault: time >= discard_at";
        return MODEL_DISCARD;
    }
    return MODEL_OK;
}
