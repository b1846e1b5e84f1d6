/*
 * Terminator - der(L) = q_in - k sqrt(max(L, 0)).  Event indicator L_max - L;
 * at L >= L_max the event hook sets overflowed and asks to terminate.  With
 * q_in = 1 and k = 0.5 the level tends to 4 and overflows at L_max = 2; with
 * q_in <= k sqrt(L_max) ~ 0.707 it never does.
 */
#include <math.h>
#include "model_api.h"

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t; (void)z;
    dual outflow = x[X_L].v > 0.0 ? d_mulc(d_sqrt(x[X_L]), p[P_k]) : d_const(0.0);
    dx[X_L] = d_sub(u[U_q_in], outflow);
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)u;
    y[Y_overflow] = d_const(z[Z_overflowed]);
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x; (void)z; (void)u;
}

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x;
    z[Z_overflowed] = 0.0;
}

void model_event_indicators(const double *p, double t, const double *x, const double *z, const double *u,
                            double *g)
{
    (void)t; (void)z; (void)u;
    g[0] = p[P_L_max] - x[X_L];
}

void model_event(const double *p, double t, double *x, double *z, const double *u, model_event_info *ev)
{
    (void)t; (void)u;
    if (x[X_L] >= p[P_L_max] && !ev->initial) {
        z[Z_overflowed] = 1.0;
        ev->terminate = 1;
    }
}
