/* One online estimation run, as estimator_fmu/fmu/session.py (OnlineEstimator, pressure only):
 * the initial ensemble N(ξ_eq + bias, var I), per cycle the forecast f(E) + w (w ~ N(0, Q)),
 * the analysis with normalised Cp, Σ_y = noise (+ the card's model error) per sensor, and the
 * summary of the loads head on the analysis ensemble. Normals come from lgn_normals. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lgn.h"

static size_t max2(size_t a, size_t b) { return a > b ? a : b; }

static void mean_std(int M, const double *x, size_t stride, double *mean, double *std) {
    double s = 0.0;
    for (int i = 0; i < M; ++i) s += x[(size_t)i * stride];
    double mu = s / M, q = 0.0;
    for (int i = 0; i < M; ++i) {
        double e = x[(size_t)i * stride] - mu;
        q += e * e;
    }
    *mean = mu;
    *std = sqrt(q / (M - 1));
}

static void publish(lgn_session *s) {
    const lgn_model *m = s->m;
    int M = s->s.M, n = s->n;
    lgn_stack_eval(&m->loads, M, s->E, s->L, s->work);
    double *col = s->Y; /* scratch (M) */
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < M; ++i)
            col[i] = s->L[(size_t)i * LGN_N_LOADS + LGN_N_SENSORS + q] * m->load_scale[q] + m->load_shift[q];
        mean_std(M, col, 1, &s->load_mean[q], &s->load_std[q]);
    }
    for (int j = 0; j < LGN_N_SENSORS; ++j) {
        for (int i = 0; i < M; ++i) col[i] = s->L[(size_t)i * LGN_N_LOADS + j] * m->cp_std[j] + m->cp_mean[j];
        mean_std(M, col, 1, &s->cp_mean[j], &s->cp_std[j]);
    }
    double v = 0.0;
    for (int a = 0; a < n; ++a) {
        mean_std(M, s->E + a, (size_t)n, &s->xi_mean[a], &s->xi_std[a]);
        v += s->xi_std[a] * s->xi_std[a];
    }
    s->spread = sqrt(v / n);
}

int lgn_session_init(lgn_session *s, const lgn_model *m, const lgn_settings *st) {
    memset(s, 0, sizeof *s);
    s->m = m;
    s->s = *st;
    s->n = m->n;
    int M = st->M, n = m->n;
    if (M < 2 || M > 100000) {
        snprintf(s->error, sizeof s->error, "ensemble_size = %d: expected an integer M in [2, 100000]", M);
        return 1;
    }
    if (!(st->noise_variance_cp > 0 && isfinite(st->noise_variance_cp)) ||
        !(st->initial_variance > 0 && isfinite(st->initial_variance)) ||
        !(st->inflation > 0 && isfinite(st->inflation)) || !isfinite(st->initial_bias) ||
        !(st->process_noise_variance >= 0 && isfinite(st->process_noise_variance))) {
        snprintf(s->error, sizeof s->error,
                 "noise_variance_cp, initial_variance, inflation must be positive and finite, initial_bias finite, "
                 "process_noise_variance >= 0 (0: the card's Q)");
        return 1;
    }
    if (st->variant < LGN_AUTO || st->variant > LGN_ES_ENKF) {
        snprintf(s->error, sizeof s->error, "variant %d: expected auto, senkf or es", st->variant);
        return 1;
    }
    if (st->model_error && !m->cp_model_error) {
        snprintf(s->error, sizeof s->error,
                 "model_error true needs a card with an observation_error block: set model_error false");
        return 1;
    }
    for (int j = 0; j < LGN_N_SENSORS; ++j)
        s->R[j] = st->noise_variance_cp + (st->model_error ? m->cp_model_error[j] : 0.0);
    size_t Mn = (size_t)M * n, d = LGN_N_SENSORS;
    size_t work = max2(lgn_forecast_work(m, M), lgn_stack_work(&m->loads, M));
    work = max2(work, lgn_analysis_work(M, n, (int)d));
    work = max2(work, lgn_gramian_work(m, M));
    s->E = malloc(sizeof(double) * Mn);
    s->Ef = malloc(sizeof(double) * Mn);
    s->Y = malloc(sizeof(double) * (size_t)M * d);
    s->L = malloc(sizeof(double) * (size_t)M * LGN_N_LOADS);
    s->Z = malloc(sizeof(double) * (size_t)M * (d > (size_t)n ? d : (size_t)n));
    s->work = malloc(sizeof(double) * work);
    s->sqrtQ = malloc(sizeof(double) * n * n);
    if (!s->E || !s->Ef || !s->Y || !s->L || !s->Z || !s->work || !s->sqrtQ) {
        lgn_session_free(s);
        snprintf(s->error, sizeof s->error, "out of memory for M = %d", M);
        return 1;
    }
    for (int a = 0; a < n * n; ++a)
        s->sqrtQ[a] = st->process_noise_variance > 0
                          ? (a / n == a % n ? sqrt(st->process_noise_variance) : 0.0) : m->sqrtQ[a];
    double sd = sqrt(st->initial_variance);
    lgn_normals(st->seed, 0, LGN_DRAW_INITIAL, Mn, s->Z);
    for (int i = 0; i < M; ++i)
        for (int a = 0; a < n; ++a)
            s->E[(size_t)i * n + a] = (m->xi_eq[a] + st->initial_bias) + s->Z[(size_t)i * n + a] * sd;
    publish(s);
    return 0;
}

