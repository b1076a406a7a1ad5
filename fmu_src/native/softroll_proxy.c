/*
 * softroll_proxy.c - FMI 2.0 co-simulation binary of a standalone softroll FMU (softroll build --standalone).
 *
 * The model runs in a process of its own, one per instance: fmi2Instantiate starts the FMU's model process
 * (resources/runtime/bin/softroll_server, softroll_server.c), joined to this library by a shared memory channel
 * and a Unix socket pair (softroll_channel.h), and every FMI call is forwarded to it. There the call goes to
 * the FMU's ordinary binary (softroll's native loader, resources/runtime/<modelIdentifier>.so), which starts
 * the interpreter the FMU carries, so the model behaves as in an ordinary FMU. The host needs no Python, and
 * its own Python, if it has one, is never touched.
 *
 *  - Each reply carries the log records of the call; they go to the host's logger before the call returns.
 *  - If the model process dies, the call and every later one return fmi2Error, logged once with the cause
 *    (its exit status or signal); the host process lives on.
 *  - FMU states are the model process's (opaque handles here); serialised states are bytes, as usual.
 *
 * Build: cc -O2 -shared -fPIC -fvisibility=hidden -DSOFTROLL_LIBPYTHON_NAME='"libpython3.11.so.1.0"'
 * -o <modelIdentifier>.so softroll_proxy.c (the runtime's libpython, in resources/runtime/lib)
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include "softroll_native.h"
#include "softroll_channel.h"

#ifndef SOFTROLL_MODEL_IDENTIFIER
#define SOFTROLL_MODEL_IDENTIFIER "softroll"
#endif
#ifndef SOFTROLL_LIBPYTHON_NAME
#error "SOFTROLL_LIBPYTHON_NAME: the file name of the runtime's libpython"
#endif
#define EXPORT __attribute__((visibility("default")))

extern char **environ;

/* Spin this long for a reply before blocking: most calls are answered within it. */
#define SPIN_S 1e-3
#define HEADER 4                        /* a request's op, before its arguments in Proxy.out */

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int sock;                           /* -1 once the model process is gone */
    pid_t pid;
    Channel *ch;
    size_t channel_size;                /* bytes mapped */
    uint32_t seen;                      /* replies received */
    Buf out, in;                        /* request being built, last reply */
    char **strings;                     /* the last fmi2GetString values, kept until the next call */
    size_t nstrings;
    char *status_string;
} Proxy;

/* ------------------------------------------------------------------ logging */
static void log_text(const Proxy *p, fmi2Status status, const char *category, const char *message)
{
    char *text;
    if (!p->cb.logger || !(text = printf_escaped(message)))
        return;
    p->cb.logger(p->cb.componentEnvironment, p->name, status, category, text);
    free(text);
}

static void say(const Proxy *p, fmi2Status status, const char *format, ...)
{
    char message[1024];
    va_list ap;
    va_start(ap, format);
    vsnprintf(message, sizeof message, format, ap);
    va_end(ap);
    log_text(p, status, status >= fmi2Error ? "logStatusError" : "logAll", message);
}

/* ------------------------------------------------------------------ the model process */
/* The model process is gone: say why, once, and refuse every later call. */
static void lost(Proxy *p, const char *during)
{
    int status = 0;
    if (p->sock < 0)
        return;
    close(p->sock);
    p->sock = -1;
    if (p->pid > 0 && waitpid(p->pid, &status, 0) == p->pid) {
        if (WIFSIGNALED(status))
            say(p, fmi2Error, "%s: the model process was killed by signal %d", during, WTERMSIG(status));
        else
            say(p, fmi2Error, "%s: the model process exited with status %d", during, WEXITSTATUS(status));
    } else {
        say(p, fmi2Error, "%s: the model process is gone", during);
    }
    p->pid = -1;
}

/* Send the request in p->out as op, read the reply into p->in, forward its log records; the call's status
 * (fmi2Error where the model process is gone). p->in.at is left at the call's results. */
