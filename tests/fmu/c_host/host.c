/*
 * host.c - minimal FMI 2.0 co-simulation host in C, used by tests/fmu/test_fmu_c_host.py to run the softroll
 * FMUs (and softroll's native loader, fmu_src/native) the way an FMI tool does, outside Python.
 *
 * usage: host [-d DT] [-n STEPS] [-k AFTER] [-t START] [-f ORDER] [-l]
 *             [-s [I:]VR=VALUE]... [-b [I:]VR=0|1]... [-g [I:]VR]... DIR...
 *   DIR  an extracted FMU (modelDescription.xml, binaries/linux64/<modelIdentifier>.so, resources/)
 *   -d   communication step size [s] (default 1e-3; not checked, the FMU must refuse a bad one)
 *   -n   doSteps of every FMU before the first is freed (default 3)
 *   -k   doSteps of the FMUs still alive after each free (default 2)
 *   -t   start time [s] (default 0)
 *   -f   order in which the FMUs are freed: indices into DIR..., comma-separated (default 0,1,...)
 *   -l   loggingOn = fmi2True (errors are logged either way)
 *   -s   fmi2SetReal, -b fmi2SetBoolean of FMU I (default 0) before initialisation
 *   -g   a Real of FMU I (default 0) to print
 * Value references come from modelDescription.xml (the caller reads them); the host reads the
 * modelIdentifier and GUID there itself.
 *
 * Like any tool: dlopen, fmi2Instantiate (a file:// URI of resources/, every byte but A-Z a-z 0-9 - . _ ~ /
 * %-escaped; a logger printing to stderr), the sets, SetupExperiment, Enter/ExitInitializationMode, the
 * doSteps, then in the -f order fmi2Terminate, fmi2FreeInstance and dlclose, and a normal return from main,
 * so that exit handlers and library destructors run.
 *
 * stdout: "<modelIdentifier> <time> <-g values>..." after the initialisation and after each doStep of an
 * FMU, "host: freed <modelIdentifier>" after each free, "host: done, N failed calls" at the end. stderr: the
 * FMU's log and "host: <modelIdentifier>: <call> at t = <time> s returned <status>" for each status other
 * than fmi2OK. A status worse than fmi2Warning is a failed call. A failed set is reported and the host goes
 * on; any other failed call stops that FMU's calls but for what FMI 2.0 still allows at its free
 * (fmi2Terminate after fmi2Discard, fmi2FreeInstance unless fmi2Fatal).
 *
 * Exit status: 0 if no call failed, 1 if one did, 2 on a usage error or an FMU that cannot be loaded or
 * instantiated.
 *
 * Build: cc -std=c99 -Wall -Wextra -O1 -I<fmpy>/c-code -o host host.c -ldl   (fmpy's FMI 2.0 headers)
 */
#define _GNU_SOURCE /* realpath, getopt, strdup */

#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8
#define MAX_VARS 64

typedef struct {
    const char *dir;
    char id[256], guid[256];
    void *lib;
    fmi2Component c;                    /* NULL once freed */
    long steps;                         /* doSteps done: t = START + steps * DT, no drift */
    fmi2Status stopped;                 /* fmi2OK, or the status of the failed call that stopped it */
    size_t n_set, n_bool, n_get;
    fmi2ValueReference set_vr[MAX_VARS], bool_vr[MAX_VARS], get_vr[MAX_VARS];
    fmi2Real set_value[MAX_VARS], got[MAX_VARS];
    fmi2Boolean bool_value[MAX_VARS];
    fmi2GetVersionTYPE *get_version;
    fmi2GetTypesPlatformTYPE *get_platform;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Fmu;

static Fmu fmus[MAX_FMUS];
static int nfmus, failed;               /* failed: the number of failed calls */
static int logging = fmi2False;         /* -l */
static double dt = 1e-3, start;

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (unsigned)s <= fmi2Pending ? names[s] : "unknown status";
}

/* FMI logger: the message is a printf format (softroll's loader escapes '%'). */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    char text[4096];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "", ap);
    va_end(ap);
    fprintf(stderr, "[%s] %s (%s): %s\n", status_name(status), instance ? instance : "?",
            category ? category : "", text);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static double now(const Fmu *f) { return start + (double)f->steps * dt; }

