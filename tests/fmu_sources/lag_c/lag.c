/* A first-order lag as an FMI 2.0 co-simulation FMU written directly in C, standing in for an FMU
 * exported by another tool (no Python inside). tau y' = u - y, exact discretization per step.
 * Value references: 0 tau (parameter), 1 u (input), 2 y (output), 3 y0 (parameter), 4 stop_at (parameter:
 * from that time on a step returns fmi2Discard with the fmi2Terminated status true, as an FMU asking to end
 * the simulation does; 0, the default, never). */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct { double r[5]; int terminated; fmi2CallbackFunctions cb; } Lag;

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation) return NULL;
    Lag* m = (Lag*)calloc(1, sizeof(Lag));
    m->r[0] = 0.1; m->r[1] = 0.0; m->r[2] = 0.0; m->r[3] = 0.0; m->r[4] = 0.0;
    if (cb) m->cb = *cb;
    return m;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_def, fmi2Real tol, fmi2Real t0, fmi2Boolean stop_def,
                               fmi2Real stop) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { Lag* m = (Lag*)c; m->r[2] = m->r[3]; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Lag* m = (Lag*)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] > 4) return fmi2Error; v[i] = m->r[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Lag* m = (Lag*)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] > 4 || vr[i] == 2) return fmi2Error; m->r[vr[i]] = v[i]; }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    Lag* m = (Lag*)c;
    if (!(m->r[0] > 0)) return fmi2Error;
    double a = exp(-h / m->r[0]);
    m->r[2] = a * m->r[2] + (1.0 - a) * m->r[1];
    if (m->r[4] > 0 && t + h >= m->r[4] - 1e-12) { m->terminated = 1; return fmi2Discard; }
    return fmi2OK;
}

#define NOT_HERE return fmi2Error;
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { NOT_HERE }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { NOT_HERE }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { NOT_HERE }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { NOT_HERE }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { NOT_HERE }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { NOT_HERE }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { NOT_HERE }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { NOT_HERE }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { NOT_HERE }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n) { NOT_HERE }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { NOT_HERE }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s) { NOT_HERE }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) { NOT_HERE }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
                                       const fmi2Real v[]) { NOT_HERE }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
                                        fmi2Real v[]) { NOT_HERE }
fmi2Status fmi2CancelStep(fmi2Component c) { NOT_HERE }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* v) { NOT_HERE }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v) { NOT_HERE }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer* v) { NOT_HERE }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v) {
    if (k != fmi2Terminated) return fmi2Error;
    *v = ((Lag*)c)->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String* v) { NOT_HERE }