void lgn_session_set_ensemble(lgn_session *s, const double *E) {
    memcpy(s->E, E, sizeof(double) * (size_t)s->s.M * s->n);
    publish(s);
}

int lgn_session_step(lgn_session *s, const double *cp) {
    const lgn_model *m = s->m;
    int M = s->s.M, n = s->n, d = LGN_N_SENSORS, k = s->k + 1;
    double y[LGN_N_SENSORS];
    int du = 0;
    for (int j = 0; j < d; ++j) {
        if (isinf(cp[j])) {
            snprintf(s->error, sizeof s->error, "input Cp[%d] = %g: expected a finite value or NaN (missing)", j + 1,
                     cp[j]);
            return 1;
        }
        y[j] = (cp[j] - m->cp_mean[j]) / m->cp_std[j];
        du += !isnan(y[j]);
    }
    lgn_forecast(m, M, s->E, s->Ef, s->work);
    lgn_normals(s->s.seed, (uint32_t)k, LGN_DRAW_PROCESS, (size_t)M * n, s->Z);
    for (int i = 0; i < M; ++i) /* + Z sqrt(Q) */
        for (int b = 0; b < n; ++b) {
            double w = 0.0;
            for (int a = 0; a < n; ++a) w += s->Z[(size_t)i * n + a] * s->sqrtQ[a * n + b];
            s->Ef[(size_t)i * n + b] += w;
        }
    for (size_t i = 0; i < (size_t)M * n; ++i)
        if (!isfinite(s->Ef[i])) {
            snprintf(s->error, sizeof s->error, "NonFiniteEnsembleError: cycle %d: forecast ensemble E_{k|k-1}: "
                     "NaN/inf at member %d", k, (int)(i / n));
            return 1;
        }
    lgn_stack_eval(&m->loads, M, s->Ef, s->L, s->work);
    for (int i = 0; i < M; ++i) memcpy(s->Y + (size_t)i * d, s->L + (size_t)i * LGN_N_LOADS, sizeof(double) * d);
    if (du) {
        double q = 0.0;
        for (int j = 0; j < d; ++j) {
            if (isnan(y[j])) continue;
            double mu = 0.0;
            for (int i = 0; i < M; ++i) mu += s->Y[(size_t)i * d + j];
            double r = (y[j] - mu / M) / sqrt(s->R[j]);
            q += r * r;
        }
        s->innovation_rms = sqrt(q / du);
        s->gramian_rank = lgn_gramian_rank(m, M, s->Ef, y, s->R, 0.99, s->work);
    } else {
        s->innovation_rms = NAN;
        s->gramian_rank = 0;
    }
    lgn_normals(s->s.seed, (uint32_t)k, LGN_DRAW_OBSERVATION, (size_t)M * du, s->Z);
    int used, variant;
    int rc = lgn_analysis(M, n, d, s->Ef, s->Y, y, s->R, s->Z, s->s.variant, s->s.center, s->s.inflation, s->E, &used,
                          &variant,
                          s->work);
    if (rc) {
        snprintf(s->error, sizeof s->error, "%s: cycle %d: %s", rc == LGN_ERR_SINGULAR ? "SingularInnovationError"
                 : "NonFiniteEnsembleError", k, rc == LGN_ERR_SINGULAR ? "Cholesky of the innovation matrix failed"
                 : "NaN/inf in the observed or analysis ensemble");
        return 1;
    }
    s->n_assimilated = used;
    s->k = k;
    publish(s);
    return 0;
}

void lgn_session_free(lgn_session *s) {
    free(s->E); free(s->Ef); free(s->Y); free(s->L); free(s->Z); free(s->work); free(s->sqrtQ);
    s->E = s->Ef = s->Y = s->L = s->Z = s->work = s->sqrtQ = NULL;
}