/* Report a status other than fmi2OK; a failure (worse than fmi2Warning) is counted and, if `stops` or
 * fmi2Fatal, stops the FMU. Returns 1 for a failure. */
static int check(Fmu *f, const char *call, fmi2Status s, int stops)
{
    if (s != fmi2OK)
        fprintf(stderr, "host: %s: %s at t = %g s returned %s\n", f->id, call, now(f), status_name(s));
    if (s <= fmi2Warning)
        return 0;
    failed++;
    if ((stops || s == fmi2Fatal) && f->stopped == fmi2OK)
        f->stopped = s;
    return 1;
}

/* ------------------------------------------------------------------ command line */
static int usage(const char *why, const char *arg)
{
    fprintf(stderr, "host: %s%s%s\nusage: host [-d DT] [-n STEPS] [-k AFTER] [-t START] [-f ORDER] [-l] "
                    "[-s [I:]VR=VALUE]... [-b [I:]VR=0|1]... [-g [I:]VR]... DIR...\n",
            why, arg ? ": " : "", arg ? arg : "");
    return 2;
}

static int number(const char *text, double *value)
{
    char *end;
    *value = strtod(text, &end);
    return end != text && *end == '\0';
}

static int count(const char *text, long *value)
{
    char *end;
    *value = strtol(text, &end, 10);
    return end != text && *end == '\0' && *value >= 0;
}

/* "[I:]VR", then "=..." for -s/-b: the FMU (index I, default 0) and the value reference; *rest: what follows. */
static Fmu *variable(const char *text, fmi2ValueReference *vr, const char **rest)
{
    unsigned long i = 0, v;
    char *end;
    if (text[0] < '0' || text[0] > '9')
        return NULL;
    v = strtoul(text, &end, 10);
    if (*end == ':') {
        i = v;
        if (end[1] < '0' || end[1] > '9')
            return NULL;
        v = strtoul(end + 1, &end, 10);
    }
    if (i >= MAX_FMUS || v > UINT_MAX)
        return NULL;
    *vr = (fmi2ValueReference)v;
    *rest = end;
    return &fmus[i];
}

static int parse(int argc, char **argv, long *steps, long *after, int *order)
{
    int opt, norder = 0, i, k;
    long index;
    fmi2ValueReference vr;
    const char *rest;
    char *p, *end;
    Fmu *f;
    while ((opt = getopt(argc, argv, "d:n:k:t:f:ls:b:g:")) != -1) {
        switch (opt) {
        case 'd': if (!number(optarg, &dt)) return usage("-d needs a number", optarg); break;
        case 't': if (!number(optarg, &start)) return usage("-t needs a number", optarg); break;
        case 'n': if (!count(optarg, steps)) return usage("-n needs a count >= 0", optarg); break;
        case 'k': if (!count(optarg, after)) return usage("-k needs a count >= 0", optarg); break;
        case 'l': logging = fmi2True; break;
        case 'f':
            for (p = optarg, norder = 0; *p; p = end + (*end == ',')) {
                index = strtol(p, &end, 10);
                if (end == p || norder == MAX_FMUS || index < 0 || index >= MAX_FMUS || (*end && *end != ','))
                    return usage("-f needs comma-separated FMU indices", optarg);
                order[norder++] = (int)index;
            }
            break;
        case 's':
            if (!(f = variable(optarg, &vr, &rest)) || f->n_set == MAX_VARS || *rest != '=')
                return usage("-s needs [I:]VR=VALUE", optarg);
            f->set_vr[f->n_set] = vr;
            if (!number(rest + 1, &f->set_value[f->n_set++]))
                return usage("-s needs [I:]VR=VALUE", optarg);
            break;
        case 'b':
            if (!(f = variable(optarg, &vr, &rest)) || f->n_bool == MAX_VARS ||
                (strcmp(rest, "=0") && strcmp(rest, "=1")))
                return usage("-b needs [I:]VR=0 or [I:]VR=1", optarg);
            f->bool_vr[f->n_bool] = vr;
            f->bool_value[f->n_bool++] = rest[1] == '1' ? fmi2True : fmi2False;
            break;
        case 'g':
            if (!(f = variable(optarg, &vr, &rest)) || f->n_get == MAX_VARS || *rest)
                return usage("-g needs [I:]VR", optarg);
            f->get_vr[f->n_get] = vr;
            f->n_get++;
            break;
        default: return usage("unknown option", NULL);
        }
    }
    if (argc - optind > MAX_FMUS)
        return usage("too many FMUs", NULL);
    for (nfmus = 0; optind < argc; optind++)
        fmus[nfmus++].dir = argv[optind];
    if (nfmus == 0)
        return usage("no FMU folder given", NULL);
    for (i = nfmus; i < MAX_FMUS; i++)
        if (fmus[i].n_set || fmus[i].n_bool || fmus[i].n_get)
            return usage("a variable of an FMU index beyond DIR...", NULL);
    if (norder && norder != nfmus)
        return usage("-f needs one index per DIR", NULL);
    for (i = 0; i < nfmus; i++) {
        if (!norder)
            order[i] = i;
        for (k = 0; k < i && order[i] < nfmus; k++)
            if (order[k] == order[i])
                break;
        if (order[i] >= nfmus || k < i)
            return usage("-f needs each index of DIR... once", NULL);
    }
    return 0;
}

