/* LatentGust native estimator: the latent model (generated weights) and the EnKF in plain C99.
 *
 * Layout: ensembles are row-major (M, n) arrays of doubles, one member per row, as in the Python
 * filter (estimator_fmu/filters.py). A dense layer's W is stored (n_in, n_out) row-major (the
 * transpose of torch's Linear.weight), so y = x W + b for a row x.
 * The model itself (weights, normalisation, Q) comes from lgn_model.c, which the build generates
 * from the model artifact (estimator_fmu/native/codegen.py); nothing in this folder is model-specific.
 * See docs/native-estimator.md. */
#ifndef LGN_H
#define LGN_H

#include <stddef.h>
#include <stdint.h>

#define LGN_MAX_LAYERS 8
#define LGN_MAX_N 16      /* latent dimension bound (the FMU declares 16 latent outputs) */
#define LGN_N_SENSORS 11  /* Cp sensors (the loads head's first 11 outputs) */
#define LGN_N_LOADS 15    /* loads head outputs: Cp (11), C_L, C_D, alpha~, alphadot~ */

typedef struct {
    int n_in, n_out, act; /* act: tanh after the affine map */
    const double *W;      /* (n_in, n_out) row-major */
    const double *b;      /* (n_out) */
} lgn_layer;

typedef struct {
    int n_layers;
    lgn_layer layers[LGN_MAX_LAYERS];
} lgn_stack;

typedef struct {
    int n;                         /* latent dimension */
    double dt;                     /* forecast step (c/U_inf) */
    int rk4;                       /* 1: classical RK4, 0: forward Euler */
    lgn_stack rhs;                 /* neural-ODE right-hand side g */
    lgn_stack loads;               /* loads head: 15 outputs */
    const double *sqrtQ;           /* (n, n) symmetric PSD root of the card's Q */
    const double *xi_eq;           /* (n) the card's initial latent mean */
    const double *cp_mean, *cp_std;           /* (11) Cp normalisation */
    const double *cp_model_error;  /* (11) representation-error variance, or NULL */
    const double *loads_model_error; /* (4) C_L, C_D, alpha, alpha_dot: representation-error variance (physical
                                      * units², the card's observation_error.loads_variance), or NULL */
    double q_diag_mean;            /* mean of diag Q (the collapse floor's scale) */
    double load_shift[4], load_scale[4];      /* C_L, C_D, alpha, alpha_dot: phys = v*scale + shift */
    const char *card_summary, *card_digest, *name;
    /* the recovery catalogue (estimator_fmu.recovery): n_catalogue states (0: none), their latent
     * vectors (n_catalogue, n) and pressure head (n_catalogue, 11), network units */
    int n_catalogue;
    const double *catalogue_xi, *catalogue_cp;
} lgn_model;

extern const lgn_model LGN_MODEL; /* generated */

/* ------------------------------------------------------------------- network (lgn_net.c) */
size_t lgn_stack_work(const lgn_stack *s, int M);
/* Y (M, n_out of s) = s(X); work of lgn_stack_work doubles. */
void lgn_stack_eval(const lgn_stack *s, int M, const double *X, double *Y, double *work);
/* Ef = f(E): one RK4 (or Euler) step, no noise. work: lgn_forecast_work doubles. */
size_t lgn_forecast_work(const lgn_model *m, int M);
void lgn_forecast(const lgn_model *m, int M, const double *E, double *Ef, double *work);
/* J (M, n_rows, n) Jacobians of the loads head's first n_rows outputs. work: lgn_jacobian_work. */
size_t lgn_jacobian_work(const lgn_model *m, int M);
void lgn_loads_jacobian(const lgn_model *m, int M, const double *E, int n_rows, double *J, double *work);
double lgn_tanh(double x); /* the tanh the layers use (exposed for tests) */

/* ------------------------------------------------------------- random numbers (lgn_rng.c) */
/* Philox4x32-10 (Salmon et al. 2011): ctr, key -> out (4 words). */
void lgn_philox4x32(const uint32_t ctr[4], const uint32_t key[2], uint32_t out[4]);
/* count standard normals of stream (seed, k, purpose), indices 0..count-1 (see docs). */
void lgn_normals(uint64_t seed, uint32_t k, uint32_t purpose, size_t count, double *z);
enum { LGN_DRAW_INITIAL = 0, LGN_DRAW_PROCESS = 1, LGN_DRAW_OBSERVATION = 2 };

