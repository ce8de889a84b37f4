/* The stochastic EnKF analysis in whitened coordinates, as estimator_fmu/filters.py (EnKF.analysis
 * with Perturbations.OBSERVATION, diagonal Σ_y): sEnKF (d × d Cholesky) or ES-EnKF (M × M), NaN
 * components dropped, multiplicative inflation; and the observability Gramian's effective rank
 * (estimator_fmu/observability.py: analyse(...).r_state on the sensors used). */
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
    return m * nn + 2 * m * dd + dd + nn + (senkf > es ? senkf : es);
}

int lgn_analysis(int M, int n, int d, const double *E, const double *Y, const double *y, const double *R,
                 const double *Z, int variant, int center, double inflation, double *Ea, int *d_used,
                 int *variant_used, double *work) {
    int idx[64], du = 0;
    if (M < 2 || n < 1 || d < 1 || d > 64 || !(inflation > 0.0)) return LGN_ERR_ARG;
    for (int j = 0; j < d; ++j)
        if (!isnan(y[j])) idx[du++] = j;
    *d_used = du;
    *variant_used = 0;
    if (Ea != E) memcpy(Ea, E, sizeof(double) * (size_t)M * n);
    if (!du) return LGN_OK;
    for (int j = 0; j < du; ++j)
        if (!(R[idx[j]] > 0.0)) return LGN_ERR_SINGULAR;
    for (size_t i = 0; i < (size_t)M * d; ++i)
        if (!isfinite(Y[i])) return LGN_ERR_NONFINITE;
    int v = variant == LGN_AUTO ? (du <= M ? LGN_SENKF : LGN_ES_ENKF) : variant;
    *variant_used = v;
    double *Af = work, *Bm = Af + (size_t)M * n, *T = Bm + (size_t)M * du, *mu = T + (size_t)M * du,
           *muY = mu + n, *rest = muY + du;
    double s = 1.0 / sqrt((double)(M - 1)), W[64], Ws[64];
    for (int j = 0; j < du; ++j) {
        W[j] = 1.0 / sqrt(R[idx[j]]);
        Ws[j] = W[j] * s;
    }
    for (int a = 0; a < n; ++a) mu[a] = 0.0;
    for (int j = 0; j < du; ++j) muY[j] = 0.0;
    for (int i = 0; i < M; ++i) {
        for (int a = 0; a < n; ++a) mu[a] += Ea[(size_t)i * n + a];
        for (int j = 0; j < du; ++j) muY[j] += Y[(size_t)i * d + idx[j]];
    }
    for (int a = 0; a < n; ++a) mu[a] /= M;
    for (int j = 0; j < du; ++j) muY[j] /= M;
    double zbar[64] = {0}, zs = 1.0;
    if (center) { /* Z ← (Z − mean) sqrt(M/(M−1)) */
        for (int i = 0; i < M; ++i)
            for (int j = 0; j < du; ++j) zbar[j] += Z[(size_t)i * du + j];
        for (int j = 0; j < du; ++j) zbar[j] /= M;
        zs = sqrt(M / (M - 1.0));
    }
    for (int i = 0; i < M; ++i) {
        for (int a = 0; a < n; ++a) Af[(size_t)i * n + a] = (Ea[(size_t)i * n + a] - mu[a]) * s;
        for (int j = 0; j < du; ++j) {
            double yi = Y[(size_t)i * d + idx[j]];
            Bm[(size_t)i * du + j] = (yi - muY[j]) * Ws[j];
            double z = center ? (Z[(size_t)i * du + j] - zbar[j]) * zs : Z[(size_t)i * du + j];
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
    if (inflation != 1.0) { /* mean + factor (E − mean) */
        for (int a = 0; a < n; ++a) mu[a] = 0.0;
        for (int i = 0; i < M; ++i)
            for (int a = 0; a < n; ++a) mu[a] += Ea[(size_t)i * n + a];
        for (int a = 0; a < n; ++a) mu[a] /= M;
        for (int i = 0; i < M; ++i)
            for (int a = 0; a < n; ++a) Ea[(size_t)i * n + a] = mu[a] + inflation * (Ea[(size_t)i * n + a] - mu[a]);
    }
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
