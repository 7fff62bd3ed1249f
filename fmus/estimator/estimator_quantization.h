/*
 * estimator_quantization.h - the estimator's state layout and its model of the encoders' quantization error
 * (docs/sensing.md, "Quantization" and "The counts per step"; the NumPy reference is cdpr_cosim/model/estimator.py).
 *
 * The reading's error q round(L / q) - L = -(q / pi) sum_k (-1)^(k+1) sin(2 pi k L / q) / k: harmonic k is the
 * first component of a phasor that a length change dL turns by 2 pi k dL / q; with its phase unknown each
 * component has the variance q^2 / (2 pi^2 k^2). The filter carries K <= NH harmonics as phasors and the rest of
 * the error, 1 - (6 / pi^2) sum_k<=K 1 / k^2 of q^2 / 12, in the Markov state e_q (cdpr_estimator.c).
 */
#ifndef ESTIMATOR_QUANTIZATION_H
#define ESTIMATOR_QUANTIZATION_H

#include "cdpr_model.h"

/* the state s (NS): pose, rates (12), gyro bias (3), e_q (N, from NQ), the phasors (from NP: encoder i's harmonic
 * k = 1..NH at NP + 2 (i NH + k - 1), 2 states each) */
#define N CDPR_NCABLES
#define NQ 15
#define NH 1
#define NP (NQ + N)
#define NS (NP + 2 * NH * N)
#define PI 3.14159265358979323846

/* e_q's share of q^2 / 12 with K harmonics carried (1 exactly for K = 0) */
double estimator_rest_share(int K);

/* the variance of each component of harmonic k's phasor [m^2] (q the quantum [m]) */
double estimator_phasor_variance(double q, int k);

/* the reading errors of the state s (N) [m]: e_q plus the first components of the K phasors */
void estimator_reading_errors(const double s[NS], int K, double eq[N]);

/* the filter's variance of each reading's length change over a step of h [s] (N) [m^2]: h^2 kappa_i^2 j_i P_vv
 * j_i^T, j_i = dL_i / dX by forward differences (1e-7) at s, P_vv the rates' block of P (NS x NS, row-major) */
void estimator_turn_variance(const CdprParams *p, const double s[NS], const double *P, const double kappa[N],
                             double h, double var[N]);

/* the K phasors' turn over a step: harmonic k of encoder i by omega = 2 pi k dr_i / q (dr the change of the
 * length read (N) [m]) times rho = exp(-diffusion (2 pi k / q)^2 var_i / 2): sp's phasors (from their values
 * there), their block of F (rho R(omega)) and rho per encoder and harmonic */
void estimator_turn_phasors(double q, int K, double diffusion, const double dr[N], const double var[N],
                            double sp[NS], double F[NS][NS], double rho[N][NH]);

/* each phasor's mean within its circle, of radius q / (pi k) (after a large innovation, where its turn would
 * amplify any error by 2 pi / q) */
void estimator_keep_in_circle(double q, int K, double s[NS]);

#endif