/* ------------------------------------------------------------------ loading */
/* Value of attribute `name` in modelDescription.xml (the first occurrence). */
static int attribute(const char *xml, const char *name, char *out, size_t n)
{
    char key[64];
    const char *p, *end;
    snprintf(key, sizeof key, " %s=\"", name);
    if (!(p = strstr(xml, key)) || !(end = strchr(p += strlen(key), '"')) || (size_t)(end - p) >= n)
        return -1;
    memcpy(out, p, (size_t)(end - p));
    out[end - p] = '\0';
    return 0;
}

/* file:// URI of <dir>/resources (out: 3 x strlen(dir) + 20 bytes). */
static void resources_uri(const char *dir, char *out)
{
    out += sprintf(out, "file://");
    for (; *dir; dir++)
        out += strchr("-._~/", *dir) || (*dir >= '0' && *dir <= '9') || ((*dir | 32) >= 'a' && (*dir | 32) <= 'z')
                   ? sprintf(out, "%c", *dir) : sprintf(out, "%%%02X", (unsigned char)*dir);
    strcpy(out, "/resources");
}

static int load(Fmu *f)
{
    char path[PATH_MAX + 300], uri[3 * PATH_MAX + 20], xml[1 << 16], *dir;
    const char *error;
    size_t len;
    FILE *md;
    snprintf(path, sizeof path, "%s/modelDescription.xml", f->dir);
    if (!(md = fopen(path, "r")))
        return fprintf(stderr, "host: cannot read %s\n", path), -1;
    len = fread(xml, 1, sizeof xml - 1, md);    /* both attributes are near the top of the file */
    xml[len] = '\0';
    fclose(md);
    if (attribute(xml, "modelIdentifier", f->id, sizeof f->id) || attribute(xml, "guid", f->guid, sizeof f->guid))
        return fprintf(stderr, "host: no modelIdentifier or guid in %s\n", path), -1;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->id);
    if (!(f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
        error = dlerror();
        fprintf(stderr, "host: cannot load %s\n", error);
        if (strstr(error, "undefined symbol: Py") || strstr(error, "undefined symbol: _Py"))
            fprintf(stderr, "host: (pythonfmu's own binary: it needs LD_PRELOAD=libpython3.X.so.1.0, "
                            "PYTHONHOME and PYTHONPATH)\n");
        return -1;
    }
#define SYM(field, name)                                                                                      \
    if (!(*(void **)&f->field = dlsym(f->lib, name)))                                                        \
        return fprintf(stderr, "host: %s does not export %s\n", path, name), -1;
    SYM(get_version, "fmi2GetVersion") SYM(get_platform, "fmi2GetTypesPlatform")
    SYM(instantiate, "fmi2Instantiate") SYM(setup, "fmi2SetupExperiment")
    SYM(enter_init, "fmi2EnterInitializationMode") SYM(exit_init, "fmi2ExitInitializationMode")
    SYM(set_real, "fmi2SetReal") SYM(set_boolean, "fmi2SetBoolean") SYM(get_real, "fmi2GetReal")
    SYM(do_step, "fmi2DoStep") SYM(terminate, "fmi2Terminate") SYM(free_instance, "fmi2FreeInstance")
#undef SYM
    if (strcmp(f->get_version(), "2.0") || strcmp(f->get_platform(), "default"))
        return fprintf(stderr, "host: %s: FMI version %s, platform %s; expected 2.0, default\n", f->id,
                       f->get_version(), f->get_platform()), -1;
    if (!(dir = realpath(f->dir, NULL)) || strlen(dir) >= PATH_MAX)
        return free(dir), fprintf(stderr, "host: no folder %s\n", f->dir), -1;
    resources_uri(dir, uri);
    free(dir);
    f->c = f->instantiate(f->id, fmi2CoSimulation, f->guid, uri, &callbacks, fmi2False, logging);
    if (!f->c)
        return fprintf(stderr, "host: %s: fmi2Instantiate returned NULL (resources %s)\n", f->id, uri), -1;
    return 0;
}

