/*
 * The contract between a model and the FMI glue (the other files of this
 * folder; glue.h lists them).
 *
 * A model is a plain C file that fills in the functions declared here. It
 * sees only its own variables (the ModelVariables struct generated from its
 * variable table into model_variables.h) and plain C types: no fmi2/fmi3
 * symbol appears in model code, so the same equations serve FMI 2.0 and 3.0,
 * Co-Simulation and Model Exchange. Names beginning with glue_ belong to the
 * glue, which shares them between its files.
 */
#ifndef FPT_MODEL_H
#define FPT_MODEL_H

#include "model_variables.h"

typedef enum {
    MODEL_OK = 0,
    MODEL_DISCARD,  /* the step cannot be taken; the instance stays valid */
    MODEL_ERROR,    /* the model failed; the instance must be reset */
    MODEL_FATAL     /* the model is corrupted: the importer may call nothing more */
} ModelStatus;

/* Set the continuous states from their start parameters. Called while the
 * instance is in initialization mode and once more when it leaves it. */
void model_initialize(ModelVariables *mv);

/* Compute the state derivatives and every dependent output from the current
 * states, inputs and parameters. Must not change states, inputs or
 * parameters. Called by the glue before any value is read and inside every
 * integration stage, so it has to be cheap and free of side effects. */
void model_evaluate(ModelVariables *mv);

/* The checks, each written only by a model whose table lists it in
 * [model] checks; the glue accepts whatever a model does not check. */
#if MODEL_CHECKS_INITIALIZATION
/* Called when the instance leaves initialization mode, after
 * model_initialize. Return MODEL_ERROR or MODEL_FATAL (and point *message at a
 * static string) to refuse the initial point. */
ModelStatus model_check_initialization(const ModelVariables *mv, const char **message);
#endif

#if MODEL_CHECKS_STEP
/* Called at the start of every co-simulation step (and after every completed
 * integrator step in Model Exchange), with the FMU's time. Return
 * MODEL_DISCARD, MODEL_ERROR or MODEL_FATAL (with *message) to refuse the
 * step. */
ModelStatus model_check_step(const ModelVariables *mv, double time, const char **message);
#endif

#if MODEL_HAS_EVENTS
/* Models with events ([model] events = true in variables.toml) offer Model
 * Exchange only. Their event indicators are variables of the table
 * (event_indicator = true) that model_evaluate computes like any output; the
 * importer locates their zero crossings. */

/* What one event update decided (see model_event_update). */
typedef struct {
    int discrete_states_need_update; /* call model_event_update again at this time */
    int terminate;                   /* the simulation should stop */
    int values_changed;              /* a continuous state was changed (reinitialised) */
    int next_event_time_defined;     /* next_event_time holds the next time event */
    double next_event_time;
} ModelEventInfo;

/* Called in event mode (after initialisation, at a time event, a state event
 * or a step event) with the FMU's time: update the discrete variables and
 * reinitialise states, and say in *info what happened (the glue zeroes it
 * before the call). Return a status other than MODEL_OK (with *message) to
 * refuse the event. */
ModelStatus model_event_update(ModelVariables *mv, double time, ModelEventInfo *info,
                               const char **message);

/* Called after every completed integrator step, with the FMU's time: return
 * nonzero to ask for an event at this time (a step event). */
int model_step_event(ModelVariables *mv, double time);
#endif

#if MODEL_DISCRETE
/* Discrete-time units ([model] kind = "discrete" in variables.toml) have no
 * continuous states and offer Co-Simulation only. What they remember between
 * steps is ModelMemory (declared by the model in model_memory.h, plain data:
 * no pointers), the member `memory` of ModelVariables, so FMU states and their
 * serialisation hold it. model_evaluate computes the outputs from the current
 * inputs and the memory (direct feedthrough) and must leave the memory as it
 * is; model_initialize may set it up. */

/* Called by doStep after model_check_step, with the FMU's time and the step
 * size: commit the step (update the memory). Return MODEL_DISCARD, MODEL_ERROR
 * or MODEL_FATAL (with *message) to refuse it; the variables are then restored. */
ModelStatus model_do_step(ModelVariables *mv, double time, double h, const char **message);

/* Called after model_evaluate whenever values are read: MODEL_OK, or
 * MODEL_ERROR / MODEL_FATAL (with *message) when the outputs could not be
 * computed; the read then fails with that message and the instance enters
 * the error state. */
ModelStatus model_output_status(const ModelVariables *mv, const char **message);
#endif

#endif /* FPT_MODEL_H */
