/* FMI 2.0 co-simulation interface of the native estimator (LatentGustEstimatorC).
 *
 * One state table and one guard: every fmi2 function has a row naming the states it may be
 * called in; `allowed` checks it and logs "fmi2X called in state Y" with fmi2Error otherwise
 * (the pattern of the Modelica Association's Reference-FMUs). One fmi2DoStep = one forecast–
 * analysis cycle (lgn_session_step) with the inputs Cp[1..11] (physical; NaN: missing); the
 * step must equal the model's Δt; a cycle that dropped readings (gate, stuck sensor) or found the
 * ensemble collapsed logs why and returns fmi2Warning, a diverged one fmi2Error. Value references,
 * parameter start values and string choices come from the generated lgn_vars.h (the signal table). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lgn.h"
#include "lgn_vars.h"

#define EXPORT __attribute__((visibility("default")))

/* the FMI 2.0 platform types (fmi2TypesPlatform.h, "default") */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ---------------------------------------------------------------- the state table */
enum {
    INSTANTIATED = 1 << 0, INITIALISATION = 1 << 1, STEP = 1 << 2, TERMINATED = 1 << 3, ERROR = 1 << 4,
    FATAL = 1 << 5
};
#define ALIVE (INSTANTIATED | INITIALISATION | STEP | TERMINATED | ERROR)
enum {
    F_SetDebugLogging, F_SetupExperiment, F_EnterInitializationMode, F_ExitInitializationMode, F_Terminate, F_Reset,
    F_GetReal, F_GetInteger, F_GetBoolean, F_GetString, F_SetReal, F_SetInteger, F_SetBoolean, F_SetString,
    F_FMUstate, F_GetDirectionalDerivative, F_SetRealInputDerivatives, F_GetRealOutputDerivatives, F_DoStep,
    F_CancelStep, F_GetStatus, F_COUNT
};
static const struct {
    const char *name;
    int states;
} TABLE[F_COUNT] = {
    [F_SetDebugLogging] = {"fmi2SetDebugLogging", ALIVE},
    [F_SetupExperiment] = {"fmi2SetupExperiment", INSTANTIATED},
    [F_EnterInitializationMode] = {"fmi2EnterInitializationMode", INSTANTIATED},
    [F_ExitInitializationMode] = {"fmi2ExitInitializationMode", INITIALISATION},
    [F_Terminate] = {"fmi2Terminate", STEP | ERROR},
    [F_Reset] = {"fmi2Reset", ALIVE},
    [F_GetReal] = {"fmi2GetReal", INITIALISATION | STEP | TERMINATED | ERROR},
    [F_GetInteger] = {"fmi2GetInteger", INITIALISATION | STEP | TERMINATED | ERROR},
    [F_GetBoolean] = {"fmi2GetBoolean", INITIALISATION | STEP | TERMINATED | ERROR},
    [F_GetString] = {"fmi2GetString", INITIALISATION | STEP | TERMINATED | ERROR},
    [F_SetReal] = {"fmi2SetReal", INSTANTIATED | INITIALISATION | STEP},
    [F_SetInteger] = {"fmi2SetInteger", INSTANTIATED | INITIALISATION | STEP},
    [F_SetBoolean] = {"fmi2SetBoolean", INSTANTIATED | INITIALISATION | STEP},
    [F_SetString] = {"fmi2SetString", INSTANTIATED | INITIALISATION | STEP},
    [F_FMUstate] = {"fmi2 FMU-state functions (canGetAndSetFMUstate=false)", 0},
    [F_GetDirectionalDerivative] = {"fmi2GetDirectionalDerivative (not provided)", 0},
    [F_SetRealInputDerivatives] = {"fmi2SetRealInputDerivatives (not provided)", 0},
    [F_GetRealOutputDerivatives] = {"fmi2GetRealOutputDerivatives (not provided)", 0},
    [F_DoStep] = {"fmi2DoStep", STEP},
    [F_CancelStep] = {"fmi2CancelStep (doStep is synchronous)", 0},
    [F_GetStatus] = {"fmi2Get*Status (doStep is synchronous)", 0},
};

static const char *state_name(int s) {
    switch (s) {
    case INSTANTIATED: return "instantiated";
    case INITIALISATION: return "initialisation mode";
    case STEP: return "step mode";
    case TERMINATED: return "terminated";
    case ERROR: return "error";
    default: return "fatal";
    }
}

