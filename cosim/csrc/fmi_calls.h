/*
 * The FMI 2.0 and 3.0 functions the compiled parts of cosim call through the
 * addresses FMPy loaded (cosim.plants.FMUPlant), each declared once with the
 * standard's prototype: instance pointers as void *, fmi2Boolean as int,
 * fmi3Boolean as bool, value references as uint32_t, statuses as int.
 */
#ifndef COSIM_FMI_CALLS_H
#define COSIM_FMI_CALLS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* a Co-Simulation step: fmi2SetReal / fmi3SetFloat64, the getters, doStep */
typedef int (*FmiSet2)(void *, const uint32_t[], size_t, const double[]);
typedef int (*FmiGet2)(void *, const uint32_t[], size_t, double[]);
typedef int (*FmiDoStep2)(void *, double, double, int);
typedef int (*FmiSet3)(void *, const uint32_t[], size_t, const double[], size_t);
typedef int (*FmiGet3)(void *, const uint32_t[], size_t, double[], size_t);
typedef int (*FmiDoStep3)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* Model Exchange: SetTime, SetContinuousStates, GetDerivatives / GetEventIndicators
 * (the same prototype in both versions), CompletedIntegratorStep */
typedef int (*FmiSetTime)(void *, double);
typedef int (*FmiSetStates)(void *, const double[], size_t);
typedef int (*FmiGetArray)(void *, double[], size_t);
typedef int (*FmiCompleted2)(void *, int, int *, int *);
typedef int (*FmiCompleted3)(void *, bool, bool *, bool *);

/* what a status below Discard is */
enum { FMI_OK = 0, FMI_WARNING = 1 };

#endif /* COSIM_FMI_CALLS_H */
