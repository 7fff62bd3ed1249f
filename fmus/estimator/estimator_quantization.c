/*
 * estimator_quantization.c - the estimator's model of the encoders' quantization error: see
 * estimator_quantization.h.
 */
#include "estimator_quantization.h"

#include <math.h>
#include <string.h>

double estimator_rest_share(int K)
{
    double sum = 0.0;
    int k;
    if (K == 0) return 1.0;
    for (k = 1; k <= K; k++) sum += 1.0 / (double)(k * k);
    return 1.0 - 6.0 / (PI * PI) * sum;
}

double estimator_phasor_variance(double q, int k) { return q * q / (2.0 * PI * PI * (double)(k * k)); }

void estimator_reading_errors(const double s[NS], int K, double eq[N])
{
    int i, k;
    for (i = 0; i < N; i++) {
        double e = s[NQ + i];
        for (k = 0; k < K; k++) e += s[NP + 2 * (i * NH + k)];
        eq[i] = e;
    }
}

void estimator_turn_variance(const CdprParams *p, const double s[NS], const double *P, const double kappa[N],
                             double h, double var[N])
{
    double J[N][6], L0[N], Lx[N], x[6];
    int i, j, k;
    cdpr_cable_lengths(p, s, L0);
    for (j = 0; j < 6; j++) {
        memcpy(x, s, sizeof x);
        x[j] += 1e-7;
        cdpr_cable_lengths(p, x, Lx);
        for (i = 0; i < N; i++) J[i][j] = (Lx[i] - L0[i]) / 1e-7;
    }
    for (i = 0; i < N; i++) {
        double t = 0.0;
        for (j = 0; j < 6; j++)
            for (k = 0; k < 6; k++) t += J[i][j] * P[(6 + j) * NS + 6 + k] * J[i][k];
        var[i] = h * h * t * kappa[i] * kappa[i];
    }
}

void estimator_turn_phasors(double q, int K, double diffusion, const double dr[N], const double var[N],
                            double sp[NS], double F[NS][NS], double rho[N][NH])
{
    int i, k;
    for (i = 0; i < N; i++)
        for (k = 0; k < K; k++) {
            int a = NP + 2 * (i * NH + k);
            double g = 2.0 * PI * (double)(k + 1) / q, w = g * dr[i], c = cos(w), sn = sin(w), m = sp[a], n = sp[a + 1];
            rho[i][k] = exp(-0.5 * g * g * var[i] * diffusion);
            F[a][a] = F[a + 1][a + 1] = rho[i][k] * c;
            F[a][a + 1] = rho[i][k] * sn;
            F[a + 1][a] = -rho[i][k] * sn;
            sp[a] = F[a][a] * m + F[a][a + 1] * n;
            sp[a + 1] = F[a + 1][a] * m + F[a + 1][a + 1] * n;
        }
}

void estimator_keep_in_circle(double q, int K, double s[NS])
{
    int i, k;
    for (i = 0; i < N; i++)
        for (k = 0; k < K; k++) {
            int a = NP + 2 * (i * NH + k);
            double r = sqrt(s[a] * s[a] + s[a + 1] * s[a + 1]), amp = q / (PI * (k + 1));
            if (r > amp) {
                s[a] *= amp / r;
                s[a + 1] *= amp / r;
            }
        }
}
