/* FMI 2 status shim around a pythonfmu binary.
 *
 * pythonfmu 0.7 returns fmi2Fatal for every Python exception and fmi2Discard when do_step
 * returns False; both leave the instance usable here, and FMI 2 reserves fmi2Fatal for
 * "the model computations are irreparably corrupted". This library exports the fmi2 API,
 * loads the original pythonfmu binary (same folder, "<modelIdentifier>_pythonfmu.so") with
 * RTLD_LOCAL and forwards every call, mapping fmi2Fatal and fmi2Discard to fmi2Error, in the
 * returned status and in the status of the messages passed to the host's logger. A call during
 * which the slave logged a message of status fmi2Error returns fmi2Error (one that logged only
 * fmi2Warning messages returns fmi2Warning: a dropped reading, a collapsed ensemble); the adapters report
 * errors that way and never raise through pythonfmu (its exception path corrupts reference
 * counts: a later garbage collection crashes the host).
 * No physics, no Python: only status mapping. Built by orchestration/fmubuild/build.py. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

typedef struct {
    fmi2Component inner;
    int error_logged;            /* a message of status >= fmi2Error arrived during the current call */
    int warning_logged;          /* a message of status fmi2Warning arrived during the current call */
    int host_logging;            /* the host's loggingOn: fmi2OK messages are passed on only then */
    fmi2CallbackFunctions host;  /* the host's callbacks */
    fmi2CallbackFunctions mine;  /* what the inner binary gets */
} Shim;

static void *lib = NULL;

static fmi2Status map(fmi2Status s) { return (s == fmi2Fatal || s == fmi2Discard) ? fmi2Error : s; }

static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                        fmi2String message, ...) {
    Shim *s = (Shim *)env;
    if (s == NULL) return;
    if (status >= fmi2Error) s->error_logged = 1;
    if (status == fmi2Warning) s->warning_logged = 1;
    if (s->host.logger == NULL || (status == fmi2OK && !s->host_logging)) return;
    if (status == fmi2Fatal || status == fmi2Discard) {
        status = fmi2Error;
        if (category == NULL || category[0] == '\0') category = "logStatusError";
    }
    if (category == NULL) category = "logAll";
    /* pythonfmu passes finished text; hosts read the message as a printf format (C hosts) or as
       text (ctypes hosts cannot read varargs), so pass the text itself with any '%' doubled. */
    if (message == NULL) message = "";
    if (strchr(message, '%') == NULL) {
        s->host.logger(s->host.componentEnvironment, name, status, category, message);
        return;
    }
    size_t n = strlen(message);
    char *esc = (char *)malloc(2 * n + 1);
    if (esc == NULL) return;
    char *q = esc;
    for (const char *p = message; *p; ++p) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    s->host.logger(s->host.componentEnvironment, name, status, category, esc);
    free(esc);
}

#ifndef LIBPYTHON
#define LIBPYTHON "libpython3.so"
#endif

/* A host that is not a Python process has no Python C API loaded: load the interpreter's shared
   library globally before the pythonfmu binary (whose Py* symbols are unresolved): the path in
   $LATENTGUST_LIBPYTHON, else the library of the Python the FMU was built with (LIBPYTHON). */
static void ensure_libpython(void) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) return;
    const char *env = getenv("LATENTGUST_LIBPYTHON");
    const char *name = (env != NULL && env[0] != '\0') ? env : LIBPYTHON;
    if (dlopen(name, RTLD_NOW | RTLD_GLOBAL) == NULL)
        fprintf(stderr, "fmi2 shim: no Python C API in this process and cannot load %s (%s); set "
                        "LATENTGUST_LIBPYTHON to the libpython of the Python that has the FMU's packages\n",
                name, dlerror());
}

#ifdef PYSTATE_OFFSET
/* pythonfmu 0.7 releases its global `std::shared_ptr<PyState> pyState` twice at process exit:
   once by the static destructor, then again in its `finalizePythonInterpreter` destructor
   function, which decrements the reference count inside the already freed control block
   (a write into a free chunk: glibc aborts with "corrupted double-linked list" in some runs;
   valgrind: invalid read in finalizePythonInterpreter of a block freed by the exit handlers).
   The build reads the variable's offset in the binary (nm) into PYSTATE_OFFSET; this exit
   handler, registered after the binary is loaded (so it runs before both releases), empties
   the shared_ptr: both releases become no-ops and the interpreter state is left to the OS. */
static void *inner_base = NULL;

static void forget_pystate(void) {
    if (inner_base != NULL) memset((char *)inner_base + PYSTATE_OFFSET, 0, 2 * sizeof(void *));
}