static fmi2Status request(Proxy *p, enum op op, const char *during)
{
    uint32_t code, nlogs, i;
    int32_t status;
    if (p->sock < 0) {
        p->out.size = HEADER;
        say(p, fmi2Error, "%s: the model process is gone", during);
        return fmi2Error;
    }
    if (p->out.failed) {                /* out of memory while building the request */
        p->out.size = HEADER, p->out.failed = 0;
        say(p, fmi2Error, "%s: out of memory", during);
        return fmi2Error;
    }
    code = (uint32_t)op;
    memcpy(p->out.data, &code, sizeof code);
    if (channel_send(p->ch, p->sock, PROXY_SIDE, p->out.data, p->out.size)
        || channel_receive(p->ch, p->sock, PROXY_SIDE, &p->seen, &p->in, SPIN_S)) {
        p->out.size = HEADER;
        lost(p, during);
        return fmi2Error;
    }
    p->out.size = HEADER;
    if (take(&p->in, &status, sizeof status) || take(&p->in, &nlogs, sizeof nlogs))
        return fmi2Error;
    for (i = 0; i < nlogs; i++) {
        int32_t level;
        uint32_t nc, nm;
        const char *category, *message;
        char *c, *m;
        if (take(&p->in, &level, sizeof level) || !(category = take_text(&p->in, &nc))
            || !(message = take_text(&p->in, &nm)))
            return fmi2Error;
        c = strndup(category, nc);
        m = strndup(message, nm);
        if (c && m)
            log_text(p, (fmi2Status)level, c, m);
        free(c);
        free(m);
    }
    return (fmi2Status)status;
}

/* LD_PRELOAD=<the sanitizer runtimes of the host's LD_PRELOAD> (which an instrumented model needs first), in
 * preload (at most size bytes); empty where there are none. Anything else preloaded (a host's libpython) is
 * left out: the model runs its own. */
static void sanitizer_preload(char *preload, size_t size)
{
    const char *value = getenv("LD_PRELOAD"), *s = value;
    size_t at = (size_t)snprintf(preload, size, "LD_PRELOAD="), start = at;
    while (s && *s && at < size) {
        size_t n = strcspn(s, " :");
        const char *base = s;
        size_t i;
        for (i = 0; i < n; i++)
            if (s[i] == '/')
                base = s + i + 1;
        if ((!strncmp(base, "libasan", 7) || !strncmp(base, "libubsan", 8)) && at + n + 2 < size)
            at += (size_t)snprintf(preload + at, size - at, "%s%.*s", at > start ? " " : "", (int)n, s);
        s += n + (s[n] != '\0');
    }
    if (at == start)
        preload[0] = '\0';
}

/* The host's environment for the model process, but for what would load another Python or other libraries
 * into it (LD_PRELOAD, LD_LIBRARY_PATH, PYTHON*, SOFTROLL_*), with the runtime's: its libraries first, and
 * the native loader pointed at its libpython and home. NULL when out of memory; the strings stay the caller's. */
static char **model_environment(char *const runtime_vars[], char *preload)
{
    size_t n = 0, k = 0, i;
    char **envp;
    while (environ[n])
        n++;
    if (!(envp = calloc(n + 8, sizeof *envp)))
        return NULL;
    for (i = 0; runtime_vars[i]; i++)
        envp[k++] = runtime_vars[i];
    if (*preload)
        envp[k++] = preload;
    for (n = 0; environ[n]; n++)
        if (strncmp(environ[n], "LD_PRELOAD=", 11) && strncmp(environ[n], "LD_LIBRARY_PATH=", 16)
            && strncmp(environ[n], "PYTHON", 6) && strncmp(environ[n], "SOFTROLL_", 9))
            envp[k++] = environ[n];
    if (!getenv("OPENBLAS_NUM_THREADS"))    /* the model's solves are small: BLAS threads only compete */
        envp[k++] = "OPENBLAS_NUM_THREADS=1";
    return envp;
}

/* The shared channel: a memfd (its descriptor, close-on-exec, in *fd) mapped here, of *size bytes; NULL on
 * failure. Its area is SOFTROLL_CHANNEL_BYTES where that is a whole number from 64 to 2^31, else (with a
 * warning where it is set) CHANNEL_BYTES. */
