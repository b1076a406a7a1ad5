/*
 * Minimal FMI 2.0 co-simulation host in C, used by tests/fmu/test_fmu_c_host.py to show that the softroll
 * FMUs run outside Python tools.
 *
 *   host -m MODEL_ID -u GUID -d STEP_SIZE -n STEPS [-t START] [-s VR=VALUE]... [-b VR=0|1]... [-g VR]... FMU_DIR
 *
 * FMU_DIR is an extracted FMU. The host dlopens FMU_DIR/binaries/linux64/MODEL_ID.so, instantiates it
 * (resources as a file:// URI, loggingOn, a logger printing to stderr), sets each -s Real and -b Boolean
 * before initialisation (parameters, inputs), runs setup / enter / exit initialisation and STEPS fmi2DoStep
 * calls of STEP_SIZE [s], and prints "time value..." of the -g Reals on stdout at the start and after every
 * step. Value references and GUID come from modelDescription.xml (the caller reads them).
 *
 * Exit status: 0 on success, 1 if an FMI call returned fmi2Discard, fmi2Error, fmi2Fatal or fmi2Pending
 * (warnings are logged, not fatal), 2 on a usage or loading error.
 *
 * Once the FMU is loaded the host ends with _exit(), skipping exit handlers and library destructors:
 * pythonfmu 0.7.0 releases its interpreter state twice at unload (the static std::shared_ptr's destructor,
 * then its __attribute__((destructor)) assigns nullptr to the destroyed pointer), which corrupts the heap
 * and can abort the host after a clean run ("free(): corrupted unsorted chunks", SIGABRT).
 *
 * A pythonfmu FMU's binary is not linked against libpython (its Py* symbols are undefined), so a C host
 * must have libpython loaded globally first, e.g. LD_PRELOAD=libpython3.X.so.1.0; PYTHONHOME pins the
 * embedded interpreter's standard library and PYTHONPATH adds numpy/scipy (see docs/using-fmus.md).
 *
 * Build: gcc -std=c99 -Wall -Wextra -O1 -o host host.c -ldl
 */
#define _XOPEN_SOURCE 700 /* realpath, getopt */

#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* ---- the FMI 2.0 types used here (fmi2TypesPlatform.h / fmi2FunctionTypes.h, default platform) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
#define fmi2True 1
#define fmi2False 0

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

typedef const char *(*fmi2GetVersionTYPE)(void);
typedef const char *(*fmi2GetTypesPlatformTYPE)(void);
typedef fmi2Component (*fmi2InstantiateTYPE)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*fmi2SetupExperimentTYPE)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,
                                              fmi2Real);
typedef fmi2Status (*fmi2ComponentCallTYPE)(fmi2Component); /* enter/exit initialisation, terminate */
typedef void (*fmi2FreeInstanceTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
typedef fmi2Status (*fmi2SetBooleanTYPE)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]);
typedef fmi2Status (*fmi2GetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
typedef fmi2Status (*fmi2DoStepTYPE)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

#define MAX_VARS 64

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (s >= fmi2OK && s <= fmi2Pending) ? names[s] : "unknown status";
}

/* FMI logger. pythonfmu passes the finished message (no format arguments), so it is printed as is, as FMPy
 * does, rather than used as a printf format. */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    fprintf(stderr, "[%s] %s (%s): %s\n", status_name(status), instance ? instance : "?",
            category ? category : "", message ? message : "");
}

static void usage(void)
{
    fprintf(stderr, "usage: host -m MODEL_ID -u GUID -d STEP_SIZE -n STEPS [-t START] [-s VR=VALUE]... "
                    "[-b VR=0|1]... [-g VR]... FMU_DIR\n");
}

static int parse_vr(const char *text, fmi2ValueReference *vr)
{
    char *end;
    unsigned long value = strtoul(text, &end, 10);
    if (end == text || value > UINT_MAX) return 0;
    *vr = (fmi2ValueReference)value;
    return *end == '\0' || *end == '=';
}

