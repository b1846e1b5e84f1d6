/*
 * BouncingBall - a ball under gravity and an upward input force F:
 *   flying:   der(h) = v,  der(v) = F/m - g
 *   resting:  der(h) = 0,  der(v) = 0          (h = v = 0, while F <= m g)
 * Events (model_event, idempotent: decided from the current values only):
 *   impact   h <= H_TOL and v < 0 while flying: v := -e v, h := max(h, 0),
 *            bounce_count += 1; if the rebound speed e|v| < v_rest and F < m g
 *            the ball comes to rest instead (h := 0, v := 0, on_floor := 1),
 *            which ends the bounce sequence after finitely many bounces.
 *   lift-off F > m g while resting: on_floor := 0 (the ball accelerates up).
 * Event indicators: g0 = h while flying (1 while resting),
 *                   g1 = F - m g while resting (-1 while flying).
 */
#include "model_api.h"

#define H_TOL 1e-9 /* an impact is at most this far above the floor (root finders stop near it) */

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t;
    if (z[Z_on_floor] != 0.0) {
        dx[X_h] = d_const(0.0);
        dx[X_v] = d_const(0.0);
        return;
    }
    dx[X_h] = x[X_v];
    dx[X_v] = d_addc(d_mulc(u[U_F], 1.0 / p[P_m]), -p[P_g]);
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)u; /* h and v are the states (pre-filled) */
    y[Y_bounces] = d_const(z[Z_bounce_count]);
    y[Y_resting] = d_const(z[Z_on_floor]);
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x; (void)z; (void)u; /* no time events */
}

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x;
    z[Z_bounce_count] = 0.0;
    z[Z_on_floor] = 0.0;
}

void model_event_indicators(const double *p, double t, const double *x, const double *z, const double *u,
                            double *g)
{
    (void)t;
    const int resting = z[Z_on_floor] != 0.0;
    g[0] = resting ? 1.0 : x[X_h];
    g[1] = resting ? u[U_F] - p[P_m] * p[P_g] : -1.0;
}

void model_event(const double *p, double t, double *x, double *z, const double *u, model_event_info *ev)
{
    (void)t;
    const double weight = p[P_m] * p[P_g];
    if (z[Z_on_floor] != 0.0) {
        if (u[U_F] > weight) z[Z_on_floor] = 0.0; /* lift-off from h = v = 0 */
        return;
    }
    if (x[X_h] <= H_TOL && x[X_v] < 0.0) {
        const double rebound = -p[P_e] * x[X_v];
        if (rebound < p[P_v_rest] && u[U_F] < weight) {
            x[X_h] = 0.0;
            x[X_v] = 0.0;
            z[Z_on_floor] = 1.0;
        } else {
            x[X_v] = rebound;
            if (x[X_h] < 0.0) x[X_h] = 0.0;
            z[Z_bounce_count] += 1.0;
        }
        ev->x_changed = 1;
    }
}
