/* A minimal FMI 2 co-simulation host in C (no Python in the process): loads an FMU's binary,
 * sets String/Real/Integer start values given as "s:VR=text", "r:VR=number", "i:VR=number",
 * initialises, steps N times at H and prints the Real output VR_OUT and every status.
 * Usage: c_host BINARY GUID RESOURCE_URI N H VR_OUT [start values...]
 * At the end it prints "maps libpython N": how many lines of /proc/self/maps name libpython.
 * Used by test_system_host.py and tests/native to show the FMUs load outside a Python host. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *C;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*alloc)(size_t, size_t);
    void (*freem)(void *);
    void *step_finished;
    void *env;
} Callbacks;

static void logger(void *env, const char *name, int status, const char *cat, const char *msg, ...) {
    va_list ap;
    (void)env;
    printf("log %s status=%d [%s] ", name, status, cat ? cat : "");
    va_start(ap, msg);
    vprintf(msg, ap);
    va_end(ap);
    printf("\n");
}

int main(int argc, char **argv) {
    if (argc < 7) return 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 3; }
    C (*inst)(const char *, int, const char *, const char *, const Callbacks *, int, int) = dlsym(lib, "fmi2Instantiate");
    int (*setup)(C, int, double, double, int, double) = dlsym(lib, "fmi2SetupExperiment");
    int (*enter)(C) = dlsym(lib, "fmi2EnterInitializationMode");
    int (*exit_)(C) = dlsym(lib, "fmi2ExitInitializationMode");
    int (*setS)(C, const unsigned *, size_t, const char *const *) = dlsym(lib, "fmi2SetString");
    int (*setR)(C, const unsigned *, size_t, const double *) = dlsym(lib, "fmi2SetReal");
    int (*setI)(C, const unsigned *, size_t, const int *) = dlsym(lib, "fmi2SetInteger");
    int (*getR)(C, const unsigned *, size_t, double *) = dlsym(lib, "fmi2GetReal");
    int (*step)(C, double, double, int) = dlsym(lib, "fmi2DoStep");
    int (*term)(C) = dlsym(lib, "fmi2Terminate");
    void (*freei)(C) = dlsym(lib, "fmi2FreeInstance");
    Callbacks cb = {logger, calloc, free, NULL, NULL};
    C c = inst("c-host", 1, argv[2], argv[3], &cb, 0, 0);
    if (!c) { printf("instantiate failed\n"); return 4; }
    int n = atoi(argv[4]);
    double h = atof(argv[5]);
    unsigned out = (unsigned)atoi(argv[6]);
    printf("setup %d\n", setup(c, 0, 0.0, 0.0, 0, 0.0));
    printf("enter %d\n", enter(c));
    for (int a = 7; a < argc; ++a) {
        char kind = argv[a][0];
        unsigned vr = (unsigned)strtoul(argv[a] + 2, NULL, 10);
        const char *val = strchr(argv[a], '=') + 1;
        int st = -1;
        if (kind == 's') st = setS(c, &vr, 1, &val);
        if (kind == 'r') { double v = atof(val); st = setR(c, &vr, 1, &v); }
        if (kind == 'i') { int v = atoi(val); st = setI(c, &vr, 1, &v); }
        printf("set %s -> %d\n", argv[a], st);
    }
    printf("exit %d\n", exit_(c));
    for (int k = 0; k < n; ++k) {
        int st = step(c, k * h, h, 1);
        double v = 0.0;
        getR(c, &out, 1, &v);
        printf("step %d status=%d out=%.17g\n", k + 1, st, v);
    }
    int mapped = 0;
    char line[4096];
    FILE *maps = fopen("/proc/self/maps", "r");
    while (maps && fgets(line, sizeof line, maps))
        if (strstr(line, "libpython")) ++mapped;
    if (maps) fclose(maps);
    printf("maps libpython %d\n", mapped);
    term(c);
    freei(c);
    return 0;
}
