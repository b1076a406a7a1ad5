/*
 * softroll_server.c - the model process of a standalone softroll FMU (softroll build --standalone).
 *
 * The FMU's binary (softroll_proxy.c) starts it at fmi2Instantiate, one process per instance, with the
 * environment that has softroll's native loader start the interpreter the FMU carries (SOFTROLL_LIBPYTHON and
 * SOFTROLL_PYTHONHOME in resources/runtime, no other PYTHON* variable but PYTHONNOUSERSITE). Each FMI call it
 * receives goes to the FMU's ordinary binary, the native loader (resources/runtime/<modelIdentifier>.so, loaded
 * here), so the model runs exactly as in an ordinary FMU, only in its own process, whatever the host's Python.
 * The wire: softroll_channel.h.
 *
 *   softroll_server SOCKET_FD CHANNEL_FD LIBRARY
 *       serve one instance, until fmi2FreeInstance or the host's end (then the instance is freed here).
 *   softroll_server --probe LIBRARY RESOURCES_URI GUID OUT REALS INTEGERS BOOLEANS STRINGS
 *       at build time: a scripted session of the ordinary FMU through the same calls (instantiate, set up,
 *       initialise, step, read the variables named by the comma-separated value references of each type,
 *       save, restore and serialise the state, a refused step, terminate, free), then the files of every
 *       module its interpreter imported, one per line, to OUT: what the build bundles into the runtime.
 *
 * Build: cc -O2 -o softroll_server softroll_server.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "softroll_native.h"
#include "softroll_channel.h"

/* Spin this long for the host's next call before blocking: within one communication step a host calls again
 * within microseconds; between steps it may be busy with other FMUs for long (the model process then sleeps). */
#define SPIN_S 20e-6

/* The ordinary binary's FMI functions: field, name, return type, parameters. */
#define FMI2_FUNCTIONS(X)                                                                                           \
    X(instantiate, fmi2Instantiate, fmi2Component, (fmi2String, fmi2Type, fmi2String, fmi2String,                   \
        const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean))                                                   \
    X(free_instance, fmi2FreeInstance, void, (fmi2Component))                                                       \
    X(set_debug_logging, fmi2SetDebugLogging, fmi2Status, (fmi2Component, fmi2Boolean, size_t, const fmi2String[])) \
    X(setup_experiment, fmi2SetupExperiment, fmi2Status, (fmi2Component, fmi2Boolean, fmi2Real,                     \
        fmi2Real, fmi2Boolean, fmi2Real))                                                                           \
    X(enter_initialization, fmi2EnterInitializationMode, fmi2Status, (fmi2Component))                               \
    X(exit_initialization, fmi2ExitInitializationMode, fmi2Status, (fmi2Component))                                 \
    X(terminate, fmi2Terminate, fmi2Status, (fmi2Component))                                                        \
    X(reset, fmi2Reset, fmi2Status, (fmi2Component))                                                                \
    X(cancel_step, fmi2CancelStep, fmi2Status, (fmi2Component))                                                     \
    X(get_real, fmi2GetReal, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]))           \
    X(get_integer, fmi2GetInteger, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]))  \
    X(get_boolean, fmi2GetBoolean, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]))  \
    X(get_string, fmi2GetString, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]))     \
    X(set_real, fmi2SetReal, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]))     \
    X(set_integer, fmi2SetInteger, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t,                  \
        const fmi2Integer[]))                                                                                       \
    X(set_boolean, fmi2SetBoolean, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t,                  \
        const fmi2Boolean[]))                                                                                       \
    X(set_string, fmi2SetString, fmi2Status, (fmi2Component, const fmi2ValueReference[], size_t,                    \
        const fmi2String[]))                                                                                        \
    X(do_step, fmi2DoStep, fmi2Status, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))                            \
    X(get_status, fmi2GetStatus, fmi2Status, (fmi2Component, fmi2StatusKind, fmi2Status *))                         \
    X(get_real_status, fmi2GetRealStatus, fmi2Status, (fmi2Component, fmi2StatusKind, fmi2Real *))                  \
    X(get_integer_status, fmi2GetIntegerStatus, fmi2Status, (fmi2Component, fmi2StatusKind, fmi2Integer *))         \
    X(get_boolean_status, fmi2GetBooleanStatus, fmi2Status, (fmi2Component, fmi2StatusKind, fmi2Boolean *))         \
    X(get_string_status, fmi2GetStringStatus, fmi2Status, (fmi2Component, fmi2StatusKind, fmi2String *))            \
    X(get_fmu_state, fmi2GetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate *))                                  \
    X(set_fmu_state, fmi2SetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate))                                    \
    X(free_fmu_state, fmi2FreeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate *))                                \
    X(serialized_size, fmi2SerializedFMUstateSize, fmi2Status, (fmi2Component, fmi2FMUstate, size_t *))             \
    X(serialize, fmi2SerializeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate, fmi2Byte[], size_t))              \
    X(deserialize, fmi2DeSerializeFMUstate, fmi2Status, (fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *))  \
    X(get_directional_derivative, fmi2GetDirectionalDerivative, fmi2Status, (fmi2Component,                         \
        const fmi2ValueReference[], size_t, const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[]))      \
    X(set_real_input_derivatives, fmi2SetRealInputDerivatives, fmi2Status, (fmi2Component,                          \
        const fmi2ValueReference[], size_t, const fmi2Integer[], const fmi2Real[]))                                 \
    X(get_real_output_derivatives, fmi2GetRealOutputDerivatives, fmi2Status, (fmi2Component,                        \
        const fmi2ValueReference[], size_t, const fmi2Integer[], fmi2Real[]))

