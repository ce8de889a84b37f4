/* Test hooks: the generated model's networks and the session behind plain C calls, for ctypes
 * (estimator_fmu/native/lib.py). Built into the core library only, not into the FMU. */
#include <stdlib.h>

#include "lgn.h"

int lgn_latent_dim(void) { return LGN_MODEL.n; }
double lgn_model_dt(void) { return LGN_MODEL.dt; }

int lgn_model_forecast(int M, const double *E, double *Ef) {
    double *w = malloc(sizeof(double) * lgn_forecast_work(&LGN_MODEL, M));
    if (!w) return 1;
    lgn_forecast(&LGN_MODEL, M, E, Ef, w);
    free(w);
    return 0;
}

int lgn_model_loads(int M, const double *E, double *L) {
    double *w = malloc(sizeof(double) * lgn_stack_work(&LGN_MODEL.loads, M));
    if (!w) return 1;
    lgn_stack_eval(&LGN_MODEL.loads, M, E, L, w);
    free(w);
    return 0;
}

int lgn_model_jacobian(int M, const double *E, double *J) {
    double *w = malloc(sizeof(double) * lgn_jacobian_work(&LGN_MODEL, M));
    if (!w) return 1;
    lgn_loads_jacobian(&LGN_MODEL, M, E, LGN_N_SENSORS, J, w);
    free(w);
    return 0;
}

int lgn_model_gramian_rank(int M, const double *E, const double *y, const double *R, double energy) {
    double *w = malloc(sizeof(double) * lgn_gramian_work(&LGN_MODEL, M));
    if (!w) return -1;
    int r = lgn_gramian_rank(&LGN_MODEL, M, E, y, R, energy, w);
    free(w);
    return r;
}

int lgn_analysis_alloc(int M, int n, int d, const double *E, const double *Y, const double *y, const double *R,
                       const double *Z, int variant, int center, double inflation, int adaptive, double rho2_variance,
                       double *rho2, double *Ea, int *d_used, int *variant_used, double *l_used) {
    double *w = malloc(sizeof(double) * lgn_analysis_work(M, n, d));
    if (!w) return LGN_ERR_ARG;
    lgn_filter f = {.variant = variant, .center = center, .adaptive = adaptive, .inflation = inflation,
                    .rho2_variance = rho2_variance, .rho2 = *rho2};
    int rc = lgn_analysis(M, n, d, E, Y, y, R, Z, &f, Ea, d_used, variant_used, l_used, w);
    *rho2 = f.rho2;
    free(w);
    return rc;
}

lgn_session *lgn_session_new(const lgn_settings *st, char *error, int len) {
    lgn_session *s = malloc(sizeof *s);
    if (!s) return NULL;
    if (lgn_session_init(s, &LGN_MODEL, st)) {
        for (int i = 0; i + 1 < len && s->error[i]; ++i) error[i] = s->error[i], error[i + 1] = 0;
        free(s);
        return NULL;
    }
    return s;
}

void lgn_session_delete(lgn_session *s) {
    lgn_session_free(s);
    free(s);
}