static Channel *open_channel(const Proxy *p, int *fd, size_t *size)
{
    const char *env = getenv("SOFTROLL_CHANNEL_BYTES");
    size_t capacity = CHANNEL_BYTES;
    Channel *ch;
    if (env) {
        char *end;
        unsigned long long n;
        errno = 0;
        n = strtoull(env, &end, 10);
        if (errno || end == env || *end || env[0] == '-' || n < 64 || n > (1ull << 31))
            say(p, fmi2Warning, "fmi2Instantiate: SOFTROLL_CHANNEL_BYTES=%.64s is not a whole number of bytes "
                "from 64 to 2147483648; the channel's area is %zu bytes", env, (size_t)CHANNEL_BYTES);
        else
            capacity = (size_t)n;
    }
    *size = sizeof(Channel) + capacity;
    if ((*fd = memfd_create("softroll-channel", MFD_CLOEXEC)) < 0)
        return NULL;
    if (ftruncate(*fd, (off_t)*size) != 0
        || (ch = mmap(NULL, *size, PROT_READ | PROT_WRITE, MAP_SHARED, *fd, 0)) == MAP_FAILED) {
        close(*fd);
        return NULL;
    }
    ch->capacity = capacity;
    return ch;
}

static int start_model(Proxy *p, const char *resources)
{
    char server[4200], library[4200], library_path[4300], libpython[4400], home[4300], preload[4300];
    char *argv[] = {server, "3", "4", library, NULL};
    char *runtime_vars[] = {library_path, libpython, home, "PYTHONNOUSERSITE=1", NULL};
    char **envp;
    posix_spawn_file_actions_t actions;
    int pair[2], child = -1, channel = -1, rc;
    snprintf(server, sizeof server, "%s/runtime/bin/softroll_server", resources);
    snprintf(library, sizeof library, "%s/runtime/%s.so", resources, SOFTROLL_MODEL_IDENTIFIER);
    snprintf(library_path, sizeof library_path, "LD_LIBRARY_PATH=%s/runtime/lib", resources);
    snprintf(libpython, sizeof libpython, "SOFTROLL_LIBPYTHON=%s/runtime/lib/" SOFTROLL_LIBPYTHON_NAME, resources);
    snprintf(home, sizeof home, "SOFTROLL_PYTHONHOME=%s/runtime", resources);
    if (access(server, X_OK) != 0)      /* most hosts unzip without the file modes: make it executable again */
        chmod(server, 0755);
    if (access(server, X_OK) != 0) {
        say(p, fmi2Error, "fmi2Instantiate: this standalone FMU has no runnable model process at %s: %s", server,
            strerror(errno));
        return -1;
    }
    if (!(p->ch = open_channel(p, &channel, &p->channel_size))) {
        say(p, fmi2Error, "fmi2Instantiate: cannot make the shared memory channel: %s", strerror(errno));
        return -1;
    }
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, pair) != 0) {
        say(p, fmi2Error, "fmi2Instantiate: socketpair: %s", strerror(errno));
        close(channel);
        return -1;
    }
    /* the child's ends as its fds 3 and 4: moved above them first, as dup2 onto the same number would keep
     * close-on-exec */
    child = fcntl(pair[1], F_DUPFD_CLOEXEC, 10);
    close(pair[1]);
    rc = fcntl(channel, F_DUPFD_CLOEXEC, 10);
    close(channel);
    channel = rc;
    sanitizer_preload(preload, sizeof preload);
    if (child < 0 || channel < 0 || !(envp = model_environment(runtime_vars, preload))) {
        say(p, fmi2Error, "fmi2Instantiate: %s", child < 0 || channel < 0 ? strerror(errno) : "out of memory");
        if (child >= 0)
            close(child);
        if (channel >= 0)
            close(channel);
        close(pair[0]);
        return -1;
    }
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, child, 3);
    posix_spawn_file_actions_adddup2(&actions, channel, 4);
    rc = posix_spawn(&p->pid, server, &actions, NULL, argv, envp);
    posix_spawn_file_actions_destroy(&actions);
    free(envp);
    close(child);
    close(channel);
    if (rc != 0) {
        close(pair[0]);
        say(p, fmi2Error, "fmi2Instantiate: cannot start %s: %s", server, strerror(rc));
        return -1;
    }
    p->sock = pair[0];
    return 0;
}

