/*
 * fmu_state.c - FMU state (get/set/free/serialize/deserialize) and exact
 * directional derivatives by forward-mode AD.
 *
 * An FMU state is a copy of fmu_data: time, continuous and discrete states,
 * their start values, inputs, parameters, the event schedule and the mode.
 * The serialized form is a small header (magic, format version, GUID, size)
 * followed by the raw fmu_data bytes; it is only valid for the same binary,
 * which the GUID check enforces.
 */
#include <string.h>
#include "fmu_eval.h"

#define STATE_MAGIC 0x534d5546u /* "FUMS" little endian */
#define STATE_VERSION 2u

typedef struct {
    unsigned magic;
    unsigned version;
    unsigned long long size; /* sizeof(fmu_data) */
    char guid[64];
} state_header;

/* modes in which the FMU state functions may be called */
#define M_STATE_OK (M_INSTANTIATED | M_INIT | M_EVENT | M_CONT | M_STEP | M_STEPFAILED | M_TERMINATED | M_ERROR)

static int state_guard(instance *in, const char *fname)
{
    if (fmu_guard(in, fname, M_STATE_OK)) return -1;
    if (!MODEL_CAP_FMUSTATE) {
        fmu_error(in, "%s: not supported by %s (canGetAndSetFMUstate=false)", fname, MODEL_IDENTIFIER);
        return -1;
    }
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    instance *in = (instance *)c;
    if (state_guard(in, "fmi2GetFMUstate")) return fmi2Error;
    if (!FMUstate) return fmu_error(in, "fmi2GetFMUstate: NULL argument");
    fmu_data *copy = (fmu_data *)*FMUstate;
    if (!copy) {
        /* a new state; an existing one is overwritten in place (standard) */
        copy = (fmu_data *)in->cb.allocateMemory(1, sizeof(fmu_data));
        if (!copy) return fmu_error(in, "fmi2GetFMUstate: out of memory");
    }
    *copy = in->s;
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    instance *in = (instance *)c;
    if (state_guard(in, "fmi2SetFMUstate")) return fmi2Error;
    if (!FMUstate) return fmu_error(in, "fmi2SetFMUstate: NULL state");
    const fmu_data *src = (const fmu_data *)FMUstate;
    if (src->type != in->s.type)
        return fmu_error(in, "fmi2SetFMUstate: state belongs to a %s instance",
                         src->type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
    in->s = *src;
    fmu_invalidate(in);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    instance *in = (instance *)c;
    if (state_guard(in, "fmi2FreeFMUstate")) return fmi2Error;
    if (!FMUstate) return fmu_error(in, "fmi2FreeFMUstate: NULL argument");
    if (*FMUstate) in->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    instance *in = (instance *)c;
    if (state_guard(in, "fmi2SerializedFMUstateSize")) return fmi2Error;
    if (!FMUstate || !size) return fmu_error(in, "fmi2SerializedFMUstateSize: NULL argument");
    *size = sizeof(state_header) + sizeof(fmu_data);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    instance *in = (instance *)c;
    if (state_guard(in, "fmi2SerializeFMUstate")) return fmi2Error;
    if (!FMUstate || !serializedState) return fmu_error(in, "fmi2SerializeFMUstate: NULL argument");
    if (size < sizeof(state_header) + sizeof(fmu_data))
        return fmu_error(in, "fmi2SerializeFMUstate: buffer of %zu bytes is too small (%zu needed)", size,
                         sizeof(state_header) + sizeof(fmu_data));
    state_header h;
    memset(&h, 0, sizeof h);
    h.magic = STATE_MAGIC;
    h.version = STATE_VERSION;
    h.size = sizeof(fmu_data);
    strncpy(h.guid, MODEL_GUID, sizeof h.guid - 1);
    memcpy(serializedState, &h, sizeof h);
    memcpy(serializedState + sizeof h, FMUstate, sizeof(fmu_data));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    instance *in = (instance *)c;
    if (state_guard(in, "fmi2DeSerializeFMUstate")) return fmi2Error;
    if (!serializedState || !FMUstate) return fmu_error(in, "fmi2DeSerializeFMUstate: NULL argument");
    state_header h;
    if (size != sizeof h + sizeof(fmu_data))
        return fmu_error(in, "fmi2DeSerializeFMUstate: %zu bytes, expected %zu", size,
                         sizeof h + sizeof(fmu_data));
    memcpy(&h, serializedState, sizeof h);
    if (h.magic != STATE_MAGIC || h.version != STATE_VERSION || h.size != sizeof(fmu_data))
        return fmu_error(in, "fmi2DeSerializeFMUstate: not a serialized state of this FMU");
    if (strncmp(h.guid, MODEL_GUID, sizeof h.guid) != 0)
        return fmu_error(in, "fmi2DeSerializeFMUstate: state of another FMU (GUID %.64s)", h.guid);
    fmu_data *copy = (fmu_data *)in->cb.allocateMemory(1, sizeof(fmu_data));
    if (!copy) return fmu_error(in, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(copy, serializedState + sizeof h, sizeof(fmu_data));
    if (copy->mode & ~M_ANY || copy->mode == 0) {
        in->cb.freeMemory(copy);
        return fmu_error(in, "fmi2DeSerializeFMUstate: corrupt state");
    }
    *FMUstate = copy;
    return fmi2OK;
}

/* ---- directional derivatives ------------------------------------------------------- */

/* dvUnknown = J * dvKnown, J = d(unknowns)/d(knowns) at the current point.
   Knowns: continuous states and inputs.  Unknowns: state derivatives and
   outputs (including states that are outputs).  Exact: one dual evaluation. */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    instance *in = (instance *)c;
    const char *fn = "fmi2GetDirectionalDerivative";
    if (fmu_guard(in, fn, M_INIT | M_EVENT | M_CONT | M_STEP | M_STEPFAILED | M_TERMINATED)) return fmi2Error;
    if (!MODEL_CAP_DIRECTIONAL)
        return fmu_error(in, "%s: not supported by %s (providesDirectionalDerivative=false)", fn,
                         MODEL_IDENTIFIER);
    if ((nUnknown && (!vUnknown_ref || !dvUnknown)) || (nKnown && (!vKnown_ref || !dvKnown)))
        return fmu_error(in, "%s: NULL argument", fn);
    if (DD_FAULT == 1) {
        /* "directional_fault": "error": declared, but every call fails (as exporters whose
           Jacobian is not generated for the model do).  The instance stays usable. */
        fmu_log(in, fmi2Error, "logStatusError",
                "%s: the directional derivative of %s could not be computed (Jacobian not available)",
                fn, MODEL_IDENTIFIER);
        return fmi2Error;
    }
    if (in->s.mode == M_INIT) fmu_ensure_initialized(in);

    double xs[NXA] = {0}, us[NUA] = {0};
    for (size_t k = 0; k < nKnown; k++) {
        if (!fmu_vr_ok(in, fn, vKnown_ref[k])) return fmi2Error;
        int kind = meta_vr_kind[vKnown_ref[k]], i = meta_vr_index[vKnown_ref[k]];
        if (meta_vr_type[vKnown_ref[k]] != T_REAL)
            return fmu_error(in, "%s: known %s is not a Real variable", fn, meta_vr_name[vKnown_ref[k]]);
        if (kind == VK_STATE) xs[i] += dvKnown[k];
        else if (kind == VK_INPUT) us[i] += dvKnown[k];
        else
            return fmu_error(in, "%s: known %s is neither a continuous state nor an input", fn,
                             meta_vr_name[vKnown_ref[k]]);
    }
    if (DD_FAULT == 2) {
        /* "directional_fault": "wrong": plausible but wrong numbers with status OK, the column
           of the first input has the wrong sign and that of the last state half its value */
        if (MODEL_NU > 0) us[0] = -us[0];
        if (MODEL_NX > 0) xs[MODEL_NX - 1] *= 0.5;
    }
    /* which results are needed, and are all unknowns legal? */
    int need_dx = 0, need_y = 0;
    for (size_t k = 0; k < nUnknown; k++) {
        if (!fmu_vr_ok(in, fn, vUnknown_ref[k])) return fmi2Error;
        int kind = meta_vr_kind[vUnknown_ref[k]], i = meta_vr_index[vUnknown_ref[k]];
        if (meta_vr_type[vUnknown_ref[k]] != T_REAL)
            return fmu_error(in, "%s: unknown %s is not a Real variable", fn, meta_vr_name[vUnknown_ref[k]]);
        if (kind == VK_DER) need_dx = 1;
        else if (kind == VK_OUTPUT || (kind == VK_STATE && meta_x_output[i] >= 0)) need_y = 1;
        else
            return fmu_error(in, "%s: unknown %s is neither a state derivative nor an output", fn,
                             meta_vr_name[vUnknown_ref[k]]);
    }
    dual dx[NXA], y[NYA];
    fmi2Status st = fmu_eval(in, xs, us, 0.0, need_dx ? dx : NULL, need_y ? y : NULL);
    if (st > fmi2Warning) {
        if (st == fmi2Error) in->s.mode = M_ERROR;
        return st;
    }
    for (size_t k = 0; k < nUnknown; k++) {
        int kind = meta_vr_kind[vUnknown_ref[k]], i = meta_vr_index[vUnknown_ref[k]];
        if (kind == VK_DER) dvUnknown[k] = dx[i].d;
        else if (kind == VK_OUTPUT) dvUnknown[k] = y[i].d;
        else dvUnknown[k] = DD_FAULT == 3 ? 0.0 : y[meta_x_output[i]].d; /* "state_outputs": 0 */
    }
    return st;
}