#define FMI2_FIELD(field, name, ret, params) ret(*field) params;
typedef struct {
    FMI2_FUNCTIONS(FMI2_FIELD)
} Fmi2;

typedef struct {
    Fmi2 fmi;
    fmi2CallbackFunctions callbacks;
    fmi2Component component;
    Buf logs, results, reply;           /* the call's log records and results; the reply they make */
    uint32_t nlogs;
} Server;

/* The ordinary binary's functions; an error message (static) where one is missing. */
static const char *load(Fmi2 *fmi, const char *library)
{
    static char err[4400];
    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(err, sizeof err, "cannot load the model's binary %.4000s: %s", library, dlerror());
        return err;
    }
#define FMI2_RESOLVE(field, name, ret, params)                                                                    \
    if (!(*(void **)&fmi->field = dlsym(lib, #name))) {                                                     \
        snprintf(err, sizeof err, "the model's binary %.4000s has no " #name, library);                     \
        return err;                                                                                         \
    }
    FMI2_FUNCTIONS(FMI2_RESOLVE)
    return NULL;
}

/* The loader's log records, kept for the call's reply (the message is a printf format, as FMI has it). */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    Server *s = env;
    char *text = NULL;
    va_list ap;
    (void)instance;
    va_start(ap, message);
    if (vasprintf(&text, message ? message : "", ap) < 0)
        text = NULL;
    va_end(ap);
    put_i32(&s->logs, status);
    put_str(&s->logs, category);
    put_str(&s->logs, text ? text : "(a log message was lost: out of memory)");
    s->nlogs++;
    free(text);
}

static void note(Server *s, fmi2Status status, const char *message)
{
    put_i32(&s->logs, status);
    put_str(&s->logs, status >= fmi2Error ? "logStatusError" : "logAll");
    put_str(&s->logs, message);
    s->nlogs++;
}

/* ------------------------------------------------------------------ the calls */
/* A request's n and the n value references after it, in a malloc'd copy (*vr; NULL and -1 where short). */
static int take_refs(Buf *in, uint32_t *n, fmi2ValueReference **vr)
{
    *vr = NULL;
    if (take(in, n, sizeof *n) || *n > (in->size - in->at) / sizeof **vr)
        return -1;
    if (!(*vr = malloc(*n ? *n * sizeof **vr : 1)))
        return -1;
    return take(in, *vr, *n * sizeof **vr);
}

/* n items of elem bytes from the request, in a malloc'd copy (aligned, unlike the request's bytes); NULL
 * where the request is short or memory ran out. */
static void *take_copy(Buf *in, size_t n, size_t elem)
{
    void *p;
    if (n > (in->size - in->at) / elem || !(p = malloc(n ? n * elem : 1)))
        return NULL;
    take(in, p, n * elem);
    return p;
}

/* fmi2Get<Kind> of n values of elem bytes: the values as results. */
#define GET_VALUES(kind, type)                                                                             \
    static fmi2Status get_##kind(Server *s, Buf *in)                                                       \
    {                                                                                                      \
        uint32_t n;                                                                                        \
        fmi2ValueReference *vr;                                                                            \
        type *values = NULL;                                                                               \
        fmi2Status status = fmi2Error;                                                                     \
        if (take_refs(in, &n, &vr) == 0 && (values = calloc(n ? n : 1, sizeof *values))) {                 \
            status = s->fmi.get_##kind(s->component, vr, n, values);                                       \
            put(&s->results, values, n * sizeof *values);                                                  \
        }                                                                                                  \
        free(vr);                                                                                          \
        free(values);                                                                                      \
        return status;                                                                                     \
    }
#define SET_VALUES(kind, type)                                                                             \
    static fmi2Status set_##kind(Server *s, Buf *in)                                                       \
    {                                                                                                      \
        uint32_t n;                                                                                        \
        fmi2ValueReference *vr;                                                                            \
        type *values = NULL;                                                                               \
        fmi2Status status = fmi2Error;                                                                     \
        if (take_refs(in, &n, &vr) == 0 && (values = take_copy(in, n, sizeof *values)))                    \
            status = s->fmi.set_##kind(s->component, vr, n, values);                                       \
        free(vr);                                                                                          \
        free(values);                                                                                      \
        return status;                                                                                     \
    }
GET_VALUES(real, fmi2Real)
GET_VALUES(integer, fmi2Integer)
GET_VALUES(boolean, fmi2Boolean)
SET_VALUES(real, fmi2Real)
SET_VALUES(integer, fmi2Integer)
SET_VALUES(boolean, fmi2Boolean)

static fmi2Status get_string(Server *s, Buf *in)
{
    uint32_t n, i;
    fmi2ValueReference *vr;
    fmi2String *values = NULL;
    fmi2Status status = fmi2Error;
    if (take_refs(in, &n, &vr) == 0 && (values = calloc(n ? n : 1, sizeof *values))) {
        status = s->fmi.get_string(s->component, vr, n, values);
        for (i = 0; i < n && status <= fmi2Warning; i++)
            put_str(&s->results, values[i]);
    }
    free(vr);
    free(values);
    return status;
}

/* n strings of a request as C strings, malloc'd, in one block after the pointers; NULL where short. */
static char **take_strings(Buf *in, size_t n)
{
    size_t i, bytes = 0, at = in->at;
    char **strings, *text;
    uint32_t k;
    for (i = 0; i < n; i++) {
        if (!take_text(in, &k))
            return NULL;
        bytes += k + 1;
    }
    in->at = at;
    if (!(strings = malloc((n ? n : 1) * sizeof *strings + bytes)))
        return NULL;
    text = (char *)(strings + (n ? n : 1));
    for (i = 0; i < n; i++) {
        const char *s = take_text(in, &k);
        memcpy(text, s, k);
        text[k] = '\0';
        strings[i] = text;
        text += k + 1;
    }
    return strings;
}

static fmi2Status set_string(Server *s, Buf *in)
{
    uint32_t n;
    fmi2ValueReference *vr;
    char **values = NULL;
    fmi2Status status = fmi2Error;
    if (take_refs(in, &n, &vr) == 0 && (values = take_strings(in, n)))
        status = s->fmi.set_string(s->component, vr, n, (const fmi2String *)values);
    free(vr);
    free(values);
    return status;
}

static fmi2Status instantiate(Server *s, Buf *in)
{
    int32_t flags[3];                   /* fmuType, visible, loggingOn */
    char **text;                        /* instance name, GUID, resources URI */
    if (take(in, flags, sizeof flags) || !(text = take_strings(in, 3)))
        return fmi2Error;
    s->component = s->fmi.instantiate(text[0], (fmi2Type)flags[0], text[1], text[2], &s->callbacks, flags[1],
                                      flags[2]);
    free(text);
    return s->component ? fmi2OK : fmi2Error;
}

static fmi2Status set_debug_logging(Server *s, Buf *in)
{
    int32_t on;
    uint32_t n;
    char **categories;
    fmi2Status status;
    if (take(in, &on, sizeof on) || take(in, &n, sizeof n) || !(categories = take_strings(in, n)))
        return fmi2Error;
    status = s->fmi.set_debug_logging(s->component, on, n, (const fmi2String *)categories);
    free(categories);
    return status;
}

static fmi2Status setup_experiment(Server *s, Buf *in)
{
    int32_t tolerance_defined, stop_defined;
    double tolerance, start, stop;
    if (take(in, &tolerance_defined, 4) || take(in, &tolerance, 8) || take(in, &start, 8)
        || take(in, &stop_defined, 4) || take(in, &stop, 8))
        return fmi2Error;
    return s->fmi.setup_experiment(s->component, tolerance_defined, tolerance, start, stop_defined, stop);
}

static fmi2Status do_step(Server *s, Buf *in)
{
    double t, h;
    int32_t no_prior;
    if (take(in, &t, 8) || take(in, &h, 8) || take(in, &no_prior, 4))
        return fmi2Error;
    return s->fmi.do_step(s->component, t, h, no_prior);
}

static fmi2Status get_status_of(Server *s, enum op op, Buf *in)
{
    int32_t kind;
    fmi2Status status = fmi2Error, value = fmi2OK;
    fmi2Real real = 0.0;
    fmi2Integer integer = 0;
    fmi2String text = NULL;
    if (take(in, &kind, sizeof kind))
        return fmi2Error;
    switch (op) {
    case OP_GET_STATUS:
        if ((status = s->fmi.get_status(s->component, (fmi2StatusKind)kind, &value)) <= fmi2Warning)
            put_i32(&s->results, value);
        break;
    case OP_GET_REAL_STATUS:
        if ((status = s->fmi.get_real_status(s->component, (fmi2StatusKind)kind, &real)) <= fmi2Warning)
            put_f64(&s->results, real);
        break;
    case OP_GET_INTEGER_STATUS:
    case OP_GET_BOOLEAN_STATUS:
        status = (op == OP_GET_INTEGER_STATUS ? s->fmi.get_integer_status : s->fmi.get_boolean_status)(
            s->component, (fmi2StatusKind)kind, &integer);
        if (status <= fmi2Warning)
            put_i32(&s->results, integer);
        break;
    default:
        if ((status = s->fmi.get_string_status(s->component, (fmi2StatusKind)kind, &text)) <= fmi2Warning)
            put_str(&s->results, text);
    }
    return status;
}

/* The FMU state calls: a state is the loader's pointer, a u64 handle on the wire. */
static fmi2Status state_call(Server *s, enum op op, Buf *in)
{
    uint64_t handle, size;
    fmi2FMUstate state;
    fmi2Status status;
    size_t n = 0;
    if (op == OP_DESERIALIZE) {
        uint32_t bytes;
        const char *data = take_text(in, &bytes);
        state = NULL;
        if (!data)
            return fmi2Error;
        if ((status = s->fmi.deserialize(s->component, data, bytes, &state)) <= fmi2Warning)
            put_u64(&s->results, (uint64_t)(uintptr_t)state);
        return status;
    }
    if (take(in, &handle, sizeof handle))
        return fmi2Error;
    state = (fmi2FMUstate)(uintptr_t)handle;
    switch (op) {
    case OP_GET_FMU_STATE:
        if ((status = s->fmi.get_fmu_state(s->component, &state)) <= fmi2Warning)
            put_u64(&s->results, (uint64_t)(uintptr_t)state);
        return status;
    case OP_SET_FMU_STATE:
        return s->fmi.set_fmu_state(s->component, state);
    case OP_FREE_FMU_STATE:
        return s->fmi.free_fmu_state(s->component, &state);
    case OP_SERIALIZED_SIZE:
        if ((status = s->fmi.serialized_size(s->component, state, &n)) <= fmi2Warning)
            put_u64(&s->results, n);
        return status;
    default:                            /* OP_SERIALIZE */
        if (take(in, &size, sizeof size))
            return fmi2Error;
        {
            char *bytes = malloc(size ? size : 1);
            if (!bytes)
                return fmi2Error;
            if ((status = s->fmi.serialize(s->component, state, bytes, size)) <= fmi2Warning)
                put(&s->results, bytes, size);
            free(bytes);
        }
        return status;
    }
}

static fmi2Status derivatives(Server *s, enum op op, Buf *in)
{
    uint32_t n_unknown, n_known;
    fmi2ValueReference *unknown = NULL, *known = NULL;
    fmi2Integer *order = NULL;
    fmi2Real *dv_known = NULL, *values = NULL;
    fmi2Status status = fmi2Error;
    if (op == OP_GET_DIRECTIONAL_DERIVATIVE) {
        if (!take(in, &n_unknown, 4) && !take(in, &n_known, 4) && (unknown = take_copy(in, n_unknown, 4))
            && (known = take_copy(in, n_known, 4)) && (dv_known = take_copy(in, n_known, 8))
            && (values = calloc(n_unknown ? n_unknown : 1, sizeof *values))) {
            status = s->fmi.get_directional_derivative(s->component, unknown, n_unknown, known, n_known,
                                                       dv_known, values);
            if (status <= fmi2Warning)
                put(&s->results, values, n_unknown * sizeof *values);
        }
    } else if (take_refs(in, &n_known, &known) == 0 && (order = take_copy(in, n_known, sizeof *order))) {
        if (op == OP_SET_REAL_INPUT_DERIVATIVES) {
            if ((values = take_copy(in, n_known, sizeof *values)))
                status = s->fmi.set_real_input_derivatives(s->component, known, n_known, order, values);
        } else if ((values = calloc(n_known ? n_known : 1, sizeof *values))) {
            status = s->fmi.get_real_output_derivatives(s->component, known, n_known, order, values);
            if (status <= fmi2Warning)
                put(&s->results, values, n_known * sizeof *values);
        }
    }
    free(unknown);
    free(known);
    free(order);
    free(dv_known);
    free(values);
    return status;
}

/* Serve one request (its op read, in->at at its arguments); the results go to s->results. */
static fmi2Status serve_call(Server *s, enum op op, Buf *in)
{
    fmi2Component c = s->component;
    if (op != OP_INSTANTIATE && op != OP_FREE && !c) {
        note(s, fmi2Error, "the model process holds no instance: fmi2Instantiate failed");
        return fmi2Error;
    }
    switch (op) {
    case OP_INSTANTIATE:
        return instantiate(s, in);
    case OP_FREE:
        if (c)
            s->fmi.free_instance(c);
        s->component = NULL;
        return fmi2OK;
    case OP_SET_DEBUG_LOGGING:
        return set_debug_logging(s, in);
    case OP_SETUP_EXPERIMENT:
        return setup_experiment(s, in);
    case OP_ENTER_INITIALIZATION:
        return s->fmi.enter_initialization(c);
    case OP_EXIT_INITIALIZATION:
        return s->fmi.exit_initialization(c);
    case OP_TERMINATE:
        return s->fmi.terminate(c);
    case OP_RESET:
        return s->fmi.reset(c);
    case OP_CANCEL_STEP:
        return s->fmi.cancel_step(c);
    case OP_GET_REAL:
        return get_real(s, in);
    case OP_GET_INTEGER:
        return get_integer(s, in);
    case OP_GET_BOOLEAN:
        return get_boolean(s, in);
    case OP_GET_STRING:
        return get_string(s, in);
    case OP_SET_REAL:
        return set_real(s, in);
    case OP_SET_INTEGER:
        return set_integer(s, in);
    case OP_SET_BOOLEAN:
        return set_boolean(s, in);
    case OP_SET_STRING:
        return set_string(s, in);
    case OP_DO_STEP:
        return do_step(s, in);
    case OP_GET_STATUS:
    case OP_GET_REAL_STATUS:
    case OP_GET_INTEGER_STATUS:
    case OP_GET_BOOLEAN_STATUS:
    case OP_GET_STRING_STATUS:
        return get_status_of(s, op, in);
    case OP_GET_FMU_STATE:
    case OP_SET_FMU_STATE:
    case OP_FREE_FMU_STATE:
    case OP_SERIALIZED_SIZE:
    case OP_SERIALIZE:
    case OP_DESERIALIZE:
        return state_call(s, op, in);
    case OP_GET_DIRECTIONAL_DERIVATIVE:
    case OP_SET_REAL_INPUT_DERIVATIVES:
    case OP_GET_REAL_OUTPUT_DERIVATIVES:
        return derivatives(s, op, in);
    default:
        note(s, fmi2Error, "the model process got a request it does not know");
        return fmi2Error;
    }
}

/* The reply of a call that returned status, in s->reply: the status, the call's log records, and its results
 * where it succeeded; the records and results are then cleared. */
static void build_reply(Server *s, fmi2Status status)
{
    s->reply.size = s->reply.failed = 0;
    put_i32(&s->reply, status);
    put_u32(&s->reply, s->logs.failed ? 0 : s->nlogs);
    if (!s->logs.failed)
        put(&s->reply, s->logs.data, s->logs.size);
    if (status <= fmi2Warning)
        put(&s->reply, s->results.data, s->results.size);
    s->logs.size = s->logs.failed = 0, s->nlogs = 0;
    s->results.size = s->results.failed = 0;
}

/* Serve the request in `in` (its op in *op, N_OPS where it has none); its reply in s->reply. */
static fmi2Status answer(Server *s, Buf *in, uint32_t *op)
{
    fmi2Status status;
    *op = N_OPS;
    if (take(in, op, sizeof *op)) {
        note(s, fmi2Error, "the model process got a request without its op");
        status = fmi2Error;
    } else {
        status = serve_call(s, (enum op)*op, in);
        if (status <= fmi2Warning && s->results.failed) {
            note(s, fmi2Error, "the model process ran out of memory for the call's results");
            status = fmi2Error;
        }
    }
    build_reply(s, status);
    return status;
}

static void init_server(Server *s)
{
    memset(s, 0, sizeof *s);
    s->callbacks.logger = logger;
    s->callbacks.allocateMemory = calloc;
    s->callbacks.freeMemory = free;
    s->callbacks.componentEnvironment = s;
}

static int serve(int sock, int channel_fd, const char *library)
{
    static const int32_t out_of_memory[2] = {fmi2Error, 0};
    Server s;
    Buf in = {0};
    uint32_t seen = 0, op;
    const char *err;
    struct stat info;
    Channel *ch = fstat(channel_fd, &info) == 0 && (size_t)info.st_size > sizeof(Channel)
                      ? mmap(NULL, (size_t)info.st_size, PROT_READ | PROT_WRITE, MAP_SHARED, channel_fd, 0)
                      : MAP_FAILED;
    if (ch == MAP_FAILED || ch->capacity > (size_t)info.st_size - sizeof(Channel)) {
        fprintf(stderr, "softroll_server: descriptor %d is not a channel\n", channel_fd);
        return 2;
    }
    init_server(&s);
    err = load(&s.fmi, library);
    while (channel_receive(ch, sock, MODEL_SIDE, &seen, &in, SPIN_S) == 0) {
        if (err) {                      /* every call is refused with the cause */
            note(&s, fmi2Error, err);
            build_reply(&s, fmi2Error);
            op = N_OPS;
        } else {
            answer(&s, &in, &op);
        }
        if (s.reply.failed ? channel_send(ch, sock, MODEL_SIDE, (const char *)out_of_memory, sizeof out_of_memory)
                           : channel_send(ch, sock, MODEL_SIDE, s.reply.data, s.reply.size))
            break;
        if (op == OP_FREE)
            return 0;
    }
    if (s.component)                    /* the host went away: free the instance, as it would have */
        s.fmi.free_instance(s.component);
    return 0;
}

/* ------------------------------------------------------------------ the probe (build time) */
static void probe_request(Server *s, enum op op, const Buf *args)
{
    Buf in = {0};
    uint32_t code = (uint32_t)op, done;
    put_u32(&in, code);
    if (args)
        put(&in, args->data, args->size);
    answer(s, &in, &done);
    free(in.data);
}

/* "1,2,3" as a request's value references */
static void put_refs_text(Buf *b, const char *list)
{
    Buf refs = {0};
    uint32_t n = 0;
    char *end;
    while (*list) {
        put_u32(&refs, (uint32_t)strtoul(list, &end, 10));
        n++;
        list = *end == ',' ? end + 1 : end + strlen(end);
    }
    put_u32(b, n);
    put(b, refs.data, refs.size);
    free(refs.data);
}

static int probe(char **argv)
{
    const char *library = argv[0], *uri = argv[1], *guid = argv[2], *out = argv[3];
    static const enum op getters[] = {OP_GET_REAL, OP_GET_INTEGER, OP_GET_BOOLEAN, OP_GET_STRING};
    Server s;
    Buf a = {0};
    const char *err;
    uint64_t state = 0, size = 0;
    int i, (*ensure)(void), (*run)(const char *, void *);
    void (*release)(int);
    init_server(&s);
    if ((err = load(&s.fmi, library))) {
        fprintf(stderr, "softroll_server --probe: %s\n", err);
        return 1;
    }
    setenv("SOFTROLL_PROBE_OUT", out, 1);       /* before the interpreter starts: os.environ has it */
#define ARGS(...) (a.size = 0, __VA_ARGS__, &a)
    probe_request(&s, OP_INSTANTIATE, ARGS(put_i32(&a, fmi2CoSimulation), put_i32(&a, 0), put_i32(&a, 1),
                                           put_str(&a, "probe"), put_str(&a, guid), put_str(&a, uri)));
    if (!s.component) {
        fprintf(stderr, "softroll_server --probe: fmi2Instantiate failed\n");
        return 1;
    }
    probe_request(&s, OP_SETUP_EXPERIMENT, ARGS(put_i32(&a, 0), put_f64(&a, 0.0), put_f64(&a, 0.0),
                                                put_i32(&a, 0), put_f64(&a, 0.0)));
    probe_request(&s, OP_ENTER_INITIALIZATION, NULL);
    probe_request(&s, OP_EXIT_INITIALIZATION, NULL);
    for (i = 0; i < 5; i++)
        probe_request(&s, OP_DO_STEP, ARGS(put_f64(&a, i * 1e-3), put_f64(&a, 1e-3), put_i32(&a, 1)));
    for (i = 0; i < 4; i++)
        probe_request(&s, getters[i], ARGS(put_refs_text(&a, argv[4 + i])));
    probe_request(&s, OP_GET_FMU_STATE, ARGS(put_u64(&a, 0)));
    if (s.reply.size >= 16)
        memcpy(&state, s.reply.data + s.reply.size - 8, 8);
    probe_request(&s, OP_SET_FMU_STATE, ARGS(put_u64(&a, state)));
    probe_request(&s, OP_SERIALIZED_SIZE, ARGS(put_u64(&a, state)));
    if (s.reply.size >= 16)
        memcpy(&size, s.reply.data + s.reply.size - 8, 8);
    probe_request(&s, OP_SERIALIZE, ARGS(put_u64(&a, state), put_u64(&a, size)));
    if (s.reply.size >= size) {
        Buf data = {0};
        put_text(&data, s.reply.data + s.reply.size - size, size);
        probe_request(&s, OP_DESERIALIZE, &data);
        free(data.data);
    }
    probe_request(&s, OP_FREE_FMU_STATE, ARGS(put_u64(&a, state)));
    probe_request(&s, OP_DO_STEP, ARGS(put_f64(&a, 5e-3), put_f64(&a, -1.0), put_i32(&a, 1)));   /* refused */
    probe_request(&s, OP_TERMINATE, NULL);
    probe_request(&s, OP_FREE, NULL);
    free(a.data);
    /* the interpreter the loader started: the files of its modules */
    *(void **)&ensure = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    *(void **)&release = dlsym(RTLD_DEFAULT, "PyGILState_Release");
    *(void **)&run = dlsym(RTLD_DEFAULT, "PyRun_SimpleStringFlags");
    if (!ensure || !release || !run) {
        fprintf(stderr, "softroll_server --probe: no interpreter in this process\n");
        return 1;
    }
    i = ensure();
    if (run("import os, sys\n"
            "files = sorted({os.path.realpath(m.__file__) for m in list(sys.modules.values())\n"
            "                if getattr(m, '__file__', None)})\n"
            "with open(os.environ['SOFTROLL_PROBE_OUT'], 'w', encoding='utf-8') as f:\n"
            "    f.write('\\n'.join(files) + '\\n')\n", NULL) != 0) {
        fprintf(stderr, "softroll_server --probe: listing the modules failed\n");
        return 1;
    }
    release(i);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 10 && !strcmp(argv[1], "--probe"))
        return probe(argv + 2);
    if (argc != 4) {
        fprintf(stderr, "usage: %s SOCKET_FD CHANNEL_FD LIBRARY | --probe LIBRARY RESOURCES_URI GUID OUT "
                        "REALS INTEGERS BOOLEANS STRINGS\n(the model process of a standalone softroll FMU)\n",
                argv[0]);
        return 2;
    }
    return serve(atoi(argv[1]), atoi(argv[2]), argv[3]);
}