static void free_proxy(Proxy *p)
{
    size_t i;
    if (!p)
        return;
    if (p->sock >= 0) {
        close(p->sock);
        if (p->pid > 0)
            waitpid(p->pid, NULL, 0);
    }
    for (i = 0; i < p->nstrings; i++)
        free(p->strings[i]);
    free(p->strings);
    free(p->status_string);
    if (p->ch)
        munmap(p->ch, p->channel_size);
    free(p->out.data);
    free(p->in.data);
    free(p->name);
    free(p);
}

/* ------------------------------------------------------------------ FMI 2.0 functions */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Proxy *p = functions ? calloc(1, sizeof *p) : NULL;
    char *resources;
    if (!p)
        return NULL;
    p->cb = *functions;
    p->sock = -1;
    {
        char reserved[HEADER] = {0};
        put(&p->out, reserved, HEADER);
    }
    p->name = strdup(instanceName ? instanceName : "");
    if (!p->name || !fmuResourceLocation || !(resources = uri_to_path(fmuResourceLocation))) {
        free_proxy(p);
        return NULL;
    }
    if (start_model(p, resources) != 0) {
        free(resources);
        free_proxy(p);
        return NULL;
    }
    free(resources);
    if (put_i32(&p->out, fmuType) || put_i32(&p->out, visible) || put_i32(&p->out, loggingOn)
        || put_str(&p->out, instanceName) || put_str(&p->out, fmuGUID) || put_str(&p->out, fmuResourceLocation)
        || request(p, OP_INSTANTIATE, "fmi2Instantiate") != fmi2OK) {
        free_proxy(p);
        return NULL;
    }
    return p;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Proxy *p = c;
    if (!p)
        return;
    if (p->sock >= 0)
        request(p, OP_FREE, "fmi2FreeInstance");
    free_proxy(p);
}

/* A call with no arguments or results. */
static fmi2Status simple(fmi2Component c, enum op op, const char *name)
{
    return c ? request(c, op, name) : fmi2Error;
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[])
{
    Proxy *p = c;
    size_t i;
    if (!p || (nCategories && !categories))
        return fmi2Error;
    put_i32(&p->out, loggingOn);
    put_u32(&p->out, (uint32_t)nCategories);
    for (i = 0; i < nCategories; i++)
        put_str(&p->out, categories[i]);
    return request(p, OP_SET_DEBUG_LOGGING, "fmi2SetDebugLogging");
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Proxy *p = c;
    if (!p)
        return fmi2Error;
    put_i32(&p->out, toleranceDefined);
    put_f64(&p->out, tolerance);
    put_f64(&p->out, startTime);
    put_i32(&p->out, stopTimeDefined);
    put_f64(&p->out, stopTime);
    return request(p, OP_SETUP_EXPERIMENT, "fmi2SetupExperiment");
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return simple(c, OP_ENTER_INITIALIZATION, "fmi2EnterInitializationMode");
}
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return simple(c, OP_EXIT_INITIALIZATION, "fmi2ExitInitializationMode");
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return simple(c, OP_TERMINATE, "fmi2Terminate"); }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { return simple(c, OP_RESET, "fmi2Reset"); }
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return simple(c, OP_CANCEL_STEP, "fmi2CancelStep"); }

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                             fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Proxy *p = c;
    if (!p)
        return fmi2Error;
    put_f64(&p->out, currentCommunicationPoint);
    put_f64(&p->out, communicationStepSize);
    put_i32(&p->out, noSetFMUStatePriorToCurrentPoint);
    return request(p, OP_DO_STEP, "fmi2DoStep");
}

static int put_refs(Buf *b, const fmi2ValueReference vr[], size_t nvr)
{
    return put_u32(b, (uint32_t)nvr) || (nvr && put(b, vr, nvr * sizeof *vr));
}

