/* The stochastic EnKF analysis in whitened coordinates, as estimator_fmu/filters.py (EnKF.analysis
 * with Perturbations.OBSERVATION, diagonal Σ_y): sEnKF (d × d Cholesky) or ES-EnKF (M × M), NaN
 * components dropped, the prior inflation (none, the EnKF-N of enkf_n.py, the innovation-based ρ²),
 * multiplicative inflation of the analysis anomalies; the innovation gate (filters.gate); and the
 * observability Gramian's effective rank (estimator_fmu/observability.py: analyse(...).r_state on
 * the sensors used). */
#include <math.h>
#include <string.h>

#include "lgn.h"

/* L Lᵀ = A (p × p, lower part used, L overwrites it). 0 on success. */
static int cholesky(int p, double *A) {
    for (int j = 0; j < p; ++j) {
        double s = A[j * p + j];
        for (int k = 0; k < j; ++k) s -= A[j * p + k] * A[j * p + k];
        if (!(s > 0.0) || !isfinite(s)) return LGN_ERR_SINGULAR;
        double l = sqrt(s);
        A[j * p + j] = l;
        for (int i = j + 1; i < p; ++i) {
            double t = A[i * p + j];
            for (int k = 0; k < j; ++k) t -= A[i * p + k] * A[j * p + k];
            A[i * p + j] = t / l;
        }
    }
    return LGN_OK;
}

/* B (p × q) ← (L Lᵀ)⁻¹ B. */
static void cho_solve(int p, const double *L, int q, double *B) {
    for (int i = 0; i < p; ++i) { /* L Z = B */
        for (int k = 0; k < i; ++k) {
            double l = L[i * p + k];
            for (int c = 0; c < q; ++c) B[i * q + c] -= l * B[k * q + c];
        }
        double d = L[i * p + i];
        for (int c = 0; c < q; ++c) B[i * q + c] /= d;
    }
    for (int i = p - 1; i >= 0; --i) { /* Lᵀ X = Z */
        for (int k = i + 1; k < p; ++k) {
            double l = L[k * p + i];
            for (int c = 0; c < q; ++c) B[i * q + c] -= l * B[k * q + c];
        }
        double d = L[i * p + i];
        for (int c = 0; c < q; ++c) B[i * q + c] /= d;
    }
}

/* C (a × b) = Aᵀ B with A (m × a), B (m × b) row-major. */
static void atb(int m, int a, int b, const double *A, const double *B, double *C) {
    memset(C, 0, sizeof(double) * (size_t)a * (size_t)b);
    for (int r = 0; r < m; ++r)
        for (int i = 0; i < a; ++i) {
            double x = A[(size_t)r * a + i];
            for (int j = 0; j < b; ++j) C[(size_t)i * b + j] += x * B[(size_t)r * b + j];
        }
}

/* C (m × q) = A (m × p) B (p × q). */
static void ab(int m, int p, int q, const double *A, const double *B, double *C) {
    for (int i = 0; i < m; ++i) {
        double *c = C + (size_t)i * q;
        for (int j = 0; j < q; ++j) c[j] = 0.0;
        for (int k = 0; k < p; ++k) {
            double x = A[(size_t)i * p + k];
            const double *b = B + (size_t)k * q;
            for (int j = 0; j < q; ++j) c[j] += x * b[j];
        }
    }
}

size_t lgn_analysis_work(int M, int n, int d) {
    size_t m = (size_t)M, nn = (size_t)n, dd = (size_t)d;
    size_t senkf = dd * dd + dd * nn, es = 2 * m * m + m * nn;
    size_t enkfn = 5 * m + 2 * m * nn + 2 * dd * dd + dd + 2 * dd * nn;
    size_t rest = senkf > es ? senkf : es;
    rest = rest > enkfn ? rest : enkfn;
    return 2 * m * nn + 3 * m * dd + dd + nn + rest;
}

int lgn_gate(int M, int d, const double *Y, const double *y, const double *R, double threshold, int *bad) {
    int nb = 0;
    for (int j = 0; j < d; ++j) {
        bad[j] = 0;
        if (isnan(y[j])) continue;
        double mu = 0.0, q = 0.0;
        for (int i = 0; i < M; ++i) mu += Y[(size_t)i * d + j];
        mu /= M;
        for (int i = 0; i < M; ++i) {
            double e = Y[(size_t)i * d + j] - mu;
            q += e * e;
        }
        double z = fabs(y[j] - mu) / sqrt(q / (M - 1) + R[j]);
        if (!isfinite(z) || (threshold > 0 && z > threshold)) bad[j] = 1, ++nb;
    }
    return nb;
}

