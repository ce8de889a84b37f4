/* One online estimation run, as estimator_fmu/fmu/session.py (OnlineEstimator, pressure only):
 * the initial ensemble N(ξ_eq + bias, var I), per cycle the stuck-sensor check, the forecast
 * f(E) + w (w ~ N(0, Q)), the innovation gate, the analysis with normalised Cp, Σ_y = noise (+ the
 * card's model error) per sensor, the collapse check, and the summary of the loads head on the
 * analysis ensemble (σ² + the card's representation error with predictive_error). Normals come
 * from lgn_normals. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lgn.h"
#include "lgn_vars.h"

static size_t max2(size_t a, size_t b) { return a > b ? a : b; }

/* mean and variance (ddof 1) of M values with a stride */
static void mean_var(int M, const double *x, size_t stride, double *mean, double *var) {
    double s = 0.0;
    for (int i = 0; i < M; ++i) s += x[(size_t)i * stride];
    double mu = s / M, q = 0.0;
    for (int i = 0; i < M; ++i) {
        double e = x[(size_t)i * stride] - mu;
        q += e * e;
    }
    *mean = mu;
    *var = q / (M - 1);
}

static void mean_std(int M, const double *x, size_t stride, double *mean, double *std) {
    mean_var(M, x, stride, mean, std);
    *std = sqrt(*std);
}

