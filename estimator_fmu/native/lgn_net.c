/* The latent networks in C: dense layers (register-blocked product + tanh), the RK4 forecast
 * step and the loads head's Jacobian. Mirrors estimator_fmu/fastpath.py (DenseStack, RK4Step)
 * and estimator_fmu/networks.py (explicit_step), in float64. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "lgn.h"

/* Runtime dispatch (GCC, x86-64): the product and tanh loops are compiled for AVX2+FMA and for
 * baseline x86-64; the loader picks one per machine (ifunc), so one portable binary vectorises. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(LGN_NO_CLONES)
#define LGN_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define LGN_CLONES
#endif

/* ---------------------------------------------------------------------------------- tanh
 * tanh(x) to about 1 ulp without libm, in a loop the compiler vectorises (no calls, no branches):
 * |x| < 0.625: x + x^3 P(x^2)/Q(x^2) (Cephes' rational approximation);
 * else: sign(x) (1 - 2/(e^{2|x|} + 1)), e^t = 2^j e^r with j = round(t/ln 2), |r| <= ln2/2, e^r by
 * its Taylor polynomial of degree 13 (truncation < 1e-17); |x| > 22: sign(x) (tanh = 1 in double). */
static inline double tanh1(double x) {
    const double P0 = -9.64399179425052238628e-1, P1 = -9.92877231001918586564e1,
                 P2 = -1.61468768441708447952e3;
    const double Q0 = 1.12811678491632931402e2, Q1 = 2.23548839060100448583e3,
                 Q2 = 4.84406305325125486048e3;
    double a = fabs(x);
    double z = x * x;
    double small = x + x * z * (((P0 * z + P1) * z + P2) / (((z + Q0) * z + Q1) * z + Q2));
    double t = 2.0 * (a < 22.0 ? a : 22.0);
    const double shifter = 0x1.8p52, inv_ln2 = 0x1.71547652b82fep0;
    const double ln2_hi = 0x1.62e42fefa3800p-1, ln2_lo = 0x1.ef35793c76730p-45;
    double kd = t * inv_ln2 + shifter;
    uint64_t kbits;
    memcpy(&kbits, &kd, sizeof kbits);
    kd -= shifter;
    double r = (t - kd * ln2_hi) - kd * ln2_lo;
    double p = 1.0 / 6227020800.0;
    p = p * r + 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    uint64_t sbits = (kbits + 1023u) << 52; /* 2^j: j = low bits of kbits, 0 <= j <= 64 */
    double scale;
    memcpy(&scale, &sbits, sizeof scale);
    double big = 1.0 - 2.0 / (p * scale + 1.0);
    big = x < 0.0 ? -big : big;
    return a < 0.625 ? small : big;
}

double lgn_tanh(double x) { return tanh1(x); }

LGN_CLONES static void tanh_inplace(size_t count, double *restrict v) {
    for (size_t i = 0; i < count; ++i) v[i] = tanh1(v[i]);
}

/* ------------------------------------------------------------------------------ products
 * Y (M, N) = X (M, K) W (K, N) + b: blocks of MR rows x NR columns held in registers as GCC/Clang
 * vector types (4 doubles: one AVX2 register, two SSE2 registers on baseline x86-64), the rest
 * (tails, other compilers' widths) in plain loops. */
#define MR 6
#define NR 8
typedef double v4d __attribute__((vector_size(32), aligned(8)));

static inline __attribute__((always_inline)) v4d load4(const double *p) { v4d v; memcpy(&v, p, sizeof v); return v; }
static inline __attribute__((always_inline)) void store4(double *p, v4d v) { memcpy(p, &v, sizeof v); }

LGN_CLONES static void gemm_bias(int M, int K, int N, const double *restrict X, const double *restrict W,
                                 const double *restrict b, double *restrict Y) {
    int i = 0;
    for (; i + MR <= M; i += MR) {
        int j = 0;
        for (; j + NR <= N; j += NR) {
            v4d acc[MR][2];
            for (int r = 0; r < MR; ++r) acc[r][0] = acc[r][1] = (v4d){0.0, 0.0, 0.0, 0.0};
            for (int k = 0; k < K; ++k) {
                const double *w = W + (size_t)k * N + j;
                v4d w0 = load4(w), w1 = load4(w + 4);
                for (int r = 0; r < MR; ++r) {
                    double x = X[(size_t)(i + r) * K + k];
                    v4d xv = {x, x, x, x};
                    acc[r][0] += xv * w0;
                    acc[r][1] += xv * w1;
                }
            }
            v4d b0 = load4(b + j), b1 = load4(b + j + 4);
            for (int r = 0; r < MR; ++r) {
                store4(Y + (size_t)(i + r) * N + j, acc[r][0] + b0);
                store4(Y + (size_t)(i + r) * N + j + 4, acc[r][1] + b1);
            }
        }
        for (; j < N; ++j)
            for (int r = 0; r < MR; ++r) {
                double s = 0.0;
                for (int k = 0; k < K; ++k) s += X[(size_t)(i + r) * K + k] * W[(size_t)k * N + j];
                Y[(size_t)(i + r) * N + j] = s + b[j];
            }
    }
    for (; i < M; ++i)
        for (int j = 0; j < N; ++j) {
            double s = 0.0;
            for (int k = 0; k < K; ++k) s += X[(size_t)i * K + k] * W[(size_t)k * N + j];
            Y[(size_t)i * N + j] = s + b[j];
        }
}