/* Column means of X (M, p). */
static void col_mean(int M, int p, const double *X, double *mu) {
    for (int a = 0; a < p; ++a) mu[a] = 0.0;
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < p; ++a) mu[a] += X[(size_t)i * p + a];
    for (int a = 0; a < p; ++a) mu[a] /= M;
}

/* X ← mean + factor (X − mean) (filters.inflate; the identity for factor 1). */
static void inflate(int M, int p, double *X, double factor, double *mu) {
    if (factor == 1.0) return;
    col_mean(M, p, X, mu);
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < p; ++a) X[(size_t)i * p + a] = mu[a] + factor * (X[(size_t)i * p + a] - mu[a]);
}

/* One update of the innovation-based prior inflation rho^2 (filters.innovation_inflation):
 * dy (d) = W (y − ȳ), Bm (M, d) whitened scaled anomalies, v_b the variance allowed per cycle. */
static double innovation_rho2(double rho2_b, int M, int d, const double *dy, const double *Bm, double v_b) {
    double tr = 0.0, dd = 0.0;
    for (size_t i = 0; i < (size_t)M * d; ++i) tr += Bm[i] * Bm[i];
    if (!(tr > 0 && isfinite(tr))) return rho2_b;
    for (int j = 0; j < d; ++j) dd += dy[j] * dy[j];
    double rho2_o = (dd - d) / tr, g = (rho2_b * tr + d) / tr;
    double v_o = (2.0 / d) * (g * g);
    double rho2 = (v_o * rho2_b + v_b * rho2_o) / (v_o + v_b);
    return rho2 < 1.0 ? 1.0 : rho2 > 1e4 ? 1e4 : rho2;
}

/* The EnKF-N's reduced form: G = Bm Bmᵀ (M × M) has the nonzero eigenvalues s_i of C = BmᵀBm
 * (d × d, C = Uᵀ diag(s) U, rows of U its eigenvectors) with the eigenvectors Bm u_i/√s_i, so any
 * V f(Λ) Vᵀ x = f(0) x + Bm Uᵀ diag(c) U Bmᵀ x with c_i = (f(s_i) − f(0))/s_i: O(M d) per product,
 * no M × M eigensolver. apply: x (M) → out (M) for the coefficients c (d), t: 2d scratch. */
static void apply_g(int M, int d, const double *Bm, const double *U, const double *c, double f0, const double *x,
                    double *out, double *t) {
    double *u = t, *v = t + d;
    for (int j = 0; j < d; ++j) u[j] = 0.0;
    for (int i = 0; i < M; ++i)
        for (int j = 0; j < d; ++j) u[j] += Bm[(size_t)i * d + j] * x[i];
    for (int k = 0; k < d; ++k) {
        double s = 0.0;
        for (int j = 0; j < d; ++j) s += U[k * d + j] * u[j];
        v[k] = c[k] * s;
    }
    for (int j = 0; j < d; ++j) {
        double s = 0.0;
        for (int k = 0; k < d; ++k) s += U[k * d + j] * v[k];
        u[j] = s;
    }
    for (int i = 0; i < M; ++i) {
        double s = 0.0;
        for (int j = 0; j < d; ++j) s += Bm[(size_t)i * d + j] * u[j];
        out[i] = f0 * x[i] + s;
    }
}

static double norm(int p, const double *x) {
    double s = 0.0;
    for (int i = 0; i < p; ++i) s += x[i] * x[i];
    return sqrt(s);
}

/* EnKF-N analysis (estimator_fmu/enkf_n.py, enkf_n_update with the primal estimate of l, x_N = 1):
 * Ea ← E + ΔE from Af (M, n), whitened Bm (M, d), dy (d). Returns l (NaN if it failed). */
