/* Every FMI 3 variable type in one co-simulation FMU written directly in C (no Python inside), standing in
 * for another tool's FMU: Float32/64 (arrays among them, one a matrix, one sized by a structural
 * parameter), Int8 to UInt64, Boolean, String, Binary and an Enumeration. After each step (k steps done,
 * t the time reached) every output is a known function of the inputs, parameters, k and t; see
 * modelDescription.xml for the value references and tests/test_third_party.py for the formulas checked.
 * Only the functions a co-simulation master calls do anything; the rest answer fmi3Error. */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3PlatformTypes.h"

typedef enum { OK = 0, WARNING, DISCARD, ERROR, FATAL } Status;
typedef void (*Logger)(void* env, int status, const char* category, const char* message);

#define MAX_RAMP 8
typedef struct {
    double time, gain, x[3], y[3], m[6], ramp[MAX_RAMP];
    float f32_in[2], f32_out[2];
    int8_t i8_in, i8_out; uint8_t u8_in, u8_out; int16_t i16_in, i16_out; uint16_t u16_in, u16_out;
    int32_t i32_in, i32_out; uint32_t u32_in, u32_out; int64_t i64_in, i64_out; uint64_t u64_in, u64_out, n;
    bool flag_in, flag_out;
    char label[64], text[96];
    uint8_t blob_in[16], blob_out[17]; size_t blob_in_n, blob_out_n;
    int64_t mode, mode_out;
    long k;
    Logger log; void* env;
} M;

static void say(M* m, int status, const char* text) { if (m->log) m->log(m->env, status, "logAll", text); }

static void outputs(M* m) {
    double t = m->time; long k = m->k;
    for (int i = 0; i < 3; i++) m->y[i] = m->gain * m->x[i] + t;
    for (int i = 0; i < 2; i++) m->f32_out[i] = 2.0f * m->f32_in[i] + (float)t;
    m->i8_out = (int8_t)(m->i8_in - k);
    m->u8_out = (uint8_t)(m->u8_in + k);
    m->i16_out = (int16_t)(2 * m->i16_in + k);
    m->u16_out = (uint16_t)(m->u16_in + 7 * k);
    m->i32_out = (int32_t)(m->i32_in - 1000 * k);
    m->u32_out = (uint32_t)(m->u32_in + 100000u * (uint32_t)k);
    m->i64_out = m->i64_in * (int64_t)(k + 1);
    m->u64_out = m->u64_in - (uint64_t)k;
    m->flag_out = m->flag_in != (bool)(k % 2);
    snprintf(m->text, sizeof m->text, "%s#%ld", m->label, k);
    for (size_t i = 0; i < m->blob_in_n; i++) m->blob_out[i] = m->blob_in[m->blob_in_n - 1 - i];
    m->blob_out[m->blob_in_n] = (uint8_t)(k & 0xff);
    m->blob_out_n = m->blob_in_n + 1;
    m->mode_out = ((m->mode - 1 + k) % 3 + 3) % 3 + 1;
    for (int i = 0; i < 2; i++) for (int j = 0; j < 3; j++) m->m[3 * i + j] = 10 * (i + 1) + (j + 1) + t;
    for (uint64_t q = 0; q < m->n && q < MAX_RAMP; q++) m->ramp[q] = (double)q * t;
}

const char* fmi3GetVersion(void) { return "3.0"; }
int fmi3SetDebugLogging(void* c, bool on, size_t n, const char* const cats[]) { return OK; }

void* fmi3InstantiateCoSimulation(const char* name, const char* token, const char* resources, bool visible,
                                  bool logging, bool eventMode, bool earlyReturn, const uint32_t required[],
                                  size_t nRequired, void* env, Logger log, void* intermediate) {
    M* m = (M*)calloc(1, sizeof(M));
    if (!m) return NULL;
    m->gain = 2.0; m->x[0] = 1.0; m->x[1] = 2.0; m->x[2] = 3.0; m->f32_in[0] = 0.5f; m->f32_in[1] = 0.25f;
    m->i8_in = -3; m->u8_in = 200; m->i16_in = -300; m->u16_in = 60000; m->i32_in = -2000000000;
    m->u32_in = 4000000000u; m->i64_in = 5000000000LL; m->u64_in = 18000000000000000000ULL; m->n = 4;
    strcpy(m->label, "abc"); m->blob_in[0] = 0x0a; m->blob_in[1] = 0x0b; m->blob_in_n = 2; m->mode = 2;
    m->log = log; m->env = env;
    return m;
}
void fmi3FreeInstance(void* c) { free(c); }
int fmi3EnterInitializationMode(void* c, bool tolDefined, double tol, double start, bool stopDefined, double stop) {
    ((M*)c)->time = start; return OK;
}
int fmi3ExitInitializationMode(void* c) {
    M* m = (M*)c;
    if (m->n > MAX_RAMP) { say(m, ERROR, "n must be at most 8"); return ERROR; }
    outputs(m); return OK;
}
int fmi3Terminate(void* c) { return OK; }
int fmi3Reset(void* c) { return OK; }

