/*
 * The van der Pol oscillator of eq. (9), driven by a force u:
 *
 *     m xdd = -k x - b (x^2 - d) xd - c x^3 + e u
 *
 * This is the only place where the equations of motion live. The glue
 * integrates them (fixed-step RK4 in Co-Simulation, the importer's solver in
 * Model Exchange); this file knows nothing about FMI.
 */
#include "model.h"

static double acceleration(const ModelVariables *mv, double x, double v, double u)
{
    return (-mv->k * x - mv->b * (x * x - mv->d) * v - mv->c * x * x * x + mv->e * u) / mv->m;
}

void model_initialize(ModelVariables *mv)
{
    mv->x = mv->x0;
    mv->v = mv->v0;
}

void model_evaluate(ModelVariables *mv)
{
    mv->a = acceleration(mv, mv->x, mv->v, mv->u);
    mv->der_x = mv->v;
    mv->der_v = mv->a;
}