static double enkf_n(int M, int n, int d, const double *Af, const double *Bm, const double *dy, double *Ea,
                     double *work) {
    double N1 = M - 1.0, xN = 1.0;
    double *g = work, *w = g + M, *J = w + M, *dx = J + M, *tmp = dx + M, *Al = tmp + M, *TA = Al + (size_t)M * n,
           *C = TA + (size_t)M * n, *U = C + d * d, *s = U + d * d, *X = s + d, *X2 = X + (size_t)d * n;
    double c[64], t[128];
    atb(M, d, d, Bm, Bm, C);
    lgn_symeig(d, C, s, U);
    double smax = 0.0;
    for (int k = 0; k < d; ++k) {
        if (s[k] < 0) s[k] = 0.0;
        if (s[k] > smax) smax = s[k];
    }
    int r = 0; /* the nonzero eigenvalues; the others are G's zeros */
    double ikh = 0.0;
    for (int k = 0; k < d; ++k)
        if (s[k] > 1e-12 * smax && s[k] > 0) ++r, ikh += 1.0 / (1.0 + s[k]);
        else s[k] = 0.0;
    ikh = (ikh + (M - r)) / M; /* mean of 1/(1 + λ) over G's M eigenvalues */
    double eN = (M + 1.0) / M, cL = M / N1;
    double mc = sqrt(pow(eN / cL, ikh));
    eN = xN * eN / mc;
    cL = xN * cL * mc;
    /* primal: Newton on the weights w (M) */
    double sq = sqrt(N1);
    for (int i = 0; i < M; ++i) {
        double v = 0.0;
        for (int j = 0; j < d; ++j) v += Bm[(size_t)i * d + j] * dy[j];
        g[i] = v; /* Bm dy */
        w[i] = 0.0;
    }
    double zeta = N1 * cL / eN, ndx = INFINITY;
    for (int i = 0; i < M; ++i) J[i] = -(sq * g[i]); /* J'(0) = −g0 */
    for (int it = 0; it < 100; ++it) {
        if (!(norm(M, J) > 1e-7 && ndx > 1e-4)) break;
        for (int k = 0; k < d; ++k) c[k] = s[k] > 0 ? -N1 / (zeta * (N1 * s[k] + zeta)) : 0.0;
        apply_g(M, d, Bm, U, c, 1.0 / zeta, J, dx, t);
        ndx = norm(M, dx);
        double ww = 0.0;
        for (int i = 0; i < M; ++i) w[i] -= dx[i], ww += w[i] * w[i];
        zeta = N1 * cL / (eN + ww);
        double bw[64]; /* J′(w) = −(g0 − Yw Ywᵀ w) + ζ w, Yw = √N1 Bm */
        for (int j = 0; j < d; ++j) bw[j] = 0.0;
        for (int i = 0; i < M; ++i)
            for (int j = 0; j < d; ++j) bw[j] += Bm[(size_t)i * d + j] * w[i];
        for (int i = 0; i < M; ++i) {
            double v = 0.0;
            for (int j = 0; j < d; ++j) v += Bm[(size_t)i * d + j] * bw[j];
            J[i] = -(sq * g[i] - N1 * v) + w[i] * zeta;
        }
    }
    double l = sqrt(N1 / zeta);
    if (!isfinite(l)) return NAN;
    /* the update of the inflated prior */
    double l2 = l * l;
    for (int k = 0; k < d; ++k) c[k] = s[k] > 0 ? -l2 / (1.0 + l2 * s[k]) : 0.0;
    apply_g(M, d, Bm, U, c, 1.0, g, tmp, t); /* V D Vᵀ Bm dy */
    for (int i = 0; i < M; ++i) w[i] = l * tmp[i] / sq;
    for (size_t i = 0; i < (size_t)M * n; ++i) Al[i] = l * sq * Af[i];
    for (int k = 0; k < d; ++k) {
        double q = sqrt(1.0 + l2 * s[k]);
        c[k] = s[k] > 0 ? -l2 / (q * (1.0 + q)) : 0.0; /* (1/q − 1)/s */
    }
    atb(M, d, n, Bm, Al, X); /* T Al = Al + Bm Uᵀ diag(c) U Bmᵀ Al */
    for (int k = 0; k < d; ++k)
        for (int a = 0; a < n; ++a) {
            double v = 0.0;
            for (int j = 0; j < d; ++j) v += U[k * d + j] * X[(size_t)j * n + a];
            X2[(size_t)k * n + a] = c[k] * v;
        }
    for (int j = 0; j < d; ++j)
        for (int a = 0; a < n; ++a) {
            double v = 0.0;
            for (int k = 0; k < d; ++k) v += U[k * d + j] * X2[(size_t)k * n + a];
            X[(size_t)j * n + a] = v;
        }
    ab(M, d, n, Bm, X, TA);
    double mu_inc[LGN_MAX_N] = {0};
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < n; ++a) mu_inc[a] += w[i] * Al[(size_t)i * n + a];
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < n; ++a) {
            size_t q = (size_t)i * n + a;
            Ea[q] += mu_inc[a] + (Al[q] + TA[q]) - sq * Af[q];
        }
    return l;
}

