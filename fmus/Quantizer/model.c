/*
 * Quantizer - tau der(y) = u - y; level L = round(y / q), held in z and changed
 * only at events, one level per pass of the event iteration (a pass that
 * moved L sets newDiscreteStatesNeeded, so a jump of y, e.g. a start value or
 * fmi2SetContinuousStates in event mode, takes several passes).  Event indicators: g0 = y - (L - 1/2) q (lower boundary),
 * g1 = (L + 1/2) q - y (upper boundary), both >= 0 between events.  The event
 * hook moves L until both are back in range, using the same expressions as
 * the indicators (so it agrees with them to the last bit and is idempotent);
 * exactly on a boundary the sign of der(y) decides.  A root finder that stops
 * just short of a boundary leaves L unchanged and the crossing fires again
 * right after.
 */
#include "model_api.h"

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t; (void)z;
    dx[X_y] = d_mulc(d_sub(u[U_u], x[X_y]), 1.0 / p[P_tau]);
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)t; (void)x; (void)u;
    y[Y_level] = d_const(z[Z_L]);
    y[Y_yq] = d_const(z[Z_L] * p[P_q]);
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x; (void)z; (void)u; /* no time events */
}

static double lower(const double *p, double L) { return (L - 0.5) * p[P_q]; }
static double upper(const double *p, double L) { return (L + 0.5) * p[P_q]; }

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x;
    z[Z_L] = 0.0; /* the event iteration at the end of initialisation moves it to round(y0 / q) */
}

void model_event_indicators(const double *p, double t, const double *x, const double *z, const double *u,
                            double *g)
{
    (void)t; (void)u;
    g[0] = x[X_y] - lower(p, z[Z_L]);
    g[1] = upper(p, z[Z_L]) - x[X_y];
}

void model_event(const double *p, double t, double *x, double *z, const double *u, model_event_info *ev)
{
    (void)t;
    /* exactly on a boundary (a root finder may stop there) the direction of motion
       decides: otherwise a falling y that stopped at g = 0 would never cross again */
    const double dy = (u[U_u] - x[X_y]) / p[P_tau];
    const double up = upper(p, z[Z_L]) - x[X_y], lo = x[X_y] - lower(p, z[Z_L]);
    /* one level per pass; ask for another pass after a move (event iteration) */
    if (up < 0.0 || (up == 0.0 && dy > 0.0)) {
        z[Z_L] += 1.0;
        ev->again = 1;
    } else if (lo < 0.0 || (lo == 0.0 && dy < 0.0)) {
        z[Z_L] -= 1.0;
        ev->again = 1;
    }
}
