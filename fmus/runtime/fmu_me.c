/*
 * fmu_me.c - fmi2 functions specific to Model Exchange.
 *
 * Events: time events (sample instants t0 + k*period and the declared time
 * events, announced through fmi2EventInfo.nextEventTime so that the
 * importer's integrator stops exactly there), state events (sign changes of
 * the model's event indicators, found by the importer) and step events
 * (fmi2CompletedIntegratorStep, if the model has "step_events").  At each,
 * the importer calls fmi2NewDiscreteStates until newDiscreteStatesNeeded is
 * false; every call is one pass of the event iteration (fmu_event_pass).
 */
#include <math.h>
#include <string.h>
#include "fmu_eval.h"

/* common guard for ME-only functions: right interface type and mode */
static int me_guard(instance *in, const char *fname, int allowed)
{
    if (fmu_guard(in, fname, allowed)) return -1;
    if (in->s.type != fmi2ModelExchange) {
        fmu_error(in, "%s is only available for Model Exchange instances", fname);
        return -1;
    }
    return 0;
}

/* array argument checks shared by the vector functions */
static int check_array(instance *in, const char *fname, const void *a, size_t n, size_t expected,
                       const char *what)
{
    if (n != expected) {
        fmu_error(in, "%s: %s has %zu elements, expected %zu", fname, what, n, expected);
        return -1;
    }
    if (n > 0 && !a) {
        fmu_error(in, "%s: %s is NULL", fname, what);
        return -1;
    }
    return 0;
}

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2EnterEventMode", M_EVENT | M_CONT)) return fmi2Error;
    in->s.mode = M_EVENT;
    in->s.event_pass = 0;
    in->lazy_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2NewDiscreteStates", M_EVENT)) return fmi2Error;
    if (!info) return fmu_error(in, "fmi2NewDiscreteStates: eventInfo is NULL");
    fmu_event_pass(in, info);
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2EnterContinuousTimeMode", M_EVENT)) return fmi2Error;
    in->s.mode = M_CONT;
    in->s.event_pass = 0;
    in->s.redo_ok = 0; /* inputs set from now on are continuous-time changes */
    in->lazy_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    instance *in = (instance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (me_guard(in, "fmi2CompletedIntegratorStep", M_CONT)) return fmi2Error;
    if (!enterEventMode || !terminateSimulation)
        return fmu_error(in, "fmi2CompletedIntegratorStep: NULL argument");
    /* step events only if the model asks for them; time events are signalled
       through nextEventTime, state events through the event indicators */
    const fmu_data *s = &in->s;
    *enterEventMode = MODEL_STEP_EVENTS && model_step_event(s->p, s->time, s->x, s->z, s->u) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    if (*enterEventMode) fmu_log(in, fmi2OK, "logEvents", "step event at t=%.17g", s->time);
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2SetTime", M_EVENT | M_CONT)) return fmi2Error;
    if (!isfinite(time)) return fmu_error(in, "fmi2SetTime: time %g is not finite", time);
    if (time != in->s.time) {
        in->s.time = time;
        in->s.redo_ok = 0;
        fmu_invalidate(in);
    }
    in->lazy_dirty = 1; /* OpenModelica sets its "needs update" flag on every call */
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2SetContinuousStates", M_EVENT | M_CONT)) return fmi2Error;
    if (check_array(in, "fmi2SetContinuousStates", x, nx, MODEL_NX, "x")) return fmi2Error;
    if (EMPTY_STATE_ERROR && MODEL_NX == 0)  /* "empty_state_calls": "error" (Reference-FMUs-like) */
        return fmu_error(in, "fmi2SetContinuousStates: this model has no continuous states");
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return fmu_error(in, "fmi2SetContinuousStates: x[%zu] = %g is not finite", i, x[i]);
    memcpy(in->s.x, x, nx * sizeof(double));
    fmu_invalidate(in);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2GetDerivatives", M_INIT | M_EVENT | M_CONT | M_TERMINATED | M_ERROR)) return fmi2Error;
    if (check_array(in, "fmi2GetDerivatives", derivatives, nx, MODEL_NX, "derivatives")) return fmi2Error;
    if (EMPTY_STATE_ERROR && MODEL_NX == 0)  /* "empty_state_calls": "error" (Reference-FMUs-like) */
        return fmu_error(in, "fmi2GetDerivatives: this model has no continuous states");
    if (in->s.mode == M_INIT) fmu_ensure_initialized(in);
    if (MODEL_LAZY) {
        /* OpenModelica-like: only the derivatives are recomputed, and the "needs update" flag
           is cleared, so outputs read next are those of the previous update (stale) */
        fmi2Status st = fmi2OK;
        if (in->lazy_dirty) {
            dual d[NXA];
            st = fmu_eval(in, NULL, NULL, 0.0, d, NULL);
            if (st == fmi2Error) in->s.mode = M_ERROR;
            if (st > fmi2Warning) return st;
            for (int i = 0; i < MODEL_NX; i++) in->lazy_dx[i] = d[i].v;
            in->lazy_dirty = 0;
        }
        memcpy(derivatives, in->lazy_dx, nx * sizeof(double));
        return st;
    }
    const double *dx;
    fmi2Status st = fmu_get_dx(in, &dx);
    if (st == fmi2Error) in->s.mode = M_ERROR;
    if (st > fmi2Warning) return st;
    memcpy(derivatives, dx, nx * sizeof(double));
    return st;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2GetEventIndicators", M_INIT | M_EVENT | M_CONT | M_TERMINATED | M_ERROR))
        return fmi2Error;
    if (check_array(in, "fmi2GetEventIndicators", eventIndicators, ni, MODEL_NEVENT, "eventIndicators"))
        return fmi2Error;
    if (in->s.mode == M_INIT) fmu_ensure_initialized(in);
    if (MODEL_LAZY && MODEL_NEVENT > 0) {
        fmi2Status st = fmu_lazy_update(in);
        if (st == fmi2Error) in->s.mode = M_ERROR;
        if (st > fmi2Warning) return st;
        memcpy(eventIndicators, in->lazy_g, ni * sizeof(double));
        return st;
    }
    if (MODEL_NEVENT > 0) {
        double g[NEA];
        fmu_get_indicators(in, g);
        memcpy(eventIndicators, g, ni * sizeof(double));
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2GetContinuousStates", M_INIT | M_EVENT | M_CONT | M_TERMINATED | M_ERROR))
        return fmi2Error;
    if (check_array(in, "fmi2GetContinuousStates", x, nx, MODEL_NX, "x")) return fmi2Error;
    if (EMPTY_STATE_ERROR && MODEL_NX == 0)  /* "empty_state_calls": "error" (Reference-FMUs-like) */
        return fmu_error(in, "fmi2GetContinuousStates: this model has no continuous states");
    if (in->s.mode == M_INIT) fmu_ensure_initialized(in);
    memcpy(x, in->s.x, nx * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    instance *in = (instance *)c;
    if (me_guard(in, "fmi2GetNominalsOfContinuousStates", M_ANY)) return fmi2Error;
    if (check_array(in, "fmi2GetNominalsOfContinuousStates", x_nominal, nx, MODEL_NX, "x_nominal"))
        return fmi2Error;
    memcpy(x_nominal, in->s.x_nominal, nx * sizeof(double));
    return fmi2OK;
}
