/*
 * The contract between the FMI 2.0 Co-Simulation plumbing, written once (fmi2_common.c), and the
 * model of one FMU (planner_model.c, plant_model.c): the layout of the Modelica Reference-FMUs.
 *
 * fmi2_common.c owns every fmi2* entry point: the host's callbacks and memory, the instance's
 * state machine (instantiated -> initialization -> step -> terminated), the GUID and resource
 * location, logging, the checks every setter makes from the variable table (the type of a value
 * reference, whether it may be set in this state, its min/max), and the optional features both
 * FMUs leave out. A model owns its data, the values behind its value references, its
 * initialization and its step.
 *
 * fmu_variables.h is generated per FMU by fmu/build.py from the one variable table that also
 * writes modelDescription.xml: FMU_GUID, FMU_MODEL_IDENTIFIER, one VR_<NAME> define per scalar
 * variable (the base of each vector, VR_<NAME>_BASE) and FMU_VARIABLES(X), one
 *     X(vr, type, causality, variability, "name", has_min, min, has_max, max)
 * per scalar, in model-description order.
 *
 * Plain C99.
 */
#ifndef EBPLAN_FMU_MODEL_H
#define EBPLAN_FMU_MODEL_H

#include "fmi2Functions.h"

/* the kinds of fmu_variables.h's table */
enum { FMU_REAL, FMU_INTEGER, FMU_BOOLEAN };
enum { FMU_PARAMETER, FMU_CALCULATED_PARAMETER, FMU_INPUT, FMU_OUTPUT, FMU_LOCAL };
enum { FMU_CONSTANT, FMU_FIXED, FMU_TUNABLE, FMU_DISCRETE, FMU_CONTINUOUS };

#include "fmu_variables.h"

typedef enum { MODE_INSTANTIATED, MODE_INIT, MODE_STEP, MODE_TERMINATED, MODE_ERROR } fmu_mode;

/* The model's own data, defined in its file. */
typedef struct ModelData ModelData;

/* One instance: what the common code keeps, and the model's data. */
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory alloc;
    fmi2CallbackFreeMemory dealloc;
    fmi2ComponentEnvironment env;
    char name[128];
    int logging_on;
    fmu_mode mode;
    double time; /* the end of the last successful doStep */
    ModelData *data;
} ModelInstance;

/* Logs through the host's logger: errors and warnings always, fmi2OK (info) when logging is on. */
void fmu_log(ModelInstance *c, fmi2Status status, const char *fmt, ...);
#define LOG_ERROR(c, ...) fmu_log((c), fmi2Error, __VA_ARGS__)
#define LOG_WARN(c, ...) fmu_log((c), fmi2Warning, __VA_ARGS__)
#define LOG_INFO(c, ...) fmu_log((c), fmi2OK, __VA_ARGS__)

/* ---- what each model implements --------------------------------------------------------- */

/* Allocates (c->alloc) and loads the model's data; resource_dir is the unpacked resources/
 * folder (NULL: the host gave none). NULL on failure, logged; the model frees what it took. */
ModelData *model_instantiate(ModelInstance *c, const char *resource_dir);
void model_free(ModelInstance *c);
/* Every variable at its start value (after instantiation, and at fmi2Reset). */
void model_set_defaults(ModelInstance *c);
/* Leaving initialization mode: check the parameters and compute the initial outputs. */
fmi2Status model_exit_initialization(ModelInstance *c);
/* One communication step from t of length h (the model checks h). */
fmi2Status model_do_step(ModelInstance *c, double t, double h);
/* fmi2Terminated of fmi2GetBooleanStatus: the model has nothing more to do. */
int model_terminated(const ModelInstance *c);

/* One value by value reference; the common code has checked the variable's type, and for a
 * setter that it may be set in this state and lies within its min/max. A set call brackets its
 * values with model_begin_set / model_end_set (ok 0: an earlier value failed, undo them all). */
fmi2Status model_get_real(ModelInstance *c, fmi2ValueReference vr, fmi2Real *value);
fmi2Status model_get_integer(ModelInstance *c, fmi2ValueReference vr, fmi2Integer *value);
fmi2Status model_get_boolean(ModelInstance *c, fmi2ValueReference vr, fmi2Boolean *value);
void model_begin_set(ModelInstance *c);
fmi2Status model_set_real(ModelInstance *c, fmi2ValueReference vr, fmi2Real value);
fmi2Status model_set_integer(ModelInstance *c, fmi2ValueReference vr, fmi2Integer value);
fmi2Status model_set_boolean(ModelInstance *c, fmi2ValueReference vr, fmi2Boolean value);
fmi2Status model_end_set(ModelInstance *c, int ok, const char *function);

#endif