static void guard_exit(void) {
    Dl_info self, in;
    void *f = dlsym(lib, "fmi2Instantiate");
    if (f == NULL || !dladdr(f, &in)) return;
    inner_base = in.dli_fbase;
    /* keep this library loaded to the end, so the handler stays valid after a host's dlclose */
    if (dladdr((void *)&map, &self) && self.dli_fname != NULL) dlopen(self.dli_fname, RTLD_NOW | RTLD_NODELETE);
    atexit(forget_pystate);
}
#else
static void guard_exit(void) {}
#endif

static void *sym(const char *name) {
    if (lib == NULL) {
        ensure_libpython();
        Dl_info info;
        if (!dladdr((void *)&map, &info) || info.dli_fname == NULL) return NULL;
        char path[4096];
        strncpy(path, info.dli_fname, sizeof path - 32);
        path[sizeof path - 32] = '\0';
        char *dot = strrchr(path, '.');
        char *slash = strrchr(path, '/');
        if (dot == NULL || (slash != NULL && dot < slash)) return NULL;
        strcpy(dot, "_pythonfmu.so");
        lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (lib == NULL) {
            fprintf(stderr, "fmi2 shim: cannot load %s: %s\n", path, dlerror());
            return NULL;
        }
        guard_exit();
    }
    return dlsym(lib, name);
}

#define INNER(s) (((Shim *)(s))->inner)
#define FWD(ret, name, params, args)                                                          \
    EXPORT ret name params {                                                                  \
        typedef ret(*fn_t) params;                                                            \
        static fn_t fn = NULL;                                                                \
        if (fn == NULL) fn = (fn_t)sym(#name);                                                \
        if (fn == NULL || c == NULL) return fmi2Error;                                        \
        ((Shim *)c)->error_logged = ((Shim *)c)->warning_logged = 0;                          \
        fmi2Status rc_ = map(fn args);                                                       \
        if (((Shim *)c)->error_logged && rc_ < fmi2Error) return fmi2Error;                   \
        return (((Shim *)c)->warning_logged && rc_ == fmi2OK) ? fmi2Warning : rc_;            \
    }

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    typedef fmi2Component (*fn_t)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                  fmi2Boolean, fmi2Boolean);
    fn_t fn = (fn_t)sym("fmi2Instantiate");
    if (fn == NULL) return NULL;
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (s == NULL) return NULL;
    if (functions != NULL) s->host = *functions;
    s->mine = s->host;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->host_logging = loggingOn;
    /* the inner binary always logs (pythonfmu drops every message otherwise, errors included) */
    s->inner = fn(instanceName, fmuType, guid, resourceLocation, &s->mine, visible, 1);
    if (s->inner == NULL) {
        free(s);
        return NULL;
    }
    return s;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    typedef void (*fn_t)(fmi2Component);
    fn_t fn = (fn_t)sym("fmi2FreeInstance");
    if (c == NULL) return;
    if (fn != NULL) fn(INNER(c));
    free(c);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)n;
    (void)cat;
    if (c == NULL) return fmi2Error;
    ((Shim *)c)->host_logging = on; /* the inner binary keeps logging: errors must reach the shim */
    return fmi2OK;
}
FWD(fmi2Status, fmi2SetupExperiment,
    (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef, fmi2Real stop),
    (INNER(c), tolDef, tol, t0, stopDef, stop))
FWD(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c), (INNER(c)))
FWD(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c), (INNER(c)))
FWD(fmi2Status, fmi2Terminate, (fmi2Component c), (INNER(c)))
FWD(fmi2Status, fmi2Reset, (fmi2Component c), (INNER(c)))
FWD(fmi2Status, fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
    (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
    (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
    (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
    (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
    (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2SetInteger,
    (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2SetBoolean,
    (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
    (INNER(c), vr, n, v))
FWD(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *st), (INNER(c), st))
FWD(fmi2Status, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate st), (INNER(c), st))
FWD(fmi2Status, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *st), (INNER(c), st))
FWD(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate st, size_t *n), (INNER(c), st, n))
FWD(fmi2Status, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t n),
    (INNER(c), st, b, n))
FWD(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *st),
    (INNER(c), b, n, st))
FWD(fmi2Status, fmi2GetDirectionalDerivative,
    (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz,
     const fmi2Real dv[], fmi2Real dz[]),
    (INNER(c), u, nu, z, nz, dv, dz))
FWD(fmi2Status, fmi2SetRealInputDerivatives,
    (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]),
    (INNER(c), vr, n, o, v))
FWD(fmi2Status, fmi2GetRealOutputDerivatives,
    (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]),
    (INNER(c), vr, n, o, v))
FWD(fmi2Status, fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (INNER(c), t, h, noPrior))
FWD(fmi2Status, fmi2CancelStep, (fmi2Component c), (INNER(c)))
FWD(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (INNER(c), k, v))
FWD(fmi2Status, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (INNER(c), k, v))
FWD(fmi2Status, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (INNER(c), k, v))
FWD(fmi2Status, fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (INNER(c), k, v))
FWD(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (INNER(c), k, v))
