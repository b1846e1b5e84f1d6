/*
 * StepEvents - der(x) = (down ? -1 : +1) (c + u).  The direction flips when
 * x >= 1 (rising) or x <= -1 (falling), checked only where the importer
 * completes an integrator step (model_step_event -> enterEventMode) and, in
 * CS, after each internal step: the overshoot past +-1 is at most one step
 * times the slope, so ME and CS agree to that order.
 */
#include "model_api.h"

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t; (void)x;
    dual slope = d_addc(u[U_u], p[P_c]);
    dx[X_x] = z[Z_down] != 0.0 ? d_neg(slope) : slope;
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)u;
    y[Y_falling] = d_const(z[Z_down]);
    y[Y_switches] = d_const(z[Z_n]);
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x; (void)z; (void)u;
}

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x;
    z[Z_down] = 0.0;
    z[Z_n] = 0.0;
}

static int must_flip(const double *x, const double *z)
{
    return z[Z_down] == 0.0 ? x[X_x] >= 1.0 : x[X_x] <= -1.0;
}

int model_step_event(const double *p, double t, const double *x, const double *z, const double *u)
{
    (void)p; (void)t; (void)u;
    return must_flip(x, z);
}

void model_event(const double *p, double t, double *x, double *z, const double *u, model_event_info *ev)
{
    (void)p; (void)t; (void)u; (void)ev;
    if (must_flip(x, z)) {
        z[Z_down] = z[Z_down] != 0.0 ? 0.0 : 1.0;
        z[Z_n] += 1.0;
    }
}
