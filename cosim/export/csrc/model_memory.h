/*
 * The controller FMU's memory between steps (plant_fmu's discrete models keep
 * it in the instance, so FMU states hold it: no pointers in here). The sizes
 * come from the generated controller_size.h, the structs from the core's
 * layout (fptc_layout.h).
 */
#ifndef CONTROLLER_MEMORY_H
#define CONTROLLER_MEMORY_H

#include <stdint.h>

#include "controller_size.h"
#include "fptc.h"

typedef struct {
    int initialized;        /* the settings below are read from the parameters */
    int64_t k;              /* steps committed by doStep */
    FptcController ctrl;    /* the compiled-in controller with the parameters' values */
    FptcMemory state;       /* the controller's memory after the last committed step */
    FptcMemory pending;     /* ... after this step's tick */
    double plan[CTRL_PLAN_SIZE];     /* its plan after the last committed step */
    double plan_pending[CTRL_PLAN_SIZE];
    double work[CTRL_WORK_SIZE];
    double hist[CTRL_HISTORY];
    double window[CTRL_G];  /* the nominal of this step's horizon */
    double v_prev;          /* the velocity input of the last committed step */
    int has_v_prev;
    /* this step's tick, for the inputs it was computed from */
    int tick_valid;
    int tick_code;          /* 0, or why the outputs could not be computed (message) */
    int64_t tick_k;
    double tick_x, tick_v, tick_ref;
    FptcTick tick;
    char message[256];
} ModelMemory;

#endif /* CONTROLLER_MEMORY_H */