int lgn_analysis(int M, int n, int d, const double *E, const double *Y, const double *y, const double *R,
                 const double *Z, lgn_filter *f, double *Ea, int *d_used, int *variant_used, double *l_used,
                 double *work) {
    int idx[64], du = 0;
    *l_used = 1.0;
    if (M < 2 || n < 1 || n > LGN_MAX_N || d < 1 || d > 64 || !(f->inflation > 0.0)) return LGN_ERR_ARG;
    for (int j = 0; j < d; ++j)
        if (!isnan(y[j])) idx[du++] = j;
    *d_used = du;
    *variant_used = 0;
    if (Ea != E) memcpy(Ea, E, sizeof(double) * (size_t)M * n);
    if (!du) return LGN_OK;
    for (int j = 0; j < du; ++j)
        if (!(R[idx[j]] > 0.0)) return LGN_ERR_SINGULAR;
    for (int i = 0; i < M; ++i) /* the used components only (filters.py checks Y[:, idx]) */
        for (int j = 0; j < du; ++j)
            if (!isfinite(Y[(size_t)i * d + idx[j]])) return LGN_ERR_NONFINITE;
    int v = f->variant == LGN_AUTO ? (du <= M ? LGN_SENKF : LGN_ES_ENKF) : f->variant;
    *variant_used = v;
    double *Af = work, *Bm = Af + (size_t)M * n, *T = Bm + (size_t)M * du, *Yu = T + (size_t)M * du,
           *mu = Yu + (size_t)M * du, *muY = mu + n, *Eb = muY + du, *rest = Eb + (size_t)M * n;
    double s = 1.0 / sqrt((double)(M - 1)), W[64], Ws[64], dy[64];
    for (int j = 0; j < du; ++j) {
        W[j] = 1.0 / sqrt(R[idx[j]]);
        Ws[j] = W[j] * s;
    }
    for (int i = 0; i < M; ++i) /* the observed columns */
        for (int j = 0; j < du; ++j) Yu[(size_t)i * du + j] = Y[(size_t)i * d + idx[j]];
    if (f->adaptive == LGN_INFL_ENKF_N) { /* anomalies(E), whiten(anomalies(Y), W), W (y − ȳ) */
        col_mean(M, n, Ea, mu);
        col_mean(M, du, Yu, muY);
        for (int i = 0; i < M; ++i) {
            for (int a = 0; a < n; ++a) Af[(size_t)i * n + a] = (Ea[(size_t)i * n + a] - mu[a]) * s;
            for (int j = 0; j < du; ++j) Bm[(size_t)i * du + j] = ((Yu[(size_t)i * du + j] - muY[j]) * s) * W[j];
        }
        for (int j = 0; j < du; ++j) dy[j] = (y[idx[j]] - muY[j]) * W[j];
        double l = enkf_n(M, n, du, Af, Bm, dy, Ea, rest);
        if (!isfinite(l)) return LGN_ERR_NONFINITE;
        *l_used = l;
    } else {
        if (f->adaptive == LGN_INFL_INNOVATION) {
            col_mean(M, du, Yu, muY);
            for (int i = 0; i < M; ++i)
                for (int j = 0; j < du; ++j) Bm[(size_t)i * du + j] = ((Yu[(size_t)i * du + j] - muY[j]) * s) * W[j];
            for (int j = 0; j < du; ++j) dy[j] = (y[idx[j]] - muY[j]) * W[j];
            f->rho2 = innovation_rho2(f->rho2, M, du, dy, Bm, f->rho2_variance);
            double l = sqrt(f->rho2);
            *l_used = l;
            inflate(M, n, Ea, l, Eb);
            for (size_t i = 0; i < (size_t)M * du; ++i) /* Y by linearity: h not re-run */
                Yu[i] = muY[i % du] + l * (Yu[i] - muY[i % du]);
        }
        col_mean(M, n, Ea, mu);
        col_mean(M, du, Yu, muY);
        double zbar[64] = {0}, zs = 1.0;
        if (f->center) { /* Z ← (Z − mean) sqrt(M/(M−1)) */
            col_mean(M, du, Z, zbar);
            zs = sqrt(M / (M - 1.0));
        }
        for (int i = 0; i < M; ++i) {
            for (int a = 0; a < n; ++a) Af[(size_t)i * n + a] = (Ea[(size_t)i * n + a] - mu[a]) * s;
            for (int j = 0; j < du; ++j) {
                double yi = Yu[(size_t)i * du + j];
                Bm[(size_t)i * du + j] = (yi - muY[j]) * Ws[j];
                double z = f->center ? (Z[(size_t)i * du + j] - zbar[j]) * zs : Z[(size_t)i * du + j];
                T[(size_t)i * du + j] = (y[idx[j]] - yi) * W[j] - z;
            }
        }
        if (v == LGN_SENKF) { /* ΔE = T (BmᵀBm + I)⁻¹ Bmᵀ Af */
            double *S = rest, *X = S + (size_t)du * du;
            atb(M, du, du, Bm, Bm, S);
            for (int j = 0; j < du; ++j) S[j * du + j] += 1.0;
            if (cholesky(du, S)) return LGN_ERR_SINGULAR;
            atb(M, du, n, Bm, Af, X);
            cho_solve(du, S, n, X);
            for (int i = 0; i < M; ++i)
                for (int k = 0; k < du; ++k) {
                    double t = T[(size_t)i * du + k];
                    for (int a = 0; a < n; ++a) Ea[(size_t)i * n + a] += t * X[(size_t)k * n + a];
                }
        } else { /* ΔE = (T Bmᵀ)(I_M + Bm Bmᵀ)⁻¹ Af */
            double *G = rest, *TB = G + (size_t)M * M, *X = TB + (size_t)M * M;
            for (int i = 0; i < M; ++i)
                for (int l = 0; l < M; ++l) {
                    double g = 0.0, t = 0.0;
                    for (int j = 0; j < du; ++j) {
                        g += Bm[(size_t)i * du + j] * Bm[(size_t)l * du + j];
                        t += T[(size_t)i * du + j] * Bm[(size_t)l * du + j];
                    }
                    G[(size_t)i * M + l] = g + (i == l);
                    TB[(size_t)i * M + l] = t;
                }
            if (cholesky(M, G)) return LGN_ERR_SINGULAR;
            memcpy(X, Af, sizeof(double) * (size_t)M * n);
            cho_solve(M, G, n, X);
            double *dE = G; /* the factor is no longer needed */
            ab(M, M, n, TB, X, dE);
            for (size_t i = 0; i < (size_t)M * n; ++i) Ea[i] += dE[i];
        }
    }
    inflate(M, n, Ea, f->inflation, mu); /* mean + factor (E − mean) */
    for (size_t i = 0; i < (size_t)M * n; ++i)
        if (!isfinite(Ea[i])) return LGN_ERR_NONFINITE;
    return LGN_OK;
}

