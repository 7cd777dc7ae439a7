/*
 * What both valgrind drivers share: the FMU's generated variable header and
 * the FMI function types of its version, the library handle and open_library
 * (dlopen'ed as an importer would, from the command line), EXPECT (count a
 * call that returned another status), F(name) (look a function up in the
 * library, exit 2 if it is missing) and a logger that prints to stderr.
 */
#ifndef VALGRIND_DRIVER_H
#define VALGRIND_DRIVER_H

#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "model_variables.h" /* FMI_VERSION, MODEL_TOKEN, vr_* of the FMU */

#if FMI_VERSION == 2
#include "fmi2FunctionTypes.h"
#else
#include "fmi3FunctionTypes.h"
#endif

static int failures = 0;
static void *lib;

#define EXPECT(call, want)                                                         \
    do {                                                                           \
        int got_ = (int)(call);                                                    \
        if (got_ != (want)) {                                                      \
            fprintf(stderr, "line %d: %s returned %d, expected %d\n", __LINE__,    \
                    #call, got_, (want));                                          \
            failures++;                                                            \
        }                                                                          \
    } while (0)

/* The library named by the only argument into lib; exits 2 on a wrong command
 * line or a library that does not load. */
static void open_library(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s LIBRARY\n", argv[0]);
        exit(2);
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        exit(2);
    }
}

static void *sym(const char *name)
{
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(2);
    }
    return p;
}
#define F(name) ((name##TYPE *)sym(#name))

#if FMI_VERSION == 2
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char buf[1024];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)status, category, buf);
}
#else
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}
#endif

#endif