static int stack_width(const lgn_stack *s) {
    int w = 0;
    for (int l = 0; l < s->n_layers; ++l) w = s->layers[l].n_out > w ? s->layers[l].n_out : w;
    return w;
}

size_t lgn_stack_work(const lgn_stack *s, int M) { return 2 * (size_t)M * (size_t)stack_width(s); }

void lgn_stack_eval(const lgn_stack *s, int M, const double *X, double *Y, double *work) {
    size_t half = (size_t)M * (size_t)stack_width(s);
    const double *h = X;
    for (int l = 0; l < s->n_layers; ++l) {
        const lgn_layer *L = &s->layers[l];
        double *out = l + 1 == s->n_layers ? Y : work + (l % 2) * half;
        gemm_bias(M, L->n_in, L->n_out, h, L->W, L->b, out);
        if (L->act) tanh_inplace((size_t)M * (size_t)L->n_out, out);
        h = out;
    }
}

/* ---------------------------------------------------------------------------- forecast */
size_t lgn_forecast_work(const lgn_model *m, int M) {
    return 5 * (size_t)M * (size_t)m->n + lgn_stack_work(&m->rhs, M);
}

/* x + Φ(x; h), the operation order of networks.explicit_step:
 * k1 = g(x); k2 = g(x + (0.5h) k1); k3 = g(x + (0.5h) k2); k4 = g(x + h k3);
 * x + (h/6) (((k1 + 2 k2) + 2 k3) + k4). */
void lgn_forecast(const lgn_model *m, int M, const double *E, double *Ef, double *work) {
    size_t p = (size_t)M * (size_t)m->n;
    double *k1 = work, *k2 = k1 + p, *k3 = k2 + p, *k4 = k3 + p, *x = k4 + p, *w = x + p;
    double h = m->dt, hh = 0.5 * m->dt;
    lgn_stack_eval(&m->rhs, M, E, k1, w);
    if (!m->rk4) {
        for (size_t i = 0; i < p; ++i) Ef[i] = E[i] + h * k1[i];
        return;
    }
    for (size_t i = 0; i < p; ++i) x[i] = E[i] + hh * k1[i];
    lgn_stack_eval(&m->rhs, M, x, k2, w);
    for (size_t i = 0; i < p; ++i) x[i] = E[i] + hh * k2[i];
    lgn_stack_eval(&m->rhs, M, x, k3, w);
    for (size_t i = 0; i < p; ++i) x[i] = E[i] + h * k3[i];
    lgn_stack_eval(&m->rhs, M, x, k4, w);
    double h6 = h / 6.0;
    for (size_t i = 0; i < p; ++i) Ef[i] = E[i] + h6 * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
}

/* ---------------------------------------------------------------------------- Jacobian
 * Forward mode through the loads head for all members at once: with Jᵀ_i (n × width) the
 * transposed Jacobian of member i (Jᵀ_0 = I), a layer maps the stacked (M n × K) Jᵀ to
 * (Jᵀ W) diag(φ'), φ' = 1 − tanh² of that member's activations: one product of M n rows per
 * layer. work: lgn_jacobian_work doubles. */
size_t lgn_jacobian_work(const lgn_model *m, int M) {
    size_t w = (size_t)stack_width(&m->loads), Mn = (size_t)M * (size_t)m->n;
    return 2 * (size_t)M * w + 2 * Mn * w + w;
}

void lgn_loads_jacobian(const lgn_model *m, int M, const double *E, int n_rows, double *J, double *work) {
    int n = m->n;
    size_t w = (size_t)stack_width(&m->loads), Mn = (size_t)M * (size_t)n;
    double *Ha = work, *Hb = Ha + (size_t)M * w, *Ja = Hb + (size_t)M * w, *Jb = Ja + Mn * w, *zero = Jb + Mn * w;
    for (size_t j = 0; j < w; ++j) zero[j] = 0.0;
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < n; ++a)
            for (int c = 0; c < n; ++c) Ja[((size_t)i * n + a) * n + c] = a == c;
    const double *h = E;
    int last = m->loads.n_layers - 1;
    for (int l = 0; l <= last; ++l) {
        const lgn_layer *L = &m->loads.layers[l];
        int N = L->n_out;
        gemm_bias((int)Mn, L->n_in, N, Ja, L->W, zero, Jb);
        if (L->act) {
            gemm_bias(M, L->n_in, N, h, L->W, L->b, Hb);
            tanh_inplace((size_t)M * N, Hb);
            for (int i = 0; i < M; ++i)
                for (int a = 0; a < n; ++a) {
                    double *row = Jb + ((size_t)i * n + a) * N;
                    const double *y = Hb + (size_t)i * N;
                    for (int j = 0; j < N; ++j) row[j] *= 1.0 - y[j] * y[j];
                }
            double *t = Ha; Ha = Hb; Hb = t;
            h = Ha;
        } else if (l < last) {
            gemm_bias(M, L->n_in, N, h, L->W, L->b, Hb);
            double *t = Ha; Ha = Hb; Hb = t;
            h = Ha;
        }
        double *t = Ja; Ja = Jb; Jb = t;
    }
    for (int i = 0; i < M; ++i) /* J_i (n_rows × n) = (Jᵀ_i)ᵀ, first n_rows outputs */
        for (int j = 0; j < n_rows; ++j)
            for (int a = 0; a < n; ++a)
                J[((size_t)i * n_rows + j) * n + a] = Ja[((size_t)i * n + a) * m->loads.layers[last].n_out + j];
}