/* Cyclic Jacobi: A (p × p symmetric, destroyed) = Vᵀ diag(w) V, rows of V are eigenvectors;
 * w ascending. */
void lgn_symeig(int p, double *A, double *w, double *V) {
    for (int i = 0; i < p; ++i)
        for (int j = 0; j < p; ++j) V[i * p + j] = i == j;
    for (int sweep = 0; sweep < 100; ++sweep) {
        double off = 0.0, diag = 0.0;
        for (int i = 0; i < p; ++i) {
            diag += A[i * p + i] * A[i * p + i];
            for (int j = i + 1; j < p; ++j) off += A[i * p + j] * A[i * p + j];
        }
        if (off <= 1e-32 * diag || off == 0.0) break;
        for (int i = 0; i < p; ++i)
            for (int j = i + 1; j < p; ++j) {
                double aij = A[i * p + j];
                if (aij == 0.0) continue;
                double theta = (A[j * p + j] - A[i * p + i]) / (2.0 * aij);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < p; ++k) { /* columns i, j */
                    double aki = A[k * p + i], akj = A[k * p + j];
                    A[k * p + i] = c * aki - s * akj;
                    A[k * p + j] = s * aki + c * akj;
                }
                for (int k = 0; k < p; ++k) { /* rows i, j */
                    double aik = A[i * p + k], ajk = A[j * p + k];
                    A[i * p + k] = c * aik - s * ajk;
                    A[j * p + k] = s * aik + c * ajk;
                }
                for (int k = 0; k < p; ++k) {
                    double vik = V[i * p + k], vjk = V[j * p + k];
                    V[i * p + k] = c * vik - s * vjk;
                    V[j * p + k] = s * vik + c * vjk;
                }
            }
    }
    for (int i = 0; i < p; ++i) w[i] = A[i * p + i];
    for (int i = 1; i < p; ++i) /* insertion sort, ascending, rows of V along */
        for (int j = i; j > 0 && w[j - 1] > w[j]; --j) {
            double t = w[j]; w[j] = w[j - 1]; w[j - 1] = t;
            for (int k = 0; k < p; ++k) {
                double u = V[j * p + k]; V[j * p + k] = V[(j - 1) * p + k]; V[(j - 1) * p + k] = u;
            }
        }
}

