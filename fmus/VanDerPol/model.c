/*
 * VanDerPol - der(x0) = x1, der(x1) = mu (1 - x0^2) x1 - x0.  Its limit cycle
 * has an amplitude of about 2 in x0 for every mu > 0 (2.0086 at mu = 1,
 * period 6.6633).  x1 reaches about 2 mu on the cycle for large mu, so the
 * event hook keeps nominal(x1) = max(1, mu) and reports a change
 * (nominalsOfContinuousStatesChanged) after mu is tuned in event mode.
 */
#include "model_api.h"

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t; (void)z; (void)u;
    dx[X_x0] = x[X_x1];
    dual damping = d_csub(1.0, d_mul(x[X_x0], x[X_x0]));
    dx[X_x1] = d_sub(d_mulc(d_mul(damping, x[X_x1]), p[P_mu]), x[X_x0]);
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)z; (void)u; (void)y; /* both outputs are states */
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x; (void)z; (void)u;
}

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x; (void)z;
}

void model_event(const double *p, double t, double *x, double *z, const double *u, model_event_info *ev)
{
    (void)t; (void)x; (void)z; (void)u;
    const double nominal = p[P_mu] > 1.0 ? p[P_mu] : 1.0;
    if (ev->x_nominal[X_x1] != nominal) {
        ev->x_nominal[X_x1] = nominal;
        ev->nominals_changed = 1;
    }
}