/* ------------------------------------------------------------------ analysis (lgn_enkf.c) */
enum { LGN_AUTO = 0, LGN_SENKF = 1, LGN_ES_ENKF = 2 };
enum { LGN_OK = 0, LGN_ERR_SINGULAR = 1, LGN_ERR_NONFINITE = 2, LGN_ERR_ARG = 3 };
/* the forecast anomalies' inflation (filters.Inflation): none, EnKF-N (enkf_n.py), innovation-based */
enum { LGN_INFL_FIXED = 0, LGN_INFL_ENKF_N = 1, LGN_INFL_INNOVATION = 2 };
typedef struct {
    int variant, center, adaptive; /* adaptive: LGN_INFL_* */
    double inflation;              /* multiplicative factor on the analysis anomalies */
    double rho2_variance;          /* INNOVATION: the variance v_b allowed to rho^2 per cycle */
    double rho2;                   /* INNOVATION: the running rho^2 (state across cycles; start 1) */
} lgn_filter;
/* Analysis of forecast E (M, n) with observed ensemble Y (M, d) and y (d; NaN = missing),
 * variances R (d), perturbations Z (M, d_used) (row i: member i, the used components in order;
 * not read by EnKF-N, which is deterministic). f->center: Z is first centred on its ensemble mean
 * and scaled by sqrt(M/(M-1)) (filters.draw_perturbations). f->adaptive: the prior inflation
 * (EnKF.analysis); f->rho2 is updated by INNOVATION. Writes Ea (M, n) (may alias E), *d_used,
 * *variant_used and *l_used (the prior inflation of this analysis, 1 without). work: lgn_analysis_work. */
size_t lgn_analysis_work(int M, int n, int d);
int lgn_analysis(int M, int n, int d, const double *E, const double *Y, const double *y, const double *R,
                 const double *Z, lgn_filter *f, double *Ea, int *d_used, int *variant_used, double *l_used,
                 double *work);
/* The innovation gate (filters.gate): bad[j] = 1 for observed y_j whose |y_j - mean Y_j| exceeds
 * threshold * sqrt(var_j Y (ddof 1) + R_j), or whose ratio is not finite; threshold <= 0: only those.
 * Returns the count. */
int lgn_gate(int M, int d, const double *Y, const double *y, const double *R, double threshold, int *bad);
/* Effective rank (99 % energy) of the state Gramian C = S (1/M sum_i J_i^T diag(1/R) J_i) S,
 * S = symmetric root of the ensemble covariance of E, J_i the pressure head's Jacobian rows
 * of the used sensors (y not NaN). */
int lgn_gramian_rank(const lgn_model *m, int M, const double *E, const double *y, const double *R,
                     double energy, double *work);
size_t lgn_gramian_work(const lgn_model *m, int M);
/* eigenvalues (ascending) of a symmetric (p, p) matrix A (overwritten), vectors V (p, p) rows. */
void lgn_symeig(int p, double *A, double *w, double *V);

/* ------------------------------------------------------------- one run (lgn_session.c) */
typedef struct {
    int M, variant, model_error, center; /* center: DAPPER's PertObs centring of the perturbations */
    double noise_variance_cp, inflation, initial_bias, initial_variance, process_noise_variance;
    uint64_t seed;
    /* bad readings, divergence, calibration (the signal table's rows; session.py) */
    double innovation_gate, collapse_fraction, inflation_variance;
    int stuck_cycles, adaptive, predictive_error;
    double recovery_ratio; /* 0: no recovery from the catalogue */
} lgn_settings;

#define LGN_MAX_MESSAGES 4
#define LGN_MESSAGE 256

typedef struct {
    const lgn_model *m;
    lgn_settings s;
    int n, k;
    double *E, *Ef, *Y, *L, *Z, *work, *sqrtQ, R[LGN_N_SENSORS];
    /* outputs */
    double load_mean[4], load_std[4], cp_mean[LGN_N_SENSORS], cp_std[LGN_N_SENSORS];
    double xi_mean[LGN_MAX_N], xi_std[LGN_MAX_N], spread, innovation_rms;
    int n_assimilated, gramian_rank;
    char error[256];
    /* health (session.py): readings dropped this cycle by the gate and as stuck, the gate's total,
     * ensemble status (0 ok, 1 collapsed), collapsed cycles, the prior inflation of the last analysis */
    int n_rejected, n_stuck, rejected_total, status, collapsed_cycles;
    double prior_inflation;
    int n_messages; /* this cycle's warnings (fmi2Warning in the FMU) */
    char messages[LGN_MAX_MESSAGES][LGN_MESSAGE];
    /* state */
    lgn_filter filter;
    double spread_floor, last_y[LGN_N_SENSORS];
    int same[LGN_N_SENSORS], have_last;
    /* the recovery (estimator_fmu.recovery): failed checks in a row, moves since the start, the last
     * check's misfits (ensemble, the catalogue's best) */
    int recovery_count, recoveries;
    double recovery_last[2];
} lgn_session;

/* 0 on success; else a message in s->error. */
int lgn_session_init(lgn_session *s, const lgn_model *m, const lgn_settings *st);
/* one forecast-analysis cycle with physical Cp (11; NaN = missing). 0 on success. */
int lgn_session_step(lgn_session *s, const double *cp);
void lgn_session_free(lgn_session *s);
/* test hook: replace the ensemble (M, n), then recompute the outputs */
void lgn_session_set_ensemble(lgn_session *s, const double *E);

#endif