/* ------------------------------------------------------------------ running */
/* The row "<id> <t> <values>..." of an FMU still running. */
static void row(Fmu *f)
{
    size_t i;
    if (f->n_get && check(f, "fmi2GetReal", f->get_real(f->c, f->get_vr, f->n_get, f->got), 1))
        return;
    printf("%s %.17g", f->id, now(f));
    for (i = 0; i < f->n_get; i++)
        printf(" %.17g", f->got[i]);
    printf("\n");
}

/* One doStep of every FMU still running. */
static void step_all(void)
{
    int i;
    for (i = 0; i < nfmus; i++) {
        Fmu *f = &fmus[i];
        if (f->c && !f->stopped && !check(f, "fmi2DoStep", f->do_step(f->c, now(f), dt, fmi2True), 1)) {
            f->steps++;
            row(f);
        }
    }
}

/* Terminate (unless stopped by fmi2Error or fmi2Fatal), free (unless fmi2Fatal) and unload an FMU. */
static void release(Fmu *f)
{
    if (!f->c)
        return;
    if (f->stopped <= fmi2Discard)
        check(f, "fmi2Terminate", f->terminate(f->c), 1);
    if (f->stopped == fmi2Fatal) {      /* no FMI call is allowed any more: leave it loaded */
        printf("host: left %s (fmi2Fatal)\n", f->id);
        f->c = NULL;
        return;
    }
    f->free_instance(f->c);
    f->c = NULL;
    if (dlclose(f->lib) != 0)
        failed++, fprintf(stderr, "host: %s: dlclose failed: %s\n", f->id, dlerror());
    printf("host: freed %s\n", f->id);
}

int main(int argc, char **argv)
{
    long steps = 3, after = 2, k, j;
    int order[MAX_FMUS], i, rc;
    setvbuf(stdout, NULL, _IOLBF, 0);   /* a crash must not swallow the lines already printed */
    if ((rc = parse(argc, argv, &steps, &after, order)) != 0)
        return rc;
    for (i = 0; i < nfmus; i++) {
        if (load(&fmus[i]) != 0) {      /* free and unload what is loaded (not initialised: no terminate) */
            for (k = i; k >= 0; k--) {
                if (fmus[k].c)
                    fmus[k].free_instance(fmus[k].c);
                if (fmus[k].lib)
                    dlclose(fmus[k].lib);
            }
            return 2;
        }
    }
    for (i = 0; i < nfmus; i++) {
        Fmu *f = &fmus[i];
        if (f->n_set)
            check(f, "fmi2SetReal", f->set_real(f->c, f->set_vr, f->n_set, f->set_value), 0);
        if (f->n_bool && !f->stopped)
            check(f, "fmi2SetBoolean", f->set_boolean(f->c, f->bool_vr, f->n_bool, f->bool_value), 0);
        if (!f->stopped)
            check(f, "fmi2SetupExperiment", f->setup(f->c, fmi2False, 0.0, start, fmi2False, 0.0), 1);
        if (!f->stopped)
            check(f, "fmi2EnterInitializationMode", f->enter_init(f->c), 1);
        if (!f->stopped)
            check(f, "fmi2ExitInitializationMode", f->exit_init(f->c), 1);
        if (!f->stopped)
            row(f);
    }
    for (k = 0; k < steps; k++)
        step_all();
    for (i = 0; i < nfmus; i++) {
        release(&fmus[order[i]]);
        for (j = 0; j < after && i + 1 < nfmus; j++)
            step_all();
    }
    printf("host: done, %d failed calls\n", failed);
    return failed ? 1 : 0;
}