typedef struct {
    fmi2CallbackFunctions cb;
    char name[128];
    int state, logging, have_session;
    lgn_settings set;
    char variant[16], adaptive[16];
    double cp[LGN_N_SENSORS];
    lgn_session ses;
} Comp;

static void logf_(Comp *c, fmi2Status st, const char *cat, const char *fmt, ...) {
    if (!c->cb.logger || (st == fmi2OK && !c->logging)) return;
    char msg[512], esc[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    size_t j = 0; /* the message is the logger's format: hosts that format and hosts that do not both read it */
    for (size_t i = 0; msg[i] && j + 2 < sizeof esc; ++i) {
        if (msg[i] == '%') esc[j++] = '%';
        esc[j++] = msg[i];
    }
    esc[j] = 0;
    c->cb.logger(c->cb.componentEnvironment, c->name, st, cat, esc);
}

/* the one guard */
static int allowed(Comp *c, int fn) {
    if (!c) return 0;
    if (TABLE[fn].states & c->state) return 1;
    logf_(c, fmi2Error, "logStatusError", "%s called in state %s%s", TABLE[fn].name, state_name(c->state),
          TABLE[fn].states ? "" : ": not supported by this FMU");
    return 0;
}

static const char *VARIANTS[] = LGN_CHOICES_VARIANT;            /* index = LGN_AUTO, LGN_SENKF, LGN_ES_ENKF */
static const char *ADAPTIVE[] = LGN_CHOICES_ADAPTIVE_INFLATION;  /* index = LGN_INFL_FIXED, _ENKF_N, _INNOVATION */

static void defaults(Comp *c) { /* the start values of the model description (the signal table's defaults) */
    c->set = (lgn_settings){.M = LGN_START_ENSEMBLE_SIZE, .model_error = LGN_START_MODEL_ERROR,
                            .center = LGN_START_CENTER_PERTURBATIONS, .noise_variance_cp = LGN_START_NOISE_VARIANCE_CP,
                            .inflation = LGN_START_INFLATION, .initial_bias = LGN_START_INITIAL_BIAS,
                            .initial_variance = LGN_START_INITIAL_VARIANCE,
                            .process_noise_variance = LGN_START_PROCESS_NOISE_VARIANCE, .seed = LGN_START_SEED,
                            .innovation_gate = LGN_START_INNOVATION_GATE,
                            .collapse_fraction = LGN_START_COLLAPSE_FRACTION,
                            .inflation_variance = LGN_START_INFLATION_VARIANCE, .stuck_cycles = LGN_START_STUCK_CYCLES,
                            .predictive_error = LGN_START_PREDICTIVE_ERROR,
                            .recovery_ratio = LGN_START_RECOVERY_RATIO};
    snprintf(c->variant, sizeof c->variant, "%s", LGN_START_VARIANT);
    snprintf(c->adaptive, sizeof c->adaptive, "%s", LGN_START_ADAPTIVE_INFLATION);
    for (int j = 0; j < LGN_N_SENSORS; ++j) c->cp[j] = NAN;
}

/* ---------------------------------------------------------------- life cycle */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Comp tmp = {0};
    if (cb) tmp.cb = *cb;
    snprintf(tmp.name, sizeof tmp.name, "%s", name ? name : "?");
    if (type != fmi2CoSimulation) {
        logf_(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: fmuType %d: this FMU is co-simulation only", type);
        return NULL;
    }
    if (!guid || strcmp(guid, LGN_GUID) != 0) {
        logf_(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: GUID %s does not match the binary's %s",
              guid ? guid : "(null)", LGN_GUID);
        return NULL;
    }
    Comp *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    *c = tmp;
    c->state = INSTANTIATED;
    c->logging = logging;
    defaults(c);
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component comp) {
    Comp *c = comp;
    if (!c) return;
    if (c->have_session) lgn_session_free(&c->ses);
    free(c);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    Comp *c = comp;
    if (!allowed(c, F_SetDebugLogging)) return fmi2Error;
    c->logging = on;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real t0,
                                      fmi2Boolean stop_defined, fmi2Real stop) {
    return allowed(comp, F_SetupExperiment) ? fmi2OK : fmi2Error;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Comp *c = comp;
    if (!allowed(c, F_EnterInitializationMode)) return fmi2Error;
    c->state = INITIALISATION;
    return fmi2OK;
}

/* the index of value among choices, or −1 with a named error */
static int choice(Comp *c, const char *name, const char *value, const char **choices, int n) {
    char list[128];
    size_t p = 0;
    for (int i = 0; i < n; ++i) {
        if (!strcmp(value, choices[i])) return i;
        p += (size_t)snprintf(list + p, sizeof list - p, "%s'%s'", i ? ", " : "", choices[i]);
        if (p >= sizeof list) p = sizeof list - 1;
    }
    logf_(c, fmi2Error, "logStatusError", "ConfigError: %s: got '%s', expected one of %s", name, value, list);
    return -1;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Comp *c = comp;
    if (!allowed(c, F_ExitInitializationMode)) return fmi2Error;
    c->set.variant = choice(c, "variant", c->variant, VARIANTS, LGN_N_CHOICES_VARIANT);
    c->set.adaptive = choice(c, "adaptive_inflation", c->adaptive, ADAPTIVE, LGN_N_CHOICES_ADAPTIVE_INFLATION);
    if (c->set.variant < 0 || c->set.adaptive < 0) {
        c->state = ERROR;
        return fmi2Error;
    }
    if (lgn_session_init(&c->ses, &LGN_MODEL, &c->set)) {
        c->state = ERROR;
        logf_(c, fmi2Error, "logStatusError", "ConfigError: %s", c->ses.error);
        return fmi2Error;
    }
    c->have_session = 1;
    c->state = STEP;
    return fmi2OK;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component comp) {
    Comp *c = comp;
    if (!allowed(c, F_Terminate)) return fmi2Error;
    c->state = TERMINATED;
    return fmi2OK;
}

EXPORT fmi2Status fmi2Reset(fmi2Component comp) {
    Comp *c = comp;
    if (!allowed(c, F_Reset)) return fmi2Error;
    if (c->have_session) lgn_session_free(&c->ses);
    c->have_session = 0;
    defaults(c);
    c->state = INSTANTIATED;
    return fmi2OK;
}

/* ---------------------------------------------------------------- variables */
static int is_parameter(fmi2ValueReference vr, int type) { /* type: 0 Real, 1 Integer, 2 Boolean, 3 String */
    switch (type) {
    case 0: return vr >= VR_NOISE_VARIANCE_CP && vr <= VR_RECOVERY_RATIO;
    case 1: return vr == VR_ENSEMBLE_SIZE || vr == VR_SEED || vr == VR_STUCK_CYCLES;
    case 2: return vr == VR_MODEL_ERROR || vr == VR_CENTER_PERTURBATIONS || vr == VR_PREDICTIVE_ERROR;
    default: return vr == VR_VARIANT || vr == VR_ADAPTIVE_INFLATION;
    }
}

static fmi2Status fixed_parameter(Comp *c, const char *fn, fmi2ValueReference vr) {
    logf_(c, fmi2Error, "logStatusError", "%s: parameter (value reference %u) is fixed: it can be set only before "
          "fmi2ExitInitializationMode (state: %s)", fn, vr, state_name(c->state));
    return fmi2Error;
}

static fmi2Status unknown(Comp *c, const char *fn, fmi2ValueReference vr) {
    logf_(c, fmi2Error, "logStatusError", "%s: no variable with value reference %u that can be used here", fn, vr);
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Comp *c = comp;
    if (!allowed(c, F_GetReal)) return fmi2Error;
    const lgn_session *s = c->have_session ? &c->ses : NULL;
    for (size_t i = 0; i < nvr; ++i) {
        fmi2ValueReference r = vr[i];
        double v;
        if (r >= VR_CP_IN_0 && r <= VR_CP_IN_10) v = c->cp[r - VR_CP_IN_0];
        else if (r >= VR_LOAD_MEAN_0 && r <= VR_LOAD_STD_3)
            v = s ? ((r - VR_LOAD_MEAN_0) % 2 ? s->load_std : s->load_mean)[(r - VR_LOAD_MEAN_0) / 2] : 0.0;
        else if (r >= VR_CP_MEAN_0 && r <= VR_CP_MEAN_10) v = s ? s->cp_mean[r - VR_CP_MEAN_0] : 0.0;
        else if (r >= VR_CP_STD_0 && r <= VR_CP_STD_10) v = s ? s->cp_std[r - VR_CP_STD_0] : 0.0;
        else if (r >= VR_XI_MEAN_0 && r <= VR_XI_MEAN_15)
            v = s && (int)(r - VR_XI_MEAN_0) < LGN_MODEL.n ? s->xi_mean[r - VR_XI_MEAN_0] : 0.0;
        else if (r >= VR_XI_STD_0 && r <= VR_XI_STD_15)
            v = s && (int)(r - VR_XI_STD_0) < LGN_MODEL.n ? s->xi_std[r - VR_XI_STD_0] : 0.0;
        else switch (r) {
            case VR_INNOVATION_RMS: v = s ? s->innovation_rms : 0.0; break;
            case VR_SPREAD: v = s ? s->spread : 0.0; break;
            case VR_PRIOR_INFLATION: v = s ? s->prior_inflation : 1.0; break; /* the start value before a run */
            case VR_INNOVATION_GATE: v = c->set.innovation_gate; break;
            case VR_COLLAPSE_FRACTION: v = c->set.collapse_fraction; break;
            case VR_INFLATION_VARIANCE: v = c->set.inflation_variance; break;
            case VR_RECOVERY_RATIO: v = c->set.recovery_ratio; break;
            case VR_MODEL_DT: v = LGN_MODEL.dt; break;
            case VR_NOISE_VARIANCE_CP: v = c->set.noise_variance_cp; break;
            case VR_PROCESS_NOISE_VARIANCE: v = c->set.process_noise_variance; break;
            case VR_INFLATION: v = c->set.inflation; break;
            case VR_INITIAL_BIAS: v = c->set.initial_bias; break;
            case VR_INITIAL_VARIANCE: v = c->set.initial_variance; break;
            default: return unknown(c, "fmi2GetReal", r);
            }
        value[i] = v;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Comp *c = comp;
    if (!allowed(c, F_GetInteger)) return fmi2Error;
    const lgn_session *s = c->have_session ? &c->ses : NULL;
    for (size_t i = 0; i < nvr; ++i) switch (vr[i]) {
        case VR_ENSEMBLE_SIZE: value[i] = c->set.M; break;
        case VR_SEED: value[i] = (fmi2Integer)c->set.seed; break;
        case VR_LATENT_DIM: value[i] = LGN_MODEL.n; break;
        case VR_N_SLICES: value[i] = 0; break;
        case VR_N_ASSIMILATED: value[i] = s ? s->n_assimilated : 0; break;
        case VR_CYCLE: value[i] = s ? s->k : 0; break;
        case VR_GRAMIAN_RANK: value[i] = s ? s->gramian_rank : 0; break;
        case VR_STUCK_CYCLES: value[i] = c->set.stuck_cycles; break;
        case VR_N_REJECTED: value[i] = s ? s->n_rejected + s->n_stuck : 0; break; /* gate and stuck */
        case VR_REJECTED_TOTAL: value[i] = s ? s->rejected_total : 0; break;
        case VR_ENSEMBLE_STATUS: value[i] = s ? s->status : 0; break;
        case VR_RECOVERIES: value[i] = s ? s->recoveries : 0; break;
        default: return unknown(c, "fmi2GetInteger", vr[i]);
        }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Comp *c = comp;
    if (!allowed(c, F_GetBoolean)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] == VR_MODEL_ERROR) value[i] = c->set.model_error;
        else if (vr[i] == VR_CENTER_PERTURBATIONS) value[i] = c->set.center;
        else if (vr[i] == VR_PREDICTIVE_ERROR) value[i] = c->set.predictive_error;
        else return unknown(c, "fmi2GetBoolean", vr[i]);
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    Comp *c = comp;
    if (!allowed(c, F_GetString)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) switch (vr[i]) {
        case VR_VARIANT: value[i] = c->variant; break;
        case VR_ADAPTIVE_INFLATION: value[i] = c->adaptive; break;
        case VR_CARD_DIGEST: value[i] = LGN_MODEL.card_digest; break;
        case VR_CARD_SUMMARY: value[i] = LGN_MODEL.card_summary; break;
        default: return unknown(c, "fmi2GetString", vr[i]);
        }
    return fmi2OK;
}

#define PARAMETERS_OPEN(c) ((c)->state & (INSTANTIATED | INITIALISATION))

EXPORT fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Comp *c = comp;
    if (!allowed(c, F_SetReal)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        fmi2ValueReference r = vr[i];
        if (r >= VR_CP_IN_0 && r <= VR_CP_IN_10) {
            c->cp[r - VR_CP_IN_0] = value[i];
            continue;
        }
        if (!is_parameter(r, 0)) return unknown(c, "fmi2SetReal", r);
        if (!PARAMETERS_OPEN(c)) return fixed_parameter(c, "fmi2SetReal", r);
        switch (r) {
        case VR_NOISE_VARIANCE_CP: c->set.noise_variance_cp = value[i]; break;
        case VR_PROCESS_NOISE_VARIANCE: c->set.process_noise_variance = value[i]; break;
        case VR_INFLATION: c->set.inflation = value[i]; break;
        case VR_INITIAL_BIAS: c->set.initial_bias = value[i]; break;
        case VR_INNOVATION_GATE: c->set.innovation_gate = value[i]; break;
        case VR_COLLAPSE_FRACTION: c->set.collapse_fraction = value[i]; break;
        case VR_INFLATION_VARIANCE: c->set.inflation_variance = value[i]; break;
        case VR_RECOVERY_RATIO: c->set.recovery_ratio = value[i]; break;
        default: c->set.initial_variance = value[i]; break;
        }
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[]) {
    Comp *c = comp;
    if (!allowed(c, F_SetInteger)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (!is_parameter(vr[i], 1)) return unknown(c, "fmi2SetInteger", vr[i]);
        if (!PARAMETERS_OPEN(c)) return fixed_parameter(c, "fmi2SetInteger", vr[i]);
        if (vr[i] == VR_ENSEMBLE_SIZE) c->set.M = value[i];
        else if (value[i] < 0) {
            logf_(c, fmi2Error, "logStatusError", "fmi2SetInteger: %s = %d: expected an integer >= 0",
                  vr[i] == VR_SEED ? "seed" : "stuck_cycles", value[i]);
            return fmi2Error;
        } else if (vr[i] == VR_SEED) c->set.seed = (uint64_t)value[i];
        else c->set.stuck_cycles = value[i];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[]) {
    Comp *c = comp;
    if (!allowed(c, F_SetBoolean)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (!is_parameter(vr[i], 2)) return unknown(c, "fmi2SetBoolean", vr[i]);
        if (!PARAMETERS_OPEN(c)) return fixed_parameter(c, "fmi2SetBoolean", vr[i]);
        if (vr[i] == VR_MODEL_ERROR) c->set.model_error = value[i] != 0;
        else if (vr[i] == VR_PREDICTIVE_ERROR) c->set.predictive_error = value[i] != 0;
        else c->set.center = value[i] != 0;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                const fmi2String value[]) {
    Comp *c = comp;
    if (!allowed(c, F_SetString)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (!is_parameter(vr[i], 3)) return unknown(c, "fmi2SetString", vr[i]);
        if (!PARAMETERS_OPEN(c)) return fixed_parameter(c, "fmi2SetString", vr[i]);
        char *dst = vr[i] == VR_VARIANT ? c->variant : c->adaptive;
        snprintf(dst, sizeof c->variant, "%s", value[i] ? value[i] : "");
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- stepping */
EXPORT fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Comp *c = comp;
    if (!allowed(c, F_DoStep)) return fmi2Error;
    if (!(fabs(h - LGN_MODEL.dt) <= 1e-9 * LGN_MODEL.dt)) {
        logf_(c, fmi2Error, "logStatusError", "fmi2DoStep: communication step %.17g differs from the model's forecast "
              "step model_dt = %.17g (one doStep is one filter cycle)", h, LGN_MODEL.dt);
        return fmi2Error;
    }
    if (lgn_session_step(&c->ses, c->cp)) {
        c->state = ERROR;
        logf_(c, fmi2Error, "logStatusError", "%s", c->ses.error);
        return fmi2Error;
    }
    for (int i = 0; i < c->ses.n_messages; ++i) /* dropped readings, a collapsed ensemble */
        logf_(c, fmi2Warning, "logStatusWarning", "%s", c->ses.messages[i]);
    return c->ses.n_messages ? fmi2Warning : fmi2OK;
}

/* ---------------------------------------------------------------- not provided */
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { allowed(c, F_FMUstate); return fmi2Error; }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { allowed(c, F_FMUstate); return fmi2Error; }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { allowed(c, F_FMUstate); return fmi2Error; }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    allowed(c, F_FMUstate);
    return fmi2Error;
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    allowed(c, F_FMUstate);
    return fmi2Error;
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    allowed(c, F_FMUstate);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real dz[]) {
    allowed(c, F_GetDirectionalDerivative);
    return fmi2Error;
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real value[]) {
    allowed(c, F_SetRealInputDerivatives);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real value[]) {
    allowed(c, F_GetRealOutputDerivatives);
    return fmi2Error;
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { allowed(c, F_CancelStep); return fmi2Error; }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    allowed(c, F_GetStatus);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    allowed(c, F_GetStatus);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    allowed(c, F_GetStatus);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    allowed(c, F_GetStatus);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    allowed(c, F_GetStatus);
    return fmi2Error;
}
