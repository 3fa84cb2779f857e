/* A visco-elastic body for norton-cosim's tool port, in C against the FMI 3 headers, written from
 * docs/ports.md alone: the port's provider, the same model as examples/units/spring_body.py.
 *
 * The body is a flat surface at height `surface` whose point under the tool is a mass m (kg) on a spring
 * k (N/m) and a damper c (N s/m) in each axis, stepped by Newmark's average acceleration at its step H.
 * Each step it offers its Norton equivalent for the next interval (docs/ports.md, "The quantities"): seen
 * from the port the point is the damper Z = m~ / (gamma H), m~ = m + gamma H c + beta H^2 k; a free step
 * with the last port force held gives f_eq0 = lambda_n - Z v(t0) and f_eq1 = lambda_n - Z v_free. At the
 * interval's end it takes the device's force lambda (tool.f, the force of the tool on the body) and
 * corrects the free step by (lambda - lambda_n) / m~ in acceleration. Z never changes: tool.version stays 1.
 *
 * Build (tests/test_c_unit.py does it): cc -shared -fPIC -O2 -I <FMI 3 headers> spring_body.c unsupported.c
 * -o binaries/x86_64-linux/SpringBodyC.so, then zip it with modelDescription.xml into SpringBodyC.fmu.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define GAMMA 0.5
#define BETA 0.25

enum {  /* value references, as modelDescription.xml declares them */
    VR_TIME = 0, VR_M = 1, VR_K = 2, VR_C = 3, VR_SURFACE = 4,
    VR_Z = 6, VR_F_EQ0 = 7, VR_F_EQ1 = 8, VR_T0 = 9, VR_H = 10, VR_VERSION = 11,
    VR_X = 12, VR_NORMAL = 13, VR_V = 14, VR_U = 15, VR_F = 16, VR_POSITION = 17
};

typedef struct {
    double time, m, k, c, surface;
    double u[3], v[3], a[3];      /* the point's state */
    double force[3];              /* lambda_n: the port force held over the interval */
    double f_in[3], position[3];  /* inputs */
    double Z[9], f_eq0[3], f_eq1[3], t0, H, x[3], normal[3], v0[3], u0[3];  /* outputs */
    double free_u[3], free_v[3], free_a[3];  /* the free step of the interval offered */
    int has_free;
} Body;

typedef struct {
    Body body;                    /* what a saved state holds */
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment environment;
} Instance;

static double effective_mass(const Body *b, double H) {
    return b->m + GAMMA * H * b->c + BETA * H * H * b->k;
}

/* One average-acceleration step of the point under `load` at its end, into (u, v, a). */
static void step(const Body *b, const double *u0, const double *v0, const double *a0, const double *load,
                 double H, double *u, double *v, double *a) {
    double m_eff = effective_mass(b, H);
    for (int i = 0; i < 3; i++) {
        double u_p = u0[i] + H * v0[i] + (0.5 - BETA) * H * H * a0[i];
        double v_p = v0[i] + (1 - GAMMA) * H * a0[i];
        a[i] = (load[i] - b->c * v_p - b->k * u_p) / m_eff;
        u[i] = u_p + BETA * H * H * a[i];
        v[i] = v_p + GAMMA * H * a[i];
    }
}

/* The equivalent of [t, t + H]: a free step with the force held, from the state at t. */
static void offer(Body *b, double t, double H) {
    double z = effective_mass(b, H) / (GAMMA * H);
    memset(b->Z, 0, sizeof b->Z);
    b->Z[0] = b->Z[4] = b->Z[8] = z;
    b->t0 = t;
    b->H = H;
    memcpy(b->u0, b->u, sizeof b->u);
    memcpy(b->v0, b->v, sizeof b->v);
    b->x[0] = b->position[0] + b->u[0];
    b->x[1] = b->position[1] + b->u[1];
    b->x[2] = b->surface + b->u[2];
    step(b, b->u, b->v, b->a, b->force, H, b->free_u, b->free_v, b->free_a);
    b->has_free = 1;
    for (int i = 0; i < 3; i++) {
        b->f_eq0[i] = b->force[i] - z * b->v[i];
        b->f_eq1[i] = b->force[i] - z * b->free_v[i];
    }
}

