/* A plain C99 implementation of the SMC-TD law (37) with the weighted allocation and the
   hard saturation (docs/model.md sections 4-5), checked against the golden vectors of a
   header written by `wmr export --format c` (wmr_jax.export.to_c_header).

   Build and run:  cc -std=c99 -O2 -I DIR examples/smctd_check.c -lm && ./a.out
   where DIR holds the exported header as wmr_gains.h. Prints the largest torque
   difference and exits 0 when it is below 1e-9 N m (plus 1e-9 relative). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "wmr_gains.h"

/* Columns g1, g2 of G(q) = S(q) (S^T M_hat S)^-1 for the nominal model. */
static void input_map(double phi, double g1[5], double g2[5])
{
    const double m = WMR_NOMINAL_M, K = WMR_NOMINAL_K, I = WMR_NOMINAL_I;
    const double Iw = WMR_NOMINAL_IW, d = WMR_NOMINAL_D, b = WMR_NOMINAL_B;
    const double r = WMR_NOMINAL_R, Ky = WMR_NOMINAL_K_Y;
    const double J = I + m * d * d - 2.0 * K * d;          /* yaw inertia about the axle */
    const double ar = 0.5 * r, al = 0.5 * r, br = r / b, bl = -r / b;
    const double h11 = m * ar * ar + 2.0 * Ky * ar * br + J * br * br + Iw;
    const double h22 = m * al * al + 2.0 * Ky * al * bl + J * bl * bl + Iw;
    const double h12 = m * ar * al + Ky * (ar * bl + br * al) + J * br * bl;
    const double det = h11 * h22 - h12 * h12;
    const double i11 = h22 / det, i12 = -h12 / det, i22 = h11 / det;
    const double s = sin(phi), c = cos(phi), k = d / b;
    const double S1[5] = {r * (0.5 * c - k * s), r * (0.5 * s + k * c), r / b, 1.0, 0.0};
    const double S2[5] = {r * (0.5 * c + k * s), r * (0.5 * s - k * c), -r / b, 0.0, 1.0};
    for (int i = 0; i < 5; i++) {
        g1[i] = S1[i] * i11 + S2[i] * i12;
        g2[i] = S1[i] * i12 + S2[i] * i22;
    }
}

static double sat_hard(double x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }

/* One step of (37): tau = tau_prev + argmin_dtau sum_i w_i (G dtau - (a* - qdd_est))_i^2. */
static void smctd_step(const double q[5], const double qd[5], const double qd_prev[5],
                       const double tau_prev[2], const double rq[5], const double rqd[5],
                       const double rqdd[5], double tau[2])
{
    double g1[5], g2[5], a11 = 0, a12 = 0, a22 = 0, b1 = 0, b2 = 0;
    input_map(q[2], g1, g2);
    for (int i = 0; i < 5; i++) {
        double e = q[i] - rq[i];
        if (i == 2) e = atan2(sin(e), cos(e));                /* wrapped heading error */
        const double ed = qd[i] - rqd[i];
        const double s = ed + WMR_LAM[i] * e;                 /* (20) */
        const double a = rqdd[i] - WMR_LAM[i] * ed - WMR_PSI[i] * sat_hard(s / WMR_EPS[i]);
        const double target = a - (qd[i] - qd_prev[i]) / WMR_TD;  /* a* - qdd(t - td) */
        a11 += WMR_W[i] * g1[i] * g1[i];
        a12 += WMR_W[i] * g1[i] * g2[i];
        a22 += WMR_W[i] * g2[i] * g2[i];
        b1 += WMR_W[i] * g1[i] * target;
        b2 += WMR_W[i] * g2[i] * target;
    }
    const double det = a11 * a22 - a12 * a12;
    tau[0] = tau_prev[0] + (a22 * b1 - a12 * b2) / det;
    tau[1] = tau_prev[1] + (a11 * b2 - a12 * b1) / det;
}

int main(void)
{
    if (strcmp(WMR_CONTROLLER, "smctd") || strcmp(WMR_SAT, "hard")
        || strcmp(WMR_ALLOC, "weighted")) {
        fprintf(stderr, "this check implements smctd/hard/weighted, the header has %s/%s/%s\n",
                WMR_CONTROLLER, WMR_SAT, WMR_ALLOC);
        return 2;
    }
    double qd_prev[5], worst = 0.0;
    memcpy(qd_prev, WMR_GOLDEN_INIT_QD, sizeof qd_prev);
    for (int k = 0; k < WMR_N_GOLDEN; k++) {
        double tau[2];
        smctd_step(WMR_GOLDEN_Q[k], WMR_GOLDEN_QD[k], qd_prev, WMR_GOLDEN_TAU_PREV[k],
                   WMR_GOLDEN_REF_Q[k], WMR_GOLDEN_REF_QD[k], WMR_GOLDEN_REF_QDD[k], tau);
        for (int j = 0; j < 2; j++) {
            const double err = fabs(tau[j] - WMR_GOLDEN_TAU[k][j]);
            const double tol = 1e-9 + 1e-9 * fabs(WMR_GOLDEN_TAU[k][j]);
            if (err / tol > worst) worst = err / tol;
            printf("step %d tau[%d] = %.17g (golden %.17g)\n", k, j, tau[j], WMR_GOLDEN_TAU[k][j]);
        }
        memcpy(qd_prev, WMR_GOLDEN_QD[k], sizeof qd_prev);
    }
    printf("lam[0] = %.17g, td = %.17g\n", WMR_LAM[0], WMR_TD);
    printf("worst error / tolerance = %.3g\n", worst);
    return worst < 1.0 ? 0 : 1;
}