size_t lgn_gramian_work(const lgn_model *m, int M) {
    size_t n = (size_t)m->n;
    return (size_t)M * LGN_N_SENSORS * n + (size_t)M * n + 6 * n * n + n + lgn_jacobian_work(m, M);
}

int lgn_gramian_rank(const lgn_model *m, int M, const double *E, const double *y, const double *R,
                     double energy, double *work) {
    int n = m->n, d = LGN_N_SENSORS;
    double *J = work, *A = J + (size_t)M * d * n, *G = A + (size_t)M * n, *C = G + n * n, *V = C + n * n,
           *S = V + n * n, *T = S + n * n, *Cx = T + n * n, *w = Cx + n * n, *jw = w + n;
    lgn_loads_jacobian(m, M, E, d, J, jw);
    memset(G, 0, sizeof(double) * n * n);
    int used = 0;
    for (int j = 0; j < d; ++j) {
        if (isnan(y[j])) continue;
        ++used;
        double r = 1.0 / R[j];
        for (int i = 0; i < M; ++i) {
            const double *row = J + ((size_t)i * d + j) * n;
            for (int a = 0; a < n; ++a)
                for (int b = 0; b < n; ++b) G[a * n + b] += r * row[a] * row[b];
        }
    }
    if (!used) return 0;
    for (int a = 0; a < n * n; ++a) G[a] /= M;
    double mu[LGN_MAX_N] = {0}, s = 1.0 / sqrt((double)(M - 1));
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < n; ++a) mu[a] += E[(size_t)i * n + a];
    for (int a = 0; a < n; ++a) mu[a] /= M;
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < n; ++a) A[(size_t)i * n + a] = (E[(size_t)i * n + a] - mu[a]) * s;
    atb(M, n, n, A, A, C); /* ensemble covariance */
    lgn_symeig(n, C, w, V);
    for (int a = 0; a < n; ++a) /* S = Vᵀ diag(sqrt(max(w, 0))) V */
        for (int b = 0; b < n; ++b) {
            double t = 0.0;
            for (int k = 0; k < n; ++k) t += V[k * n + a] * sqrt(w[k] > 0 ? w[k] : 0.0) * V[k * n + b];
            S[a * n + b] = t;
        }
    ab(n, n, n, S, G, T);
    ab(n, n, n, T, S, Cx);
    for (int a = 0; a < n; ++a) /* symmetrise round-off */
        for (int b = a + 1; b < n; ++b) Cx[a * n + b] = Cx[b * n + a] = 0.5 * (Cx[a * n + b] + Cx[b * n + a]);
    lgn_symeig(n, Cx, w, V);
    double total = 0.0;
    for (int a = 0; a < n; ++a) total += w[a] > 0 ? w[a] : 0.0;
    if (total == 0.0) return 0;
    double cum = 0.0, target = energy * (1.0 - 1e-12);
    for (int r = 1; r <= n; ++r) { /* descending */
        double l = w[n - r];
        cum += l > 0 ? l : 0.0;
        if (cum / total >= target) return r;
    }
    return n;
}
