/*
 * host.c - minimal FMI 2.0 co-simulation host for the native-loader tests.
 *
 * usage: host [-n STEPS] [-k AFTER] [-d DT] [-f ORDER] [-s I:VR=VALUE]... [-l] DIR...
 *   DIR     an extracted FMU (modelDescription.xml, binaries/linux64/<modelIdentifier>.so, resources/)
 *   -n      doSteps of every FMU before the first is freed (default 3)
 *   -k      doSteps of the FMUs still alive after each free (default 2)
 *   -d      communication step size [s] (default 1e-3)
 *   -f      order in which the FMUs are freed, comma-separated indices into DIR... (default 0,1,...)
 *   -s      fmi2SetReal(VR, VALUE) on FMU I before initialisation (repeatable)
 *   -l      loggingOn = fmi2True
 * Like any tool: dlopen, fmi2Instantiate, SetupExperiment, Enter/ExitInitializationMode, DoStep...,
 * Terminate, FreeInstance, dlclose, then a normal return from main so that exit handlers and library
 * destructors run. Exit status 0 if every call returned fmi2OK, 1 otherwise, 2 on a usage or load error.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8
#define MAX_SETS 16

typedef struct {
    const char *dir;
    char id[256], guid[256];
    void *lib;
    fmi2Component c;
    double t;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Fmu;

static int LOGGING;                     /* -l */
static const char *STATUS[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    char text[4096];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    printf("[%s] %s (%s): %s\n", STATUS[(unsigned)status < 6 ? status : 5], name, category ? category : "-", text);
    fflush(stdout);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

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

/* file:// URI of <dir>/resources, bytes other than A-Z a-z 0-9 - . _ ~ / %-escaped (out: 3 x dir + 20). */
static void uri(const char *dir, char *out)
{
    out += sprintf(out, "file://");
    for (; *dir; dir++)
        out += strchr("-._~/", *dir) || (*dir >= '0' && *dir <= '9') || ((*dir | 32) >= 'a' && (*dir | 32) <= 'z')
                   ? sprintf(out, "%c", *dir) : sprintf(out, "%%%02X", (unsigned char)*dir);
    strcpy(out, "/resources");
}

static int load(Fmu *f)
{
    char path[4096], xml[1 << 16], *real;
    size_t len;
    FILE *md;
    snprintf(path, sizeof path, "%s/modelDescription.xml", f->dir);
    if (!(md = fopen(path, "r")))
        return fprintf(stderr, "host: cannot read %s\n", path), -1;
    len = fread(xml, 1, sizeof xml - 1, md);   /* both attributes are near the top of the file */
    xml[len] = '\0';
    fclose(md);
    if (attribute(xml, "modelIdentifier", f->id, sizeof f->id) || attribute(xml, "guid", f->guid, sizeof f->guid))
        return fprintf(stderr, "host: no modelIdentifier/guid in %s\n", path), -1;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->id);
    if (!(f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL)))
        return fprintf(stderr, "host: dlopen failed: %s\n", dlerror()), -1;
#define SYM(field, name) if (!(*(void **)&f->field = dlsym(f->lib, name))) \
        return fprintf(stderr, "host: %s has no %s\n", path, name), -1;
    SYM(instantiate, "fmi2Instantiate") SYM(setup, "fmi2SetupExperiment")
    SYM(enter, "fmi2EnterInitializationMode") SYM(exit_init, "fmi2ExitInitializationMode")
    SYM(set_real, "fmi2SetReal") SYM(do_step, "fmi2DoStep") SYM(terminate, "fmi2Terminate")
    SYM(free_instance, "fmi2FreeInstance")
    if (!(real = realpath(f->dir, NULL)) || strlen(real) > 1000)
        return free(real), fprintf(stderr, "host: no folder %s\n", f->dir), -1;
    uri(real, path);
    free(real);
    f->c = f->instantiate(f->id, fmi2CoSimulation, f->guid, path, &callbacks, fmi2False, LOGGING);
    if (!f->c)
        return fprintf(stderr, "host: %s: fmi2Instantiate returned NULL\n", f->id), -1;
    return 0;
}

static int check(const Fmu *f, const char *call, fmi2Status s)
{
    if (s != fmi2OK)
        printf("host: %s: %s at t = %g s returned %s\n", f->id, call, f->t, STATUS[(unsigned)s < 6 ? s : 5]);
    return s == fmi2OK ? 0 : 1;
}

