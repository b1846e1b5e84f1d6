/*
 * DiscreteController - dx/dt = -a x + b uh + d, uh held between samples t_k = k 0.1.
 * At every window-th sample (time event; model_update):
 *   e = r - x(t_k); if !enable: uh = 0, integ = 0
 *   else K = Kp * gain_mode; PI: integ += Ts e, uh = K e + Ki integ;  P: uh = K e
 *   uh is clipped to [-u_max, u_max] (saturated = clipped).
 * The set point r has variability "discrete": the runtime accepts it only in
 * initialisation / event mode (ME) or at a communication point (CS), and it
 * acts only through the sampled update: a change between samples takes
 * effect at the next sample.
 */
#include "model_api.h"

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)t;
    dx[X_x] = d_add(d_addc(d_mulc(x[X_x], -p[P_a]), p[P_b] * z[Z_u_held]), u[U_d]);
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)u;
    y[Y_uh] = d_const(z[Z_u_held]);
    y[Y_saturated] = d_const(z[Z_sat]);
    y[Y_samples] = d_const(z[Z_k]);
    y[Y_law] = d_const(z[Z_law_used]);
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)t;
    const long k = (long)z[Z_k];
    z[Z_k] = (double)(k + 1);
    const long window = p[P_window] >= 1 ? (long)p[P_window] : 1;
    if (k % window != 0) return;
    if (u[U_enable] == 0.0) {
        z[Z_integ] = 0.0;
        z[Z_u_held] = 0.0;
        z[Z_sat] = 0.0;
        return;
    }
    const int law = u[U_law_in] == ControlLaw_P || u[U_law_in] == ControlLaw_PI ? (int)u[U_law_in]
                                                                             : (int)p[P_default_law];
    const double e = u[U_r] - x[X_x], K = p[P_Kp] * u[U_gain_mode];
    double uh = K * e;
    if (law == ControlLaw_PI) {
        z[Z_integ] += MODEL_SAMPLE_PERIOD * e;
        uh += p[P_Ki] * z[Z_integ];
    }
    z[Z_sat] = uh > p[P_u_max] || uh < -p[P_u_max] ? 1.0 : 0.0;
    z[Z_u_held] = uh > p[P_u_max] ? p[P_u_max] : uh < -p[P_u_max] ? -p[P_u_max] : uh;
    z[Z_law_used] = law;
}

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x;
    z[Z_integ] = z[Z_u_held] = z[Z_sat] = z[Z_k] = 0.0;
    z[Z_law_used] = p[P_default_law];
}