static void message(lgn_session *s, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void message(lgn_session *s, const char *fmt, ...) {
    if (s->n_messages >= LGN_MAX_MESSAGES) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(s->messages[s->n_messages++], LGN_MESSAGE, fmt, ap);
    va_end(ap);
}

/* "[0, 3, 7]": the first five flagged components, "…" after them when more are and `more` is set
 * (the wording of session.py's messages: the gate's has it, the stuck sensors' not) */
static void components(const int *flag, int d, int more, char *out, size_t len) {
    size_t p = (size_t)snprintf(out, len, "[");
    int shown = 0, total = 0;
    for (int j = 0; j < d; ++j) {
        if (!flag[j]) continue;
        if (shown < 5 && p < len) p += (size_t)snprintf(out + p, len - p, "%s%d", shown ? ", " : "", j), ++shown;
        ++total;
    }
    if (p < len) snprintf(out + p, len - p, "]%s", more && total > 5 ? "…" : "");
}

static void publish(lgn_session *s) {
    const lgn_model *m = s->m;
    int M = s->s.M, n = s->n;
    lgn_stack_eval(&m->loads, M, s->E, s->L, s->work);
    double *col = s->Y; /* scratch (M) */
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < M; ++i)
            col[i] = s->L[(size_t)i * LGN_N_LOADS + LGN_N_SENSORS + q] * m->load_scale[q] + m->load_shift[q];
        double v, rep = s->s.predictive_error && m->loads_model_error ? m->loads_model_error[q] : 0.0;
        mean_var(M, col, 1, &s->load_mean[q], &v);
        s->load_std[q] = sqrt(v + rep); /* predictive σ² = ensemble variance + representation error */
    }
    for (int j = 0; j < LGN_N_SENSORS; ++j) {
        for (int i = 0; i < M; ++i) col[i] = s->L[(size_t)i * LGN_N_LOADS + j] * m->cp_std[j] + m->cp_mean[j];
        double v, rep = s->s.predictive_error && m->cp_model_error
                            ? m->cp_model_error[j] * (m->cp_std[j] * m->cp_std[j]) : 0.0;
        mean_var(M, col, 1, &s->cp_mean[j], &v);
        s->cp_std[j] = sqrt(v + rep);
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
        !(st->process_noise_variance >= 0 && isfinite(st->process_noise_variance)) ||
        !(st->innovation_gate >= 0 && isfinite(st->innovation_gate)) ||
        !(st->collapse_fraction >= 0 && isfinite(st->collapse_fraction)) ||
        !(st->inflation_variance > 0 && isfinite(st->inflation_variance)) || st->stuck_cycles < 0 ||
        !(st->recovery_ratio >= 0 && isfinite(st->recovery_ratio))) {
        snprintf(s->error, sizeof s->error,
                 "noise_variance_cp, initial_variance, inflation, inflation_variance must be positive and finite, "
                 "initial_bias finite, process_noise_variance (0: the card's Q), innovation_gate, collapse_fraction, "
                 "recovery_ratio and stuck_cycles >= 0");
        return 1;
    }
    if (st->adaptive < LGN_INFL_FIXED || st->adaptive > LGN_INFL_INNOVATION) {
        snprintf(s->error, sizeof s->error, "adaptive_inflation %d: expected none, enkf_n or innovation", st->adaptive);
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
    s->filter = (lgn_filter){.variant = st->variant, .center = st->center, .adaptive = st->adaptive,
                             .inflation = st->inflation, .rho2_variance = st->inflation_variance, .rho2 = 1.0};
    s->prior_inflation = 1.0;
    s->spread_floor = st->collapse_fraction * sqrt(st->process_noise_variance > 0 ? st->process_noise_variance
                                                                                  : m->q_diag_mean);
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

/* Readings bit-identical to the previous cycle's for stuck_cycles cycles in a row count as
 * missing (session.py _drop_stuck). */
static void drop_stuck(lgn_session *s, double *y, int k) {
    int n = s->s.stuck_cycles, d = LGN_N_SENSORS, stuck[LGN_N_SENSORS];
    for (int j = 0; j < d; ++j) {
        s->same[j] = s->have_last && !isnan(y[j]) && y[j] == s->last_y[j] ? s->same[j] + 1 : 0;
        s->last_y[j] = y[j];
    }
    s->have_last = 1;
    s->n_stuck = 0;
    for (int j = 0; j < d; ++j) {
        stuck[j] = n > 0 && s->same[j] >= n - 1 && !isnan(y[j]);
        s->n_stuck += stuck[j];
    }
    if (!s->n_stuck) return;
    char list[64];
    components(stuck, d, 0, list, sizeof list);
    message(s, "cycle %d: %d reading(s) unchanged for %d cycles (stuck): treated as missing (components %s)", k,
            s->n_stuck, n, list);
    for (int j = 0; j < d; ++j)
        if (stuck[j]) y[j] = NAN;
}

/* Collapsed (status 1, a warning): the latent spread below collapse_fraction · √mean diag Q, or the
 * whitened spread of the decoded Cp, √(mean_j var Ĉp_j / Σ_y,j), below collapse_fraction; a
 * non-finite spread is an error (session.py _check_ensemble). s->L holds the loads head on E. */
static int check_ensemble(lgn_session *s, int k) {
    int M = s->s.M;
    if (!isfinite(s->spread)) {
        snprintf(s->error, sizeof s->error, "NonFiniteEnsembleError: cycle %d: analysis ensemble spread: %g (the "
                 "ensemble diverged)", k, s->spread);
        return 1;
    }
    double q = 0.0;
    for (int j = 0; j < LGN_N_SENSORS; ++j) {
        double mu, v;
        mean_var(M, s->L + j, LGN_N_LOADS, &mu, &v);
        q += v / s->R[j];
    }
    double obs_spread = sqrt(q / LGN_N_SENSORS), cf = s->s.collapse_fraction;
    if (s->spread < s->spread_floor || !(obs_spread >= cf)) {
        s->status = 1;
        s->collapsed_cycles += 1;
        message(s, "cycle %d: ensemble collapsed: latent spread %.3g (floor %.3g), whitened Cp spread %.3g (floor "
                "%.3g)", k, s->spread, s->spread_floor, obs_spread, cf);
    } else {
        s->status = 0;
    }
    return 0;
}

/* mean over the read sensors (y not NaN, du of them) of (c_j - y_j)^2 / R_j: the recovery's misfit J */
static double misfit(const double *c, const double *y, const double *R, int du) {
    double J = 0.0;
    for (int j = 0; j < LGN_N_SENSORS; ++j) {
        if (isnan(y[j])) continue;
        double r = c[j] - y[j];
        J += r * r / R[j];
    }
    return J / du;
}

/* The recovery check of cycle k (estimator_fmu.recovery): y the pressure reading as assimilated (NaN:
 * missing, gated or stuck), s->L the analysis members' loads head (publish). Returns 1 when the
 * ensemble was moved to the mean of the LGN_RECOVERY_K catalogue states that fit y best. */
static int recover(lgn_session *s, const double *y, int k) {
    const lgn_model *m = s->m;
    int M = s->s.M, n = s->n, d = LGN_N_SENSORS, du = 0;
    if (k % LGN_RECOVERY_EVERY) return 0;
    for (int j = 0; j < d; ++j) du += !isnan(y[j]);
    if (!du) {
        s->recovery_count = 0;
        return 0;
    }
    double cbar[LGN_N_SENSORS]; /* the members' mean pressure head */
    for (int j = 0; j < d; ++j) {
        double c = 0.0;
        for (int i = 0; i < M; ++i) c += s->L[(size_t)i * LGN_N_LOADS + j];
        cbar[j] = c / M;
    }
    double Je = misfit(cbar, y, s->R, du);
    int best[LGN_RECOVERY_K], nb = 0; /* ascending misfit; ties: the lower index first */
    double Jb[LGN_RECOVERY_K];
    for (int c = 0; c < m->n_catalogue; ++c) {
        double J = misfit(m->catalogue_cp + (size_t)c * d, y, s->R, du);
        if (nb == LGN_RECOVERY_K && !(J < Jb[nb - 1])) continue;
        int p = nb < LGN_RECOVERY_K ? nb++ : nb - 1;
        while (p > 0 && J < Jb[p - 1]) {
            Jb[p] = Jb[p - 1];
            best[p] = best[p - 1];
            --p;
        }
        Jb[p] = J;
        best[p] = c;
    }
    s->recovery_last[0] = Je;
    s->recovery_last[1] = Jb[0];
    s->recovery_count = (Je > LGN_RECOVERY_FLOOR && s->s.recovery_ratio * Jb[0] < Je) ? s->recovery_count + 1 : 0;
    if (s->recovery_count < LGN_RECOVERY_PERSIST) return 0;
    s->recovery_count = 0;
    s->recoveries += 1;
    for (int a = 0; a < n; ++a) {
        double t = 0.0, mu = 0.0;
        for (int b = 0; b < nb; ++b) t += m->catalogue_xi[(size_t)best[b] * n + a];
        for (int i = 0; i < M; ++i) mu += s->E[(size_t)i * n + a];
        double shift = t / nb - mu / M;
        for (int i = 0; i < M; ++i) s->E[(size_t)i * n + a] += shift;
    }
    message(s, "cycle %d: ensemble moved to the training catalogue (whitened Cp misfit %.3g, the catalogue's best "
            "%.3g, %d checks in a row)", k, Je, Jb[0], LGN_RECOVERY_PERSIST);
    return 1;
}

int lgn_session_step(lgn_session *s, const double *cp) {
    const lgn_model *m = s->m;
    int M = s->s.M, n = s->n, d = LGN_N_SENSORS, k = s->k + 1;
    double y[LGN_N_SENSORS];
    int du = 0, observed = 0, bad[LGN_N_SENSORS];
    for (int j = 0; j < d; ++j) {
        if (isinf(cp[j])) {
            snprintf(s->error, sizeof s->error, "input Cp[%d] = %g: expected a finite value or NaN (missing)", j + 1,
                     cp[j]);
            return 1;
        }
        y[j] = (cp[j] - m->cp_mean[j]) / m->cp_std[j];
    }
    s->n_messages = 0;
    drop_stuck(s, y, k);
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
    for (int j = 0; j < d; ++j) observed += !isnan(y[j]);
    s->n_rejected = 0;
    if (observed) { /* the innovation gate: a rejected reading counts as missing */
        s->n_rejected = lgn_gate(M, d, s->Y, y, s->R, s->s.innovation_gate, bad);
        if (s->n_rejected) {
            s->rejected_total += s->n_rejected;
            char list[64];
            components(bad, d, 1, list, sizeof list);
            int j0 = 0;
            while (!bad[j0]) ++j0;
            message(s, "cycle %d: %d reading(s) rejected by the innovation gate (components %s, first value %.6g in "
                    "network units)", k, s->n_rejected, list, y[j0]);
            for (int j = 0; j < d; ++j)
                if (bad[j]) y[j] = NAN;
        }
    }
    for (int j = 0; j < d; ++j) du += !isnan(y[j]);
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
    double l_used;
    int rc = lgn_analysis(M, n, d, s->Ef, s->Y, y, s->R, s->Z, &s->filter, s->E, &used, &variant, &l_used, s->work);
    if (rc) {
        snprintf(s->error, sizeof s->error, "%s: cycle %d: %s", rc == LGN_ERR_SINGULAR ? "SingularInnovationError"
                 : "NonFiniteEnsembleError", k, rc == LGN_ERR_SINGULAR ? "Cholesky of the innovation matrix failed"
                 : "NaN/inf in the observed or analysis ensemble (or the EnKF-N inflation)");
        return 1;
    }
    s->n_assimilated = used;
    s->prior_inflation = l_used;
    s->k = k;
    publish(s);
    if (s->s.recovery_ratio > 0 && m->n_catalogue > 0 && recover(s, y, k)) publish(s);
    return check_ensemble(s, k);
}

void lgn_session_free(lgn_session *s) {
    free(s->E); free(s->Ef); free(s->Y); free(s->L); free(s->Z); free(s->work); free(s->sqrtQ);
    s->E = s->Ef = s->Y = s->L = s->Z = s->work = s->sqrtQ = NULL;
}