/* End the process once the FMU library is loaded (see the header comment). */
static int finish(int code)
{
    fflush(stdout);
    fflush(stderr);
    _exit(code);
}

static void *symbol(void *library, const char *name)
{
    void *f = dlsym(library, name);
    if (!f) fprintf(stderr, "host: %s not exported by the FMU binary: %s\n", name, dlerror());
    return f;
}

int main(int argc, char **argv)
{
    const char *model = NULL, *guid = NULL;
    double dt = 0.0, start = 0.0;
    long steps = -1;
    fmi2ValueReference set_vr[MAX_VARS], bool_vr[MAX_VARS], get_vr[MAX_VARS];
    fmi2Real set_value[MAX_VARS], got[MAX_VARS];
    fmi2Boolean bool_value[MAX_VARS];
    size_t n_set = 0, n_bool = 0, n_get = 0;
    int opt;
    while ((opt = getopt(argc, argv, "m:u:d:n:t:s:b:g:")) != -1) {
        char *end = NULL;
        switch (opt) {
        case 'm': model = optarg; break;
        case 'u': guid = optarg; break;
        case 'd': dt = strtod(optarg, &end); break;
        case 'n': steps = strtol(optarg, &end, 10); break;
        case 't': start = strtod(optarg, &end); break;
        case 's':
            if (n_set == MAX_VARS || !parse_vr(optarg, &set_vr[n_set]) || !strchr(optarg, '=')) {
                fprintf(stderr, "host: -s needs VR=VALUE (at most %d), got '%s'\n", MAX_VARS, optarg);
                return 2;
            }
            set_value[n_set] = strtod(strchr(optarg, '=') + 1, &end);
            n_set++;
            break;
        case 'b':
            if (n_bool == MAX_VARS || !parse_vr(optarg, &bool_vr[n_bool]) || !strchr(optarg, '=') ||
                strspn(strchr(optarg, '=') + 1, "01") != 1 || strchr(optarg, '=')[2] != '\0') {
                fprintf(stderr, "host: -b needs VR=0 or VR=1 (at most %d), got '%s'\n", MAX_VARS, optarg);
                return 2;
            }
            bool_value[n_bool++] = strchr(optarg, '=')[1] == '1' ? fmi2True : fmi2False;
            break;
        case 'g':
            if (n_get == MAX_VARS || !parse_vr(optarg, &get_vr[n_get]) || strchr(optarg, '=')) {
                fprintf(stderr, "host: -g needs a value reference (at most %d), got '%s'\n", MAX_VARS, optarg);
                return 2;
            }
            n_get++;
            break;
        default: usage(); return 2;
        }
        if (end && *end != '\0') {
            fprintf(stderr, "host: -%c needs a number, got '%s'\n", opt, optarg);
            return 2;
        }
    }
    if (!model || !guid || !(dt > 0.0) || steps < 0 || optind != argc - 1) {
        usage();
        return 2;
    }

    char fmu_dir[PATH_MAX], binary[PATH_MAX + 64], uri[3 * PATH_MAX + 32];
    if (!realpath(argv[optind], fmu_dir)) {
        fprintf(stderr, "host: FMU folder '%s' not found\n", argv[optind]);
        return 2;
    }
    snprintf(binary, sizeof binary, "%s/binaries/linux64/%s.so", fmu_dir, model);
    /* file:// URI of resources/; pythonfmu decodes only %20, so only spaces are escaped */
    size_t k = (size_t)snprintf(uri, sizeof uri, "file://");
    for (const char *c = fmu_dir; *c; c++)
        k += (size_t)snprintf(uri + k, sizeof uri - k, *c == ' ' ? "%%20" : "%c", *c);
    snprintf(uri + k, sizeof uri - k, "/resources");

    void *library = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        fprintf(stderr, "host: cannot load %s: %s\n(a pythonfmu FMU needs libpython loaded first, e.g. "
                        "LD_PRELOAD=libpython3.X.so.1.0)\n", binary, dlerror());
        return 2;
    }
    fmi2GetVersionTYPE get_version = (fmi2GetVersionTYPE)symbol(library, "fmi2GetVersion");
    fmi2GetTypesPlatformTYPE get_platform = (fmi2GetTypesPlatformTYPE)symbol(library, "fmi2GetTypesPlatform");
    fmi2InstantiateTYPE instantiate = (fmi2InstantiateTYPE)symbol(library, "fmi2Instantiate");
    fmi2SetupExperimentTYPE setup = (fmi2SetupExperimentTYPE)symbol(library, "fmi2SetupExperiment");
    fmi2ComponentCallTYPE enter_init = (fmi2ComponentCallTYPE)symbol(library, "fmi2EnterInitializationMode");
    fmi2ComponentCallTYPE exit_init = (fmi2ComponentCallTYPE)symbol(library, "fmi2ExitInitializationMode");
    fmi2ComponentCallTYPE terminate = (fmi2ComponentCallTYPE)symbol(library, "fmi2Terminate");
    fmi2FreeInstanceTYPE free_instance = (fmi2FreeInstanceTYPE)symbol(library, "fmi2FreeInstance");
    fmi2SetRealTYPE set_real = (fmi2SetRealTYPE)symbol(library, "fmi2SetReal");
    fmi2SetBooleanTYPE set_boolean = (fmi2SetBooleanTYPE)symbol(library, "fmi2SetBoolean");
    fmi2GetRealTYPE get_real = (fmi2GetRealTYPE)symbol(library, "fmi2GetReal");
    fmi2DoStepTYPE do_step = (fmi2DoStepTYPE)symbol(library, "fmi2DoStep");
    if (!get_version || !get_platform || !instantiate || !setup || !enter_init || !exit_init || !terminate ||
        !free_instance || !set_real || !set_boolean || !get_real || !do_step)
        return finish(2);
    if (strcmp(get_version(), "2.0") != 0 || strcmp(get_platform(), "default") != 0) {
        fprintf(stderr, "host: FMI version %s, platform %s; expected 2.0, default\n", get_version(), get_platform());
        return finish(2);
    }

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c_host", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate of %s failed (resources %s)\n", model, uri);
        return finish(1);
    }

    /* Each call in turn; on a failure report it and stop, calling only what FMI 2.0 still allows. */
    fmi2Status s = fmi2OK;
    const char *failed = NULL;
    double t = start;
    long step = 0;
