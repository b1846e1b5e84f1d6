/*
 * Thermostat - C der(T) = P*relay - k (T - T_amb), with a relay with hysteresis:
 *   relay off and T <= T_low   -> on        relay on and T >= T_high -> off
 * The event indicator is the distance to the next switching threshold
 * (T - T_low while off, T_high - T while on), so it is > 0 between events and
 * a switch moves it far from 0 (no chattering).  The initial relay state is
 * decided at initialisation by the same rule (T0 < T_low: on; otherwise off).
 */
#include "model_api.h"

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t;
    dual loss = d_mulc(d_sub(x[X_T], u[U_T_amb]), p[P_k]);
    dx[X_T] = d_mulc(d_addc(d_neg(loss), p[P_P] * z[Z_relay]), 1.0 / p[P_C]);
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)u;
    y[Y_heater_on] = d_const(z[Z_relay]);
    y[Y_switchings] = d_const(z[Z_count]);
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x; (void)z; (void)u; /* no time events */
}

void model_initialize(const double *p, double *x, double *z)
{
    z[Z_relay] = x[X_T] < p[P_T_low] ? 1.0 : 0.0;
    z[Z_count] = 0.0;
}

void model_event_indicators(const double *p, double t, const double *x, const double *z, const double *u,
                            double *g)
{
    (void)t; (void)u;
    g[0] = z[Z_relay] != 0.0 ? p[P_T_high] - x[X_T] : x[X_T] - p[P_T_low];
}

void model_event(const double *p, double t, double *x, double *z, const double *u, model_event_info *ev)
{
    (void)t; (void)u; (void)ev;
    if (z[Z_relay] == 0.0 && x[X_T] <= p[P_T_low]) {
        z[Z_relay] = 1.0;
        z[Z_count] += 1.0;
    } else if (z[Z_relay] != 0.0 && x[X_T] >= p[P_T_high]) {
        z[Z_relay] = 0.0;
        z[Z_count] += 1.0;
    }
}
