/*
 * The controller FMU's memory between steps (plant_fmu's discrete models keep
 * it in the instance, so FMU states hold it). CTRL_G, the horizon's grid
 * points, comes from the generated controller_size.h.
 */
#ifndef CONTROLLER_MEMORY_H
#define CONTROLLER_MEMORY_H

#include <stdint.h>

#include "controller_size.h"
#include "fpt_controller.h"

typedef struct {
    int initialized;        /* the settings below are read from the parameters */
    int64_t k;              /* steps committed by doStep */
    int64_t ip[FPTC_IP_SIZE];
    double fp[FPTC_FP_SIZE];
    double cfg[FPTC_CFG_SIZE];
    double opt[FPTC_OPT_SIZE];
    double state[FPTC_STATE_SIZE(CTRL_G)];   /* after the last committed step */
    double pending[FPTC_STATE_SIZE(CTRL_G)]; /* after this step's tick */
    double work[FPTC_WORK_SIZE(CTRL_G)];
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