/* Get nvr values of elem bytes each (Real, Integer, Boolean). */
static fmi2Status get_values(fmi2Component c, enum op op, const char *name, const fmi2ValueReference vr[],
                             size_t nvr, void *value, size_t elem)
{
    Proxy *p = c;
    fmi2Status status;
    if (!p || (nvr && (!vr || !value)))
        return fmi2Error;
    put_refs(&p->out, vr, nvr);
    status = request(p, op, name);
    if (status <= fmi2Warning && take(&p->in, value, nvr * elem))
        return fmi2Error;
    return status;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_values(c, OP_GET_REAL, "fmi2GetReal", vr, nvr, value, sizeof *value);
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_values(c, OP_GET_INTEGER, "fmi2GetInteger", vr, nvr, value, sizeof *value);
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_values(c, OP_GET_BOOLEAN, "fmi2GetBoolean", vr, nvr, value, sizeof *value);
}

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    Proxy *p = c;
    fmi2Status status;
    size_t i;
    if (!p || (nvr && (!vr || !value)))
        return fmi2Error;
    put_refs(&p->out, vr, nvr);
    status = request(p, OP_GET_STRING, "fmi2GetString");
    if (status > fmi2Warning)
        return status;
    for (i = 0; i < p->nstrings; i++)
        free(p->strings[i]);
    free(p->strings);
    p->nstrings = 0;
    if (!(p->strings = calloc(nvr ? nvr : 1, sizeof *p->strings)))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        uint32_t n;
        const char *s = take_text(&p->in, &n);
        if (!s || !(p->strings[i] = strndup(s, n)))
            return fmi2Error;
        p->nstrings++;
        value[i] = p->strings[i];
    }
    return status;
}

static fmi2Status set_values(fmi2Component c, enum op op, const char *name, const fmi2ValueReference vr[],
                             size_t nvr, const void *value, size_t elem)
{
    Proxy *p = c;
    if (!p || (nvr && (!vr || !value)))
        return fmi2Error;
    put_refs(&p->out, vr, nvr);
    if (nvr)
        put(&p->out, value, nvr * elem);
    return request(p, op, name);
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return set_values(c, OP_SET_REAL, "fmi2SetReal", vr, nvr, value, sizeof *value);
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[])
{
    return set_values(c, OP_SET_INTEGER, "fmi2SetInteger", vr, nvr, value, sizeof *value);
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[])
{
    return set_values(c, OP_SET_BOOLEAN, "fmi2SetBoolean", vr, nvr, value, sizeof *value);
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    Proxy *p = c;
    size_t i;
    if (!p || (nvr && (!vr || !value)))
        return fmi2Error;
    put_refs(&p->out, vr, nvr);
    for (i = 0; i < nvr; i++)
        put_str(&p->out, value[i]);
    return request(p, OP_SET_STRING, "fmi2SetString");
}

/* ------------------------------------------------------------------ status */
static fmi2Status get_status(fmi2Component c, enum op op, const char *name, fmi2StatusKind s, void *value,
                             size_t elem)
{
    Proxy *p = c;
    fmi2Status status;
    if (!p || !value)
        return fmi2Error;
    put_i32(&p->out, s);
    status = request(p, op, name);
    if (status <= fmi2Warning && take(&p->in, value, elem))
        return fmi2Error;
    return status;
}

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    int32_t v = 0;
    fmi2Status status = get_status(c, OP_GET_STATUS, "fmi2GetStatus", s, &v, sizeof v);
    if (value && status <= fmi2Warning)
        *value = (fmi2Status)v;
    return status;
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    return get_status(c, OP_GET_REAL_STATUS, "fmi2GetRealStatus", s, value, sizeof *value);
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    return get_status(c, OP_GET_INTEGER_STATUS, "fmi2GetIntegerStatus", s, value, sizeof *value);
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    return get_status(c, OP_GET_BOOLEAN_STATUS, "fmi2GetBooleanStatus", s, value, sizeof *value);
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Proxy *p = c;
    fmi2Status status;
    uint32_t n;
    const char *text;
    if (!p || !value)
        return fmi2Error;
    put_i32(&p->out, s);
    status = request(p, OP_GET_STRING_STATUS, "fmi2GetStringStatus");
    if (status > fmi2Warning)
        return status;
    if (!(text = take_text(&p->in, &n)))
        return fmi2Error;
    free(p->status_string);
    if (!(p->status_string = strndup(text, n)))
        return fmi2Error;
    *value = p->status_string;
    return status;
}