int fmi3DoStep(void* c, double t, double h, bool noSetPrior, bool* eventNeeded, bool* terminate, bool* early,
               double* last) {
    M* m = (M*)c;
    m->time = t + h; m->k += 1; outputs(m);
    *eventNeeded = false; *terminate = false; *early = false; *last = m->time;
    return OK;
}

/* one getter and setter per type: ``FIELDS`` maps a value reference to its storage and count */
static void* where(M* m, uint32_t vr, size_t* count, int* settable) {
    *count = 1; *settable = 1;
    switch (vr) {
        case 0: *settable = 0; return &m->time;
        case 1: return &m->gain;
        case 2: *count = 3; return m->x;
        case 3: *count = 3; *settable = 0; return m->y;
        case 4: *count = 2; return m->f32_in;
        case 5: *count = 2; *settable = 0; return m->f32_out;
        case 6: return &m->i8_in;   case 7: *settable = 0; return &m->i8_out;
        case 8: return &m->u8_in;   case 9: *settable = 0; return &m->u8_out;
        case 10: return &m->i16_in; case 11: *settable = 0; return &m->i16_out;
        case 12: return &m->u16_in; case 13: *settable = 0; return &m->u16_out;
        case 14: return &m->i32_in; case 15: *settable = 0; return &m->i32_out;
        case 16: return &m->u32_in; case 17: *settable = 0; return &m->u32_out;
        case 18: return &m->i64_in; case 19: *settable = 0; return &m->i64_out;
        case 20: return &m->u64_in; case 21: *settable = 0; return &m->u64_out;
        case 22: return &m->flag_in; case 23: *settable = 0; return &m->flag_out;
        case 28: return &m->mode;   case 29: *settable = 0; return &m->mode_out;
        case 30: *count = 6; *settable = 0; return m->m;
        case 31: return &m->n;
        case 32: *count = (size_t)m->n; *settable = 0; return m->ramp;
        default: return NULL;
    }
}

static const int TYPE_OF[33] = {  /* 0 Float64, 1 Float32, 2 Int8, 3 UInt8, 4 Int16, 5 UInt16, 6 Int32,
                                     7 UInt32, 8 Int64, 9 UInt64, 10 Boolean, 11 String, 12 Binary */
    0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 8, 8, 0, 9, 0};

static int access(M* m, int type, size_t size, const uint32_t vr[], size_t nvr, void* values, size_t nValues,
                  int set) {
    size_t at = 0;
    for (size_t i = 0; i < nvr; i++) {
        size_t count; int settable;
        void* p = vr[i] < 33 && TYPE_OF[vr[i]] == type ? where(m, vr[i], &count, &settable) : NULL;
        if (!p || at + count > nValues || (set && !settable)) { say(m, ERROR, "bad value reference"); return ERROR; }
        if (set) memcpy(p, (char*)values + at * size, count * size); else memcpy((char*)values + at * size, p, count * size);
        at += count;
    }
    if (set) outputs(m);  /* outputs follow the inputs at once (declared: no dependencies, but harmless) */
    return at == nValues ? OK : ERROR;
}

#define ACCESSORS(NAME, TYPE, CODE) \
    int fmi3Get##NAME(void* c, const uint32_t vr[], size_t nvr, TYPE v[], size_t n) { \
        return access((M*)c, CODE, sizeof(TYPE), vr, nvr, v, n, 0); } \
    int fmi3Set##NAME(void* c, const uint32_t vr[], size_t nvr, const TYPE v[], size_t n) { \
        return access((M*)c, CODE, sizeof(TYPE), vr, nvr, (void*)v, n, 1); }