/* Where the values of one value reference live, and how many there are (0: no such variable). */
static size_t values_of(Body *b, fmi3ValueReference vr, double **where) {
    switch (vr) {
        case VR_TIME: *where = &b->time; return 1;
        case VR_M: *where = &b->m; return 1;
        case VR_K: *where = &b->k; return 1;
        case VR_C: *where = &b->c; return 1;
        case VR_SURFACE: *where = &b->surface; return 1;
        case VR_Z: *where = b->Z; return 9;
        case VR_F_EQ0: *where = b->f_eq0; return 3;
        case VR_F_EQ1: *where = b->f_eq1; return 3;
        case VR_T0: *where = &b->t0; return 1;
        case VR_H: *where = &b->H; return 1;
        case VR_X: *where = b->x; return 3;
        case VR_NORMAL: *where = b->normal; return 3;
        case VR_V: *where = b->v0; return 3;
        case VR_U: *where = b->u0; return 3;
        case VR_F: *where = b->f_in; return 3;
        case VR_POSITION: *where = b->position; return 3;
        default: *where = NULL; return 0;
    }
}

static fmi3Status refuse(Instance *inst, const char *message) {
    if (inst->log) inst->log(inst->environment, fmi3Error, "logStatusError", message);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)instance; (void)loggingOn; (void)nCategories; (void)categories;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) return NULL;  /* no event mode */
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    inst->log = logMessage;
    inst->environment = instanceEnvironment;
    Body *b = &inst->body;
    b->m = 0.01; b->k = 20.0; b->c = 0.5; b->surface = 0.04;
    b->position[0] = 0.05; b->position[1] = 0.04; b->position[2] = 0.05;
    b->normal[2] = 1.0;
    return inst;
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    ((Instance *)instance)->body.time = startTime;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Body *b = &((Instance *)instance)->body;
    if (!(b->m > 0) || b->k < 0 || b->c < 0) return refuse(instance, "m must be above 0, k and c at least 0");
    offer(b, b->time, 1e-3);  /* the first interval's data, for a consumer's first step */
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) { (void)instance; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance instance) { (void)instance; return fmi3OK; }

fmi3Status fmi3Reset(fmi3Instance instance) {
    Instance *inst = instance;
    fmi3LogMessageCallback log = inst->log;
    fmi3InstanceEnvironment environment = inst->environment;
    memset(&inst->body, 0, sizeof inst->body);
    inst->body.m = 0.01; inst->body.k = 20.0; inst->body.c = 0.5; inst->body.surface = 0.04;
    inst->body.position[0] = 0.05; inst->body.position[1] = 0.04; inst->body.position[2] = 0.05;
    inst->body.normal[2] = 1.0;
    inst->log = log;
    inst->environment = environment;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    Body *b = &((Instance *)instance)->body;
    size_t at = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        double *where;
        size_t n = values_of(b, valueReferences[i], &where);
        if (n == 0 || at + n > nValues) return refuse(instance, "fmi3GetFloat64: no such Float64, or too few values");
        memcpy(values + at, where, n * sizeof(double));
        at += n;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    Body *b = &((Instance *)instance)->body;
    size_t at = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        fmi3ValueReference vr = valueReferences[i];
        double *where;
        size_t n = values_of(b, vr, &where);
        int settable = vr == VR_M || vr == VR_K || vr == VR_C || vr == VR_SURFACE || vr == VR_F || vr == VR_POSITION;
        if (n == 0 || !settable || at + n > nValues) return refuse(instance, "fmi3SetFloat64: not an input or a parameter");
        memcpy(where, values + at, n * sizeof(double));
        at += n;
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    for (size_t i = 0; i < nValueReferences; i++) {
        if (valueReferences[i] != VR_VERSION || i >= nValues) return refuse(instance, "fmi3GetInt64: no such Int64");
        values[i] = 1;  /* Z never changes */
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Body *b = &((Instance *)instance)->body;
    double H = communicationStepSize, t = currentCommunicationPoint;
    if (!(H > 0)) return refuse(instance, "fmi3DoStep: the step must be above 0");
    if (!b->has_free || fabs(b->t0 - t) > 1e-12 || fabs(b->H - H) > 1e-15) offer(b, t, H);
    double m_eff = effective_mass(b, H);
    for (int i = 0; i < 3; i++) {  /* the correction: the step it would have taken under lambda */
        double da = (b->f_in[i] - b->force[i]) / m_eff;
        b->u[i] = b->free_u[i] + BETA * H * H * da;
        b->v[i] = b->free_v[i] + GAMMA * H * da;
        b->a[i] = b->free_a[i] + da;
        b->force[i] = b->f_in[i];
    }
    b->time = t + H;
    offer(b, b->time, H);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = b->time;
    return fmi3OK;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Body *copy = *FMUState ? *FMUState : malloc(sizeof *copy);
    if (!copy) return refuse(instance, "fmi3GetFMUState: out of memory");
    *copy = ((Instance *)instance)->body;
    *FMUState = copy;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    if (!FMUState) return refuse(instance, "fmi3SetFMUState: no state");
    ((Instance *)instance)->body = *(Body *)FMUState;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)instance;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}