#define CALL(name, expr)                                                                                     \
    do {                                                                                                     \
        s = (expr);                                                                                          \
        if (s > fmi2Warning) { failed = name; goto done; }                                                   \
    } while (0)
    if (n_set) CALL("fmi2SetReal", set_real(c, set_vr, n_set, set_value));
    if (n_bool) CALL("fmi2SetBoolean", set_boolean(c, bool_vr, n_bool, bool_value));
    CALL("fmi2SetupExperiment", setup(c, fmi2False, 0.0, start, fmi2False, 0.0));
    CALL("fmi2EnterInitializationMode", enter_init(c));
    CALL("fmi2ExitInitializationMode", exit_init(c));
    for (;;) {
        if (n_get) CALL("fmi2GetReal", get_real(c, get_vr, n_get, got));
        printf("%.17g", t);
        for (size_t i = 0; i < n_get; i++) printf(" %.17g", got[i]);
        printf("\n");
        if (step == steps) break;
        CALL("fmi2DoStep", do_step(c, t, dt, fmi2True));
        step++;
        t = start + (double)step * dt; /* integer-counted time, no drift */
    }
    CALL("fmi2Terminate", terminate(c));
done:
    if (failed) fprintf(stderr, "host: %s at t = %.17g s returned %s\n", failed, t, status_name(s));
    if (failed && s == fmi2Discard) terminate(c);     /* a discarded step still allows terminate/free */
    if (s != fmi2Fatal) free_instance(c);             /* after fmi2Fatal no FMI call is allowed */
    return finish(failed ? 1 : 0); /* no dlclose: unloading runs the same faulty destructors */
#undef CALL
}