/* ------------------------------------------------------------------ FMU state (handles of the model process) */
static fmi2Status state_call(fmi2Component c, enum op op, const char *name, fmi2FMUstate state, uint64_t *result)
{
    Proxy *p = c;
    fmi2Status status;
    if (!p)
        return fmi2Error;
    put_u64(&p->out, (uint64_t)(uintptr_t)state);
    status = request(p, op, name);
    if (result && status <= fmi2Warning && take(&p->in, result, sizeof *result))
        return fmi2Error;
    return status;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    uint64_t handle = 0;
    fmi2Status status;
    if (!state)
        return fmi2Error;
    status = state_call(c, OP_GET_FMU_STATE, "fmi2GetFMUstate", *state, &handle);
    if (status <= fmi2Warning)
        *state = (fmi2FMUstate)(uintptr_t)handle;
    return status;
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    return state_call(c, OP_SET_FMU_STATE, "fmi2SetFMUstate", state, NULL);
}
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    fmi2Status status;
    if (!state)
        return fmi2Error;
    status = state_call(c, OP_FREE_FMU_STATE, "fmi2FreeFMUstate", *state, NULL);
    if (status <= fmi2Warning)
        *state = NULL;
    return status;
}
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    uint64_t n = 0;
    fmi2Status status;
    if (!size)
        return fmi2Error;
    status = state_call(c, OP_SERIALIZED_SIZE, "fmi2SerializedFMUstateSize", state, &n);
    if (status <= fmi2Warning)
        *size = (size_t)n;
    return status;
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[],
                                        size_t size)
{
    Proxy *p = c;
    fmi2Status status;
    if (!p || (size && !serializedState))
        return fmi2Error;
    put_u64(&p->out, (uint64_t)(uintptr_t)state);
    put_u64(&p->out, size);
    status = request(p, OP_SERIALIZE, "fmi2SerializeFMUstate");
    if (status <= fmi2Warning && take(&p->in, serializedState, size))
        return fmi2Error;
    return status;
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                          fmi2FMUstate *state)
{
    Proxy *p = c;
    uint64_t handle = 0;
    fmi2Status status;
    if (!p || !state || (size && !serializedState))
        return fmi2Error;
    put_text(&p->out, serializedState, size);
    status = request(p, OP_DESERIALIZE, "fmi2DeSerializeFMUstate");
    if (status <= fmi2Warning && take(&p->in, &handle, sizeof handle))
        return fmi2Error;
    if (status <= fmi2Warning)
        *state = (fmi2FMUstate)(uintptr_t)handle;
    return status;
}

/* ------------------------------------------------------------------ derivatives */
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                               size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                               size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    Proxy *p = c;
    fmi2Status status;
    if (!p || (nUnknown && (!vUnknown_ref || !dvUnknown)) || (nKnown && (!vKnown_ref || !dvKnown)))
        return fmi2Error;
    put_u32(&p->out, (uint32_t)nUnknown);
    put_u32(&p->out, (uint32_t)nKnown);
    put(&p->out, vUnknown_ref, nUnknown * sizeof *vUnknown_ref);
    put(&p->out, vKnown_ref, nKnown * sizeof *vKnown_ref);
    put(&p->out, dvKnown, nKnown * sizeof *dvKnown);
    status = request(p, OP_GET_DIRECTIONAL_DERIVATIVE, "fmi2GetDirectionalDerivative");
    if (status <= fmi2Warning && take(&p->in, dvUnknown, nUnknown * sizeof *dvUnknown))
        return fmi2Error;
    return status;
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[])
{
    Proxy *p = c;
    if (!p || (nvr && (!vr || !order || !value)))
        return fmi2Error;
    put_refs(&p->out, vr, nvr);
    put(&p->out, order, nvr * sizeof *order);
    put(&p->out, value, nvr * sizeof *value);
    return request(p, OP_SET_REAL_INPUT_DERIVATIVES, "fmi2SetRealInputDerivatives");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[])
{
    Proxy *p = c;
    fmi2Status status;
    if (!p || (nvr && (!vr || !order || !value)))
        return fmi2Error;
    put_refs(&p->out, vr, nvr);
    put(&p->out, order, nvr * sizeof *order);
    status = request(p, OP_GET_REAL_OUTPUT_DERIVATIVES, "fmi2GetRealOutputDerivatives");
    if (status <= fmi2Warning && take(&p->in, value, nvr * sizeof *value))
        return fmi2Error;
    return status;
}
