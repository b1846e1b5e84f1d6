/*
 * ChasingCarsZelus - the chasing cars as zlscheck's Zelus port computes them
 * (zlscheck arch/arch20/models/cc/cc_d.zls, the model zlscheck's ARCH-COMP 2020
 * CC figures were measured on), as a discrete-time FMU: no continuous states,
 * a sample every 0.01 s.  fmus/ChasingCars is the official semantics; this
 * model exists so that the port's anchors can be compared like for like
 * (README.md).
 *
 * The port, step k (t_k = k 0.01), from (y_k, v_k, mode_k) and the inputs read
 * at t_k:
 *   output of step k:  y_k
 *   y_{k+1} = y_k + h_k dy(y_k, v_k, mode_k),  v_{k+1} = v_k + h_k dv(...)
 *   mode_{k+1} = the guard of mode_k on the gap of y_k (next step: a weak
 *                transition), in the chart's order
 *   h_0 = 0 (tstep = t - pre t, with pre t = t at the first instant), h_k = 0.01
 * The flows and guards are those of fmus/ChasingCars (numbers from
 * fmus/data/cars.json).
 *
 * As an FMU: the sample at t_k shows y_k, and it must already hold the step
 * from t_{k-1}, which the inputs of t_{k-1} drive.  So each sample first takes
 * the step from the state of the last sample with the inputs and step length
 * kept then (u1_prev, u2_prev, h_prev), then keeps this sample's inputs for the
 * next one.  The first sample (t = 0, at the end of initialisation) takes no
 * step.  Outputs depend on no input at the same instant (dependencies: none).
 */
#include "model_api.h"

#define NCARS 5
#define NFOLLOW 4

static const int P[NCARS] = {Z_p1, Z_p2, Z_p3, Z_p4, Z_p5};
static const int V[NCARS] = {Z_v1, Z_v2, Z_v3, Z_v4, Z_v5};
static const int M[NFOLLOW] = {Z_m2, Z_m3, Z_m4, Z_m5};
static const int Y[NCARS] = {Y_y1, Y_y2, Y_y3, Y_y4, Y_y5};

void model_derivatives(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *dx)
{
    (void)p; (void)t; (void)x; (void)z; (void)u; (void)dx; /* no continuous states */
}

void model_outputs(const double *p, dual t, const dual *x, const double *z, const dual *u, dual *y)
{
    (void)p; (void)t; (void)x; (void)u;
    for (int i = 0; i < NCARS; i++) y[Y[i]] = d_const(z[P[i]]);
}

/* the mode after `mode` at gap d: the first guard in the chart's order, or none */
static double next_mode(double mode, double d)
{
    if (mode == Mode_Chasing)
        return d <= CARS_guard_m_chasing_to_keeping ? Mode_Keeping : mode;
    if (mode == Mode_Braking)
        return d >= CARS_guard_m_braking_to_chasing ? Mode_Chasing : mode;
    if (d >= CARS_guard_m_keeping_to_chasing) return Mode_Chasing;
    if (d <= CARS_guard_m_keeping_to_braking) return Mode_Braking;
    return mode;
}

void model_update(const double *p, double t, const double *x, double *z, const double *u)
{
    (void)p; (void)t; (void)x;
    if (z[Z_samples] > 0.0) {
        const double h = z[Z_h_prev];
        double y[NCARS], v[NCARS], dy[NCARS], dv[NCARS], next[NFOLLOW];
        for (int i = 0; i < NCARS; i++) {
            y[i] = z[P[i]];
            v[i] = z[V[i]];
        }
        dv[0] = -z[Z_u1_prev] - z[Z_u2_prev] * v[0];
        dy[0] = v[0];
        for (int k = 0; k < NFOLLOW; k++) {
            const double mode = z[M[k]], vf = v[k + 1];
            dv[k + 1] = mode == Mode_Chasing ? 1.0 : mode == Mode_Keeping ? 0.0 : -vf;
            dy[k + 1] = mode == Mode_Keeping ? vf : -vf;
            next[k] = next_mode(mode, y[k + 1] - y[k]);
        }
        for (int i = 0; i < NCARS; i++) {
            z[P[i]] = y[i] + h * dy[i];
            z[V[i]] = v[i] + h * dv[i];
        }
        for (int k = 0; k < NFOLLOW; k++) z[M[k]] = next[k];
        z[Z_h_prev] = MODEL_SAMPLE_PERIOD;
    }
    z[Z_u1_prev] = u[U_u1];
    z[Z_u2_prev] = u[U_u2];
    z[Z_samples] += 1.0;
}

void model_initialize(const double *p, double *x, double *z)
{
    (void)p; (void)x;
    for (int i = 0; i < NCARS; i++) {
        z[P[i]] = CARS_initial_y_m[i];
        z[V[i]] = CARS_initial_v_m_per_s[i];
    }
    for (int k = 0; k < NFOLLOW; k++) z[M[k]] = Mode_Keeping;
    z[Z_u1_prev] = z[Z_u2_prev] = z[Z_h_prev] = z[Z_samples] = 0.0;
}
