/*
 * Test model: a bouncing ball with a state event (floor contact), a time
 * event (release) and a step event (apex). Model Exchange only.
 */
#include <float.h>
#include <math.h>

#include "model.h"

void model_initialize(ModelVariables *mv)
{
    mv->h = mv->h0;
    mv->v = mv->v0;
    mv->held = mv->release > 0.0;
    mv->resting = 0;
    mv->rising = mv->v0 > 0.0;
    mv->bounces = 0;
    mv->apexes = 0;
}

static int frozen(const ModelVariables *mv)
{
    return mv->held || mv->resting;
}

void model_evaluate(ModelVariables *mv)
{
    double lift = mv->F / mv->m - mv->g;
    mv->a = frozen(mv) ? 0.0 : lift;
    mv->der_h = frozen(mv) ? 0.0 : mv->v;
    mv->der_v = mv->a;
    mv->z_floor = mv->resting ? lift : mv->h;
}

ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message)
{
    (void)time;
    if (!isfinite(mv->h) || !isfinite(mv->v)) {
        *message = "bouncing_ball: the state (h, v) is not finite";
        return MODEL_ERROR;
    }
    return MODEL_OK;
}

ModelStatus model_event_update(ModelVariables *mv, double time, ModelEventInfo *info,
                               const char **message)
{
    (void)message;
    if (mv->held && time >= mv->release) mv->held = 0;
    if (!frozen(mv) && mv->h <= 0.0 && mv->v < 0.0) {
        mv->bounces += 1;
        mv->h = DBL_MIN; /* just above the floor: z > 0 again, the bounce is over */
        mv->v = -mv->e * mv->v;
        mv->rising = 1;
        if (mv->v < mv->v_min) {
            mv->v = 0.0;
            mv->resting = 1;
            mv->rising = 0;
        }
        info->values_changed = 1;
    }
    if (mv->resting && mv->F / mv->m - mv->g > 0.0) {
        mv->resting = 0;
        mv->rising = 1;
        mv->h = DBL_MIN;
        info->values_changed = 1;
    }
    if (mv->rising && !frozen(mv) && mv->v <= 0.0) {
        mv->apexes += 1;
        mv->rising = 0;
    }
    if (mv->held) {
        info->next_event_time_defined = 1;
        info->next_event_time = mv->release;
    }
    return MODEL_OK;
}

int model_step_event(ModelVariables *mv, double time)
{
    (void)time;
    return mv->rising && !frozen(mv) && mv->v <= 0.0;
}