/* One doStep of every FMU still alive; returns the number of failed calls. */
static int step_all(Fmu *fmus, int n, double dt)
{
    int i, failed = 0;
    for (i = 0; i < n; i++) {
        if (!fmus[i].c)
            continue;
        if (check(&fmus[i], "fmi2DoStep", fmus[i].do_step(fmus[i].c, fmus[i].t, dt, fmi2True)) == 0) {
            fmus[i].t += dt;
            printf("host: %s stepped to t = %g s\n", fmus[i].id, fmus[i].t);
        } else {
            failed++;
        }
    }
    return failed;
}

int main(int argc, char **argv)
{
    Fmu fmus[MAX_FMUS];
    int order[MAX_FMUS], set_fmu[MAX_SETS], nsets = 0, nfmus = 0, norder = 0, steps = 3, after = 2;
    int i, k, failed = 0;
    unsigned set_vr[MAX_SETS];
    double set_value[MAX_SETS], dt = 1e-3;
    char *p;
    setvbuf(stdout, NULL, _IOLBF, 0);   /* a crash must not swallow the lines already printed */
    memset(fmus, 0, sizeof fmus);
    for (i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "-l"))
            LOGGING = fmi2True;
        else if (i + 1 < argc && !strcmp(argv[i], "-n"))
            steps = atoi(argv[++i]);
        else if (i + 1 < argc && !strcmp(argv[i], "-k"))
            after = atoi(argv[++i]);
        else if (i + 1 < argc && !strcmp(argv[i], "-d"))
            dt = strtod(argv[++i], NULL);
        else if (i + 1 < argc && !strcmp(argv[i], "-f"))
            for (p = argv[++i]; norder < MAX_FMUS && *p; p += *p == ',')
                order[norder++] = (int)strtol(p, &p, 10);
        else if (i + 1 < argc && !strcmp(argv[i], "-s") && nsets < MAX_SETS &&
                 sscanf(argv[i + 1], "%d:%u=%lf", &set_fmu[nsets], &set_vr[nsets], &set_value[nsets]) == 3)
            nsets++, i++;
        else if (argv[i][0] != '-' && nfmus < MAX_FMUS)
            fmus[nfmus++].dir = argv[i];
        else
            return fprintf(stderr, "host: bad argument %s (see the comment at the top of host.c)\n", argv[i]), 2;
    }
    for (i = norder; i < nfmus && norder == 0; i++)
        order[i] = i;
    if (!nfmus || (norder && norder != nfmus))
        return fprintf(stderr, "host: need DIR... and, with -f, one index per DIR\n"), 2;
    norder = nfmus;

    for (i = 0; i < nfmus; i++)
        if (load(&fmus[i]) != 0)
            return 2;
    for (k = 0; k < nsets; k++)
        if (set_fmu[k] >= 0 && set_fmu[k] < nfmus)
            failed += check(&fmus[set_fmu[k]], "fmi2SetReal",
                            fmus[set_fmu[k]].set_real(fmus[set_fmu[k]].c, &set_vr[k], 1, &set_value[k]));
    for (i = 0; i < nfmus; i++) {
        Fmu *f = &fmus[i];
        failed += check(f, "fmi2SetupExperiment", f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        failed += check(f, "fmi2EnterInitializationMode", f->enter(f->c));
        failed += check(f, "fmi2ExitInitializationMode", f->exit_init(f->c));
    }
    for (k = 0; k < steps; k++)
        failed += step_all(fmus, nfmus, dt);
    for (k = 0; k < norder; k++) {
        Fmu *f = &fmus[order[k]];
        if (order[k] < 0 || order[k] >= nfmus || !f->c)
            return fprintf(stderr, "host: bad free order\n"), 2;
        failed += check(f, "fmi2Terminate", f->terminate(f->c));
        f->free_instance(f->c);
        f->c = NULL;
        if (dlclose(f->lib) != 0)
            failed++, printf("host: dlclose failed: %s\n", dlerror());
        printf("host: freed %s\n", f->id);
        for (i = 0; i < after && k + 1 < norder; i++)
            failed += step_all(fmus, nfmus, dt);
    }
    printf("host: done, %d failed calls\n", failed);
    return failed ? 1 : 0;
}
