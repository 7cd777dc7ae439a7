/* The accumulator's memory between steps. */
#ifndef ACCUMULATOR_MEMORY_H
#define ACCUMULATOR_MEMORY_H

typedef struct {
    double sum;
    int steps;
    char message[64];
} ModelMemory;

#endif
