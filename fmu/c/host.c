/*
 * A tiny FMI 2.0 co-simulation host for the planner FMU, for timing doStep without Python.
 *
 * usage: host <unzipped-fmu-dir> <modelIdentifier> <guid> <v0> <budget0> <drop_at_s> <drop_fraction>
 *
 * Runs the model budget meter loop (budget -= energy_tick, one drop of the remainder at s >=
 * drop_at_s) until the planner finishes or fails, timing every fmi2DoStep with
 * CLOCK_MONOTONIC, and prints one JSON line: ticks, doStep median / p90 [ns], final v and budget.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat,
                   fmi2String fmt, ...) {
    va_list ap;
    (void)env;
    (void)name;
    fprintf(stderr, "[%d %s] ", (int)status, cat);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static int cmp_i64(const void *a, const void *b) {
    const long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

static long long now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 2; }

int main(int argc, char **argv) {
    char so[4096], res[4200];
    void *lib;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2ValueReference vr_v0, vr_budget = 30, vr_s = 40, vr_v = 43, vr_e = 47, vr_status = 50, vr_dt = 20;
    double v0, budget, drop_at, drop_frac, dt, t = 0.0;
    long long *samples;
    size_t n = 0, cap = 1 << 20;
    int dropped = 0, status = 0;
    if (argc != 8) { fprintf(stderr, "usage: host dir model guid v0 budget0 drop_at_s drop_fraction\n"); return 2; }
    v0 = atof(argv[4]);
    budget = atof(argv[5]);
    drop_at = atof(argv[6]);
    drop_frac = atof(argv[7]);
    snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(res, sizeof res, "file://%s/resources", argv[1]);
    lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    {
        LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
        LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
        LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
        LOAD(fmi2SetRealTYPE, fmi2SetReal)
        LOAD(fmi2GetRealTYPE, fmi2GetReal)
        LOAD(fmi2GetIntegerTYPE, fmi2GetInteger)
        LOAD(fmi2DoStepTYPE, fmi2DoStep)
        LOAD(fmi2TerminateTYPE, fmi2Terminate)
        LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
        samples = (long long *)malloc(cap * sizeof *samples);
        c = fmi2Instantiate("host", fmi2CoSimulation, argv[3], res, &cb, fmi2False, fmi2False);
        if (!c || !samples) return 3;
        vr_v0 = 4;
        if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 3;
        if (fmi2EnterInitializationMode(c) != fmi2OK) return 3;
        if (fmi2SetReal(c, &vr_v0, 1, &v0) != fmi2OK) return 3;
        if (fmi2ExitInitializationMode(c) != fmi2OK) return 3;
        fmi2GetReal(c, &vr_dt, 1, &dt);
        while (n < cap) {
            double b = budget > 0.0 ? budget : 0.0, out[3];
            fmi2ValueReference vrs[3];
            long long t0, t1;
            fmi2Integer st;
            fmi2SetReal(c, &vr_budget, 1, &b);
            t0 = now_ns();
            if (fmi2DoStep(c, t, dt, fmi2True) != fmi2OK) return 4;
            t1 = now_ns();
            samples[n++] = t1 - t0;
            t = (double)n * dt;
            fmi2GetInteger(c, &vr_status, 1, &st);
            status = st;
            if (st < 0 || st == 2) break;
            vrs[0] = vr_s; vrs[1] = vr_v; vrs[2] = vr_e;
            fmi2GetReal(c, vrs, 3, out);
            budget -= out[2];
            if (!dropped && out[0] >= drop_at) { budget *= 1.0 - drop_frac; dropped = 1; }
        }
        {
            double v;
            fmi2GetReal(c, &vr_v, 1, &v);
            qsort(samples, n, sizeof *samples, cmp_i64);
            printf("{\"ticks\": %lu, \"dostep_median_ns\": %lld, \"dostep_p90_ns\": %lld, \"status\": %d, "
                   "\"v_final\": %.17g, \"budget_left\": %.17g}\n", (unsigned long)n, samples[n / 2],
                   samples[(size_t)(0.9 * (double)n)], status, v, budget);
        }
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    free(samples);
    dlclose(lib);
    return 0;
}