ACCESSORS(Float64, double, 0)
ACCESSORS(Float32, float, 1)
ACCESSORS(Int8, int8_t, 2)
ACCESSORS(UInt8, uint8_t, 3)
ACCESSORS(Int16, int16_t, 4)
ACCESSORS(UInt16, uint16_t, 5)
ACCESSORS(Int32, int32_t, 6)
ACCESSORS(UInt32, uint32_t, 7)
ACCESSORS(Int64, int64_t, 8)
ACCESSORS(UInt64, uint64_t, 9)
ACCESSORS(Boolean, bool, 10)

int fmi3GetString(void* c, const uint32_t vr[], size_t nvr, const char* v[], size_t n) {
    M* m = (M*)c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= n || (vr[i] != 24 && vr[i] != 25)) return ERROR;
        v[i] = vr[i] == 24 ? m->label : m->text;
    }
    return OK;
}
int fmi3SetString(void* c, const uint32_t vr[], size_t nvr, const char* const v[], size_t n) {
    M* m = (M*)c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= n || vr[i] != 24 || strlen(v[i]) >= sizeof m->label) return ERROR;
        strcpy(m->label, v[i]);
    }
    outputs(m);
    return OK;
}
int fmi3GetBinary(void* c, const uint32_t vr[], size_t nvr, size_t sizes[], const uint8_t* v[], size_t n) {
    M* m = (M*)c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= n || (vr[i] != 26 && vr[i] != 27)) return ERROR;
        v[i] = vr[i] == 26 ? m->blob_in : m->blob_out;
        sizes[i] = vr[i] == 26 ? m->blob_in_n : m->blob_out_n;
    }
    return OK;
}
int fmi3SetBinary(void* c, const uint32_t vr[], size_t nvr, const size_t sizes[], const uint8_t* const v[], size_t n) {
    M* m = (M*)c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= n || vr[i] != 26 || sizes[i] > sizeof m->blob_in) return ERROR;
        memcpy(m->blob_in, v[i], sizes[i]); m->blob_in_n = sizes[i];
    }
    outputs(m);
    return OK;
}

/* what this FMU does not offer: present (a loader binds every FMI 3 function), answering fmi3Error */
#define NOT_OFFERED(NAME) int NAME(void) { return ERROR; }
NOT_OFFERED(fmi3InstantiateModelExchange) NOT_OFFERED(fmi3InstantiateScheduledExecution)
NOT_OFFERED(fmi3EnterEventMode) NOT_OFFERED(fmi3GetClock) NOT_OFFERED(fmi3SetClock)
NOT_OFFERED(fmi3GetNumberOfVariableDependencies) NOT_OFFERED(fmi3GetVariableDependencies)
NOT_OFFERED(fmi3GetFMUState) NOT_OFFERED(fmi3SetFMUState) NOT_OFFERED(fmi3FreeFMUState)
NOT_OFFERED(fmi3SerializedFMUStateSize) NOT_OFFERED(fmi3SerializeFMUState) NOT_OFFERED(fmi3DeserializeFMUState)
NOT_OFFERED(fmi3GetDirectionalDerivative) NOT_OFFERED(fmi3GetAdjointDerivative)
NOT_OFFERED(fmi3EnterConfigurationMode) NOT_OFFERED(fmi3ExitConfigurationMode)
NOT_OFFERED(fmi3GetIntervalDecimal) NOT_OFFERED(fmi3GetIntervalFraction) NOT_OFFERED(fmi3GetShiftDecimal)
NOT_OFFERED(fmi3GetShiftFraction) NOT_OFFERED(fmi3SetIntervalDecimal) NOT_OFFERED(fmi3SetIntervalFraction)
NOT_OFFERED(fmi3SetShiftDecimal) NOT_OFFERED(fmi3SetShiftFraction) NOT_OFFERED(fmi3EvaluateDiscreteStates)
NOT_OFFERED(fmi3UpdateDiscreteStates) NOT_OFFERED(fmi3EnterContinuousTimeMode)
NOT_OFFERED(fmi3CompletedIntegratorStep) NOT_OFFERED(fmi3SetTime) NOT_OFFERED(fmi3SetContinuousStates)
NOT_OFFERED(fmi3GetContinuousStateDerivatives) NOT_OFFERED(fmi3GetEventIndicators)
NOT_OFFERED(fmi3GetContinuousStates) NOT_OFFERED(fmi3GetNominalsOfContinuousStates)
NOT_OFFERED(fmi3GetNumberOfEventIndicators) NOT_OFFERED(fmi3GetNumberOfContinuousStates)
NOT_OFFERED(fmi3EnterStepMode) NOT_OFFERED(fmi3GetOutputDerivatives) NOT_OFFERED(fmi3ActivateModelPartition)
