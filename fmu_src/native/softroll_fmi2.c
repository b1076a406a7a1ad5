/*
 * softroll_fmi2.c - FMI 2.0 co-simulation binary for softroll's pythonfmu slaves.
 *
 * Replaces pythonfmu 0.7.0's binaries/linux64/<modelIdentifier>.so and keeps its Python slave API: the
 * Fmi2Slave subclass of the module named in resources/slavemodule.txt, created with the keyword arguments
 * instance_name, resources, logger, visible, and called through the same methods. Differences:
 *
 *  - No link to libpython, no LD_PRELOAD: the Python C API (stable ABI only, PyObject opaque, no Python
 *    headers) is resolved with dlsym, from the process if it has Python already (a Python host, another
 *    FMU), else from the libpython recorded in resources/softroll_python.txt (SOFTROLL_LIBPYTHON).
 *  - One interpreter per process, shared by all FMUs in it. Started here when the process has none, with
 *    the recorded PYTHONHOME (for the initialisation only) and site-packages; never finalised: there is
 *    no destructor and no exit handler, and Python holds no pointer into this library (pinned anyway).
 *  - A Python exception is logged (type, message, innermost frame) and returned as fmi2Error; a NULL
 *    argument or a call on an instance whose re-creation failed returns fmi2Error.
 *  - Per call, as little as possible besides the slave's own method: its bound methods are looked up once
 *    per slave object; value references and numbers pass as Python lists built and read here (a getter's
 *    result of other types, as strings, through the helper's struct code); the log queue is drained only
 *    when it holds records.
 *
 * Build: cc -O2 -shared -fPIC -fvisibility=hidden -pthread -o <modelIdentifier>.so softroll_fmi2.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <unistd.h>

#include "softroll_native.h"

#ifndef SOFTROLL_MODEL_IDENTIFIER
#define SOFTROLL_MODEL_IDENTIFIER "softroll"
#endif
#define RUNTIME_FILE "softroll_python.txt"
#define EXPORT __attribute__((visibility("default")))

/* ------------------------------------------------------------------ Python C API, resolved at run time */
typedef struct _object PyObject;        /* opaque: only pointers are passed around */
typedef ssize_t Py_ssize_t;
#define Py_file_input 257

#define PY_API(X)                                                                           \
    X(int, Py_IsInitialized, (void))                                                        \
    X(void, Py_InitializeEx, (int))                                                         \
    X(void *, PyEval_SaveThread, (void))                                                    \
    X(int, PyGILState_Ensure, (void))                                                       \
    X(void, PyGILState_Release, (int))                                                      \
    X(void, Py_IncRef, (PyObject *))                                                        \
    X(void, Py_DecRef, (PyObject *))                                                        \
    X(PyObject *, Py_BuildValue, (const char *, ...))                                       \
    X(PyObject *, Py_CompileString, (const char *, const char *, int))                      \
    X(PyObject *, PyEval_EvalCode, (PyObject *, PyObject *, PyObject *))                    \
    X(PyObject *, PyEval_GetBuiltins, (void))                                               \
    X(PyObject *, PyModule_New, (const char *))                                             \
    X(PyObject *, PyModule_GetDict, (PyObject *))                                           \
    X(int, PyDict_SetItemString, (PyObject *, const char *, PyObject *))                    \
    X(PyObject *, PyObject_GetAttrString, (PyObject *, const char *))                       \
    X(PyObject *, PyObject_Call, (PyObject *, PyObject *, PyObject *))                      \
    X(PyObject *, PyObject_CallObject, (PyObject *, PyObject *))                            \
    X(int, PyObject_IsTrue, (PyObject *))                                                   \
    X(void, PyErr_Fetch, (PyObject **, PyObject **, PyObject **))                           \
    X(void, PyErr_Restore, (PyObject *, PyObject *, PyObject *))                            \
    X(void, PyErr_NormalizeException, (PyObject **, PyObject **, PyObject **))              \
    X(void, PyErr_Clear, (void))                                                            \
    X(PyObject *, PyBytes_FromStringAndSize, (const char *, Py_ssize_t))                    \
    X(char *, PyBytes_AsString, (PyObject *))                                               \
    X(Py_ssize_t, PyBytes_Size, (PyObject *))                                              \
    X(PyObject *, PyErr_Occurred, (void))                                                   \
    X(PyObject *, PyObject_Type, (PyObject *))                                              \
    X(PyObject *, PyTuple_New, (Py_ssize_t))                                                \
    X(int, PyTuple_SetItem, (PyObject *, Py_ssize_t, PyObject *))                           \
    X(PyObject *, PyList_New, (Py_ssize_t))                                                 \
    X(int, PyList_SetItem, (PyObject *, Py_ssize_t, PyObject *))                            \
    X(PyObject *, PyList_GetItem, (PyObject *, Py_ssize_t))                                 \
    X(Py_ssize_t, PyList_Size, (PyObject *))                                                \
    X(PyObject *, PyFloat_FromDouble, (double))                                             \
    X(double, PyFloat_AsDouble, (PyObject *))                                               \
    X(PyObject *, PyLong_FromLong, (long))                                                  \
    X(PyObject *, PyLong_FromUnsignedLong, (unsigned long))                                 \
    X(long, PyLong_AsLong, (PyObject *))                                                    \
    X(PyObject *, PyBool_FromLong, (long))

/* Type objects (data symbols), compared with PyObject_Type for the exact types of values. */
#define PY_TYPES(X) X(PyFloat_Type) X(PyLong_Type) X(PyBool_Type) X(PyList_Type)

#define PY_FIELD(ret, name, args) ret (*name) args;
#define PY_TYPE_FIELD(name) PyObject *name;
static struct { PY_API(PY_FIELD) PY_TYPES(PY_TYPE_FIELD) } py;

/* Python side of the loader: sys.path, the slave class, values and log records as packed bytes. */
static const char HELPER[] =
    "import importlib, os, struct, sys, traceback\n"
    "CODES = {'real': 'd', 'integer': 'i', 'boolean': 'i'}\n"
    "def enc(text):\n"
    "    return str(text).replace(chr(0), ' ').encode('utf-8', 'replace') + bytes(1)\n"
    "def start(resources, paths, version, own):\n"      /* own: Python was started by this loader */
    "    here = '%d.%d' % sys.version_info[:2]\n"
    "    site = [i for i, p in enumerate(sys.path) if own and ('site-packages' in p or 'dist-packages' in p)]\n"
    "    at = site[0] if site else len(sys.path)\n"   /* the recorded packages before the interpreter's own */
    "    for p in paths.split('\\n') if version in ('', here) else ():\n"
    "        if p and p not in sys.path:\n"
    "            sys.path.insert(at, p)\n"
    "            at += 1\n"
    "    if resources not in sys.path:\n"
    "        sys.path.insert(0, resources)\n"
    "    if version in ('', here):\n"
    "        return b''\n"
    "    return enc('this process runs Python %s, the FMU was built with Python %s: its site-packages '\n"
    "               'are not added to sys.path' % (here, version))\n"
    "def slave_class(resources):\n"
    "    with open(os.path.join(resources, 'slavemodule.txt'), encoding='utf-8') as f:\n"
    "        name = f.readline().strip()\n"
    "    try:\n"
    "        module = importlib.import_module(name)\n"
    "    except ModuleNotFoundError as exc:\n"          /* a package of the host's Python, not the FMU's own */
    "        top = (exc.name or '').split('.')[0]\n"
    "        if not top or top == name or os.path.exists(os.path.join(resources, top)):\n"
    "            raise\n"
    "        raise ModuleNotFoundError('this FMU imports %s, which the Python it runs in (CPython %s at %s) lacks: '\n"
    "                                  'install it there (pip install %s), or set SOFTROLL_PYTHONPATH to a '\n"
    "                                  'site-packages that has it; or use standalone FMUs, which carry their '\n"
    "                                  'runtime (softroll build --standalone)'\n"
    "                                  % (top, '%d.%d' % sys.version_info[:2],\n"
    "                                  sys.prefix, top), name=top) from None\n"
    "    best, depth = None, 0\n"                           /* deepest Fmi2Slave in the MRO, as pythonfmu */
    "    for obj in list(vars(module).values()):\n"
    "        for i, base in enumerate(obj.__mro__ if isinstance(obj, type) else ()):\n"
    "            if i > depth and base.__name__ == 'Fmi2Slave':\n"
    "                best, depth = obj, i\n"
    "    if best is None:\n"
    "        raise TypeError('module %s defines no subclass of Fmi2Slave' % module.__name__)\n"
    "    return best\n"
    "def drain(queue):\n"                                  /* records: status digit, category\\0, msg\\0 */
    "    if not isinstance(queue, list):\n"
    "        return b''\n"
    "    n = len(queue)\n"
    "    out = [b'%d' % min(max(int(m.status), 0), 4) + enc(m.category or '') + enc(m.msg) for m in queue[:n]]\n"
    "    del queue[:n]\n"
    "    return b''.join(out)\n"
    "def refs(vrs):\n"
    "    return list(struct.unpack('=%dI' % (len(vrs) // 4), vrs))\n"
    "def set_values(slave, kind, vrs, data):\n"           /* strings; the numbers are converted in C */
    "    values = [s.decode('utf-8') for s in data.split(bytes(1))[:-1]]\n"
    "    getattr(slave, 'set_' + kind)(refs(vrs), values)\n"
    "def get_strings(slave, vrs):\n"
    "    return get_values('string', len(vrs) // 4, slave.get_string(refs(vrs)))\n"
    "def get_values(kind, n, values):\n"  /* what get_<kind> returned, packed; numbers: where C cannot convert */
    "    values = list(values)\n"
    "    if len(values) != n:\n"
    "        raise ValueError('get_%s returned %d values for %d value references' % (kind, len(values), n))\n"
    "    if kind == 'string':\n"
    "        return b''.join(enc(v) for v in values)\n"
    "    if kind == 'boolean':\n"
    "        values = [1 if v else 0 for v in values]\n"
    "    return struct.pack('=%d%s' % (n, CODES[kind]), *values)\n"
    "def describe(exc, tb):\n"
    "    text = ' '.join(line.strip() for line in traceback.format_exception_only(type(exc), exc))\n"
    "    frames = traceback.extract_tb(tb) if tb is not None else []\n"
    "    if frames:\n"
    "        text += ' (%s:%s in %s)' % (os.path.basename(frames[-1].filename), frames[-1].lineno,\n"
    "                                    frames[-1].name)\n"
    "    return enc(text)\n"
    "def restore_env(name, value):\n"                      /* os.environ still holds our PYTHONHOME */
    "    if value is None:\n"
    "        os.environ.pop(name, None)\n"
    "    else:\n"
    "        os.environ[name] = value\n";

static PyObject *helper;                /* module object running HELPER (not in sys.modules) */
static int own_python;                  /* this copy of the library initialised the interpreter */
static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;

/* ------------------------------------------------------------------ instance */
/* The slave's methods the FMI functions call, looked up once per slave object (bound methods). */
#define SLAVE_METHODS(X)                                                                    \
    X(SETUP_EXPERIMENT, "setup_experiment") X(ENTER_INITIALIZATION, "enter_initialization_mode") \
    X(EXIT_INITIALIZATION, "exit_initialization_mode") X(TERMINATE, "terminate") X(DO_STEP, "do_step") \
    X(GET_REAL, "get_real") X(GET_INTEGER, "get_integer") X(GET_BOOLEAN, "get_boolean")     \
    X(SET_REAL, "set_real") X(SET_INTEGER, "set_integer") X(SET_BOOLEAN, "set_boolean")     \
    X(GET_FMU_STATE, "_get_fmu_state") X(SET_FMU_STATE, "_set_fmu_state")                     \
    X(GET_DIRECTIONAL_DERIVATIVE, "get_directional_derivative")
#define METHOD_ENUM(id, name) M_##id,
#define METHOD_NAME(id, name) name,
enum { SLAVE_METHODS(METHOD_ENUM) N_METHODS };
static const char *const method_names[N_METHODS] = { SLAVE_METHODS(METHOD_NAME) };

typedef struct {
    char *name, *resources;             /* instance name, resources folder (decoded URI) */
    fmi2CallbackFunctions cb;
    int visible, logging_on;
    char **categories;                  /* fmi2SetDebugLogging filter; none: all categories */
    size_t ncategories;
    PyObject *cls, *slave, *queue;      /* slave class, instance (NULL if its re-creation failed), log queue */
    PyObject *methods[N_METHODS];       /* slave.<method_names[i]>, once looked up; NULL before */
    PyObject *strings;                  /* keeps the last fmi2GetString values alive */
    double last_time;                   /* fmi2LastSuccessfulTime */
    int wants_to_terminate;             /* fmi2Terminated: do_step returned False */
} Comp;

typedef struct {                        /* resources/softroll_python.txt, environment overrides applied */
    char libpython[4096], home[4096], version[32], paths[16384];   /* paths: one per line */
} Runtime;

static const char *category_of(fmi2Status s)
{
    static const char *names[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                  "logStatusFatal", "logAll"};
    return names[(unsigned)s < 6 ? s : 0];
}

/* Send one message to the host's logger: errors always, the rest only with debug logging on for it. */
static void emit(const Comp *m, fmi2Status status, const char *category, const char *message)
{
    size_t i;
    char *text;
    int wanted = m->logging_on && m->ncategories == 0;
    for (i = 0; m->logging_on && i < m->ncategories && !wanted; i++)
        wanted = strcmp(m->categories[i], category ? category : "") == 0;
    if (!m->cb.logger || (status < fmi2Error && !wanted) || !(text = printf_escaped(message)))
        return;
    m->cb.logger(m->cb.componentEnvironment, m->name, status, category, text);
    free(text);
}

static fmi2Status say(const Comp *m, fmi2Status status, const char *format, ...)
{
    char text[2048];
    va_list ap;
    va_start(ap, format);
    vsnprintf(text, sizeof text, format, ap);
    va_end(ap);
    emit(m, status, category_of(status), text);
    return status;
}

/* ------------------------------------------------------------------ Python calls (GIL held) */
static PyObject *none(void) { return py.Py_BuildValue(""); }

static PyObject *bytes(const void *data, size_t size)
{
    return py.PyBytes_FromStringAndSize((const char *)data, (Py_ssize_t)size);
}

/* obj.name(*args); steals args (NULL after a failed Py_BuildValue: the error propagates). */
static PyObject *call(PyObject *obj, const char *name, PyObject *args)
{
    PyObject *f = args ? py.PyObject_GetAttrString(obj, name) : NULL;
    PyObject *result = f ? py.PyObject_CallObject(f, args) : NULL;
    py.Py_DecRef(f);
    py.Py_DecRef(args);
    return result;
}

/* m->slave.<method_names[which]>(*args), the bound method looked up on its first call; steals args. */
static PyObject *slave_call(Comp *m, int which, PyObject *args)
{
    PyObject *f = args ? m->methods[which] : NULL, *result;
    if (args && !f && (f = py.PyObject_GetAttrString(m->slave, method_names[which]))) {
        if (m->methods[which])          /* looked up meanwhile (Python code ran): keep the first */
            py.Py_DecRef(f);
        else
            m->methods[which] = f;
        f = m->methods[which];
    }
    if (f)
        py.Py_IncRef(f);                /* held while it runs, whatever happens to the cache */
    result = f ? py.PyObject_CallObject(f, args) : NULL;
    py.Py_DecRef(f);
    py.Py_DecRef(args);
    return result;
}

static void forget_methods(Comp *m)
{
    int i;
    for (i = 0; i < N_METHODS; i++) {
        PyObject *f = m->methods[i];
        m->methods[i] = NULL;
        py.Py_DecRef(f);
    }
}

/* A tuple of the given new references (stolen, NULL-safe: NULL if any is). */
static PyObject *tuple(int n, PyObject *a, PyObject *b)
{
    PyObject *t = a && (n < 2 || b) ? py.PyTuple_New(n) : NULL;
    if (t) {
        py.PyTuple_SetItem(t, 0, a);
        if (n > 1)
            py.PyTuple_SetItem(t, 1, b);
        return t;
    }
    py.Py_DecRef(a);
    py.Py_DecRef(b);
    return NULL;
}

/* [vr[0], ..., vr[nvr - 1]] as Python ints. */
static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    PyObject *list = py.PyList_New((Py_ssize_t)nvr), *item;
    size_t i;
    for (i = 0; list && i < nvr; i++) {
        if (!(item = py.PyLong_FromUnsignedLong(vr[i]))) {
            py.Py_DecRef(list);
            return NULL;
        }
        py.PyList_SetItem(list, (Py_ssize_t)i, item);
    }
    return list;
}

static int exact_type(PyObject *obj, PyObject *type)
{
    PyObject *t = py.PyObject_Type(obj);
    py.Py_DecRef(t);                    /* obj keeps its type alive */
    return t == type;
}

/* Log the pending Python exception as the failure of `what`; fmi2Error. */
static fmi2Status report(const Comp *m, const char *what)
{
    PyObject *type, *value, *tb, *text;
    py.PyErr_Fetch(&type, &value, &tb);
    py.PyErr_NormalizeException(&type, &value, &tb);
    text = value ? call(helper, "describe", py.Py_BuildValue("(ON)", value, tb ? (py.Py_IncRef(tb), tb) : none()))
                 : NULL;
    say(m, fmi2Error, "%s: %s", what, text ? py.PyBytes_AsString(text) : "unknown Python error");
    if (!text)
        py.PyErr_Clear();
    py.Py_DecRef(text);
    py.Py_DecRef(type);
    py.Py_DecRef(value);
    py.Py_DecRef(tb);
    return fmi2Error;
}

/* Forward the slave's queued LogMsg records to the logger and empty the queue (no Python error pending). */
static void forward_log(const Comp *m)
{
    Py_ssize_t queued = m->queue ? py.PyList_Size(m->queue) : 0;
    PyObject *blob;
    const char *p, *end;
    if (queued == 0)                    /* an empty list, as after most calls: nothing to drain */
        return;
    if (queued < 0)                     /* not a list: helper.drain decides */
        py.PyErr_Clear();
    blob = call(helper, "drain", py.Py_BuildValue("(O)", m->queue));
    p = blob ? py.PyBytes_AsString(blob) : NULL;
    if (!p) {
        if (m->queue)
            report(m, "reading the slave's log queue");
        py.Py_DecRef(blob);
        return;
    }
    for (end = p + py.PyBytes_Size(blob); p < end;) {
        const char *category = p + 1, *message = category + strlen(category) + 1;
        emit(m, (fmi2Status)(p[0] - '0'), *category ? category : NULL, message);
        p = message + strlen(message) + 1;
    }
    py.Py_DecRef(blob);
}

/* End of a slave call: forward its log, then its exception if it raised (result NULL). The result goes
 * to *out (a new reference) or is released. */
static fmi2Status finish(const Comp *m, const char *what, PyObject *result, PyObject **out)
{
    PyObject *type, *value, *tb;
    if (!result) {
        py.PyErr_Fetch(&type, &value, &tb);
        forward_log(m);
        py.PyErr_Restore(type, value, tb);
        return report(m, what);
    }
    forward_log(m);
    if (out)
        *out = result;
    else
        py.Py_DecRef(result);
    return fmi2OK;
}

/* Take the GIL for a call on the slave of c; NULL (GIL not taken) if there is none. */
static Comp *enter(fmi2Component c, int *gil)
{
    Comp *m = c;
    if (!m)
        return NULL;
    *gil = py.PyGILState_Ensure();
    if (m->slave)
        return m;
    say(m, fmi2Error, "no slave instance: its re-creation in fmi2Reset failed");
    py.PyGILState_Release(*gil);
    return NULL;
}

/* ------------------------------------------------------------------ starting Python (once per process) */
static void read_runtime(const char *resources, Runtime *rt)
{
    char path[4200], line[8192], *value;
    const char *env;
    FILE *f;
    memset(rt, 0, sizeof *rt);
    snprintf(path, sizeof path, "%s/%s", resources, RUNTIME_FILE);
    if ((f = fopen(path, "r"))) {
        while (fgets(line, sizeof line, f)) {
            if (line[0] == '#' || !(value = strchr(line, '=')))
                continue;
            *value++ = '\0';
            value[strcspn(value, "\r\n")] = '\0';
            if (!strcmp(line, "libpython"))
                snprintf(rt->libpython, sizeof rt->libpython, "%s", value);
            else if (!strcmp(line, "home"))
                snprintf(rt->home, sizeof rt->home, "%s", value);
            else if (!strcmp(line, "version"))
                snprintf(rt->version, sizeof rt->version, "%s", value);
            else if (!strcmp(line, "path") && strlen(rt->paths) + strlen(value) + 2 < sizeof rt->paths)
                strcat(strcat(rt->paths, value), "\n");
        }
        fclose(f);
    }
    if ((env = getenv("SOFTROLL_LIBPYTHON"))) {  /* another Python: its version from its name, libpython3.12.so */
        const char *base = strrchr(env, '/') ? strrchr(env, '/') + 1 : env;
        int major, minor;
        snprintf(rt->libpython, sizeof rt->libpython, "%s", env);
        if (sscanf(base, "libpython%d.%d", &major, &minor) == 2)
            snprintf(rt->version, sizeof rt->version, "%d.%d", major, minor);
    }
    if ((env = getenv("SOFTROLL_PYTHON_VERSION")))
        snprintf(rt->version, sizeof rt->version, "%s", env);
    if ((env = getenv("SOFTROLL_PYTHONHOME")))
        snprintf(rt->home, sizeof rt->home, "%s", env);
    if ((env = getenv("SOFTROLL_PYTHONPATH"))) {
        char *p = rt->paths;
        snprintf(rt->paths, sizeof rt->paths, "%s", env);
        while ((p = strchr(p, ':')))
            *p = '\n';
    }
}

/* Resolve the API: from the process's Python if any (pinned: never unloaded), else dlopen libpython. */
static int load_api(const Runtime *rt, char *err, size_t n)
{
    const char *libpython = rt->libpython;
    void *lib = RTLD_DEFAULT, *probe = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    Dl_info info;
    if (probe) {
        if (dladdr(probe, &info) && info.dli_fname)
            dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    } else if (!*libpython) {
        snprintf(err, n, "no Python in this process and no libpython recorded in resources/" RUNTIME_FILE
                 "; set SOFTROLL_LIBPYTHON to a CPython 3.11 or later shared libpython (SOFTROLL_PYTHONHOME, "
                 "SOFTROLL_PYTHONPATH: its home, and a site-packages with the packages this FMU imports)");
        return -1;
    } else if (!(lib = dlopen(libpython, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE))) {
        snprintf(err, n, "cannot load libpython %.2000s (%.1000s): this ordinary FMU runs in a CPython %s "
                 "installed on this machine: install one with a shared libpython and the packages this FMU imports (numpy; scipy "
                 "for SoftLayer), or set SOFTROLL_LIBPYTHON, SOFTROLL_PYTHONHOME and SOFTROLL_PYTHONPATH to one; "
                 "or use standalone FMUs, which carry their runtime (softroll build --standalone)",
                 libpython, dlerror(), *rt->version ? rt->version : "3.11 or later");
        return -1;
    }
#define PY_RESOLVE(ret, name, args)                                                         \
    if (!(*(void **)&py.name = dlsym(lib, #name))) {                                        \
        snprintf(err, n, "%s has no %s: not a CPython 3 library", probe ? "this process" : libpython, #name); \
        return -1;                                                                          \
    }
    PY_API(PY_RESOLVE)
#define PY_TYPE_RESOLVE(name) PY_RESOLVE(, name, )
    PY_TYPES(PY_TYPE_RESOLVE)
    return 0;
}

static int load_helper(char *err, size_t n)
{
    PyObject *code = py.Py_CompileString(HELPER, "<softroll_fmi2>", Py_file_input), *result = NULL;
    PyObject *module = code ? py.PyModule_New("softroll_fmi2") : NULL;
    PyObject *globals = module ? py.PyModule_GetDict(module) : NULL, *builtins = py.PyEval_GetBuiltins();
    if (globals && builtins && py.PyDict_SetItemString(globals, "__builtins__", builtins) == 0)
        result = py.PyEval_EvalCode(code, globals, globals);
    py.Py_DecRef(code);
    py.Py_DecRef(result);
    if (!result) {
        py.PyErr_Clear();
        py.Py_DecRef(module);
        snprintf(err, n, "the loader's Python helper code failed to run");
        return -1;
    }
    helper = module;
    return 0;
}

/* Initialise Python with PYTHONHOME set for the initialisation only; leaves the GIL released. */
static int initialize(const Runtime *rt, char *err, size_t n)
{
    char check[4200], *saved = getenv("PYTHONHOME") ? strdup(getenv("PYTHONHOME")) : NULL;
    int rc;
    snprintf(check, sizeof check, "%.*s/lib/python%s/encodings/__init__.py", (int)strcspn(rt->home, ":"),
             rt->home, rt->version);
    if (*rt->home && *rt->version && access(check, R_OK) != 0) {   /* Py_Initialize would abort() */
        snprintf(err, n, "PYTHONHOME %s has no Python %s standard library: set SOFTROLL_PYTHONHOME to the home of "
                 "the CPython of SOFTROLL_LIBPYTHON (SOFTROLL_PYTHON_VERSION: its version)", rt->home, rt->version);
        free(saved);
        return -1;
    }
    if (*rt->home)
        setenv("PYTHONHOME", rt->home, 1);
    py.Py_InitializeEx(0);              /* 0: the host keeps its signal handlers */
    own_python = 1;
    if (saved)
        setenv("PYTHONHOME", saved, 1);
    else
        unsetenv("PYTHONHOME");
    rc = load_helper(err, n);
    if (rc == 0)
        py.Py_DecRef(call(helper, "restore_env", py.Py_BuildValue("(sz)", "PYTHONHOME", saved)));
    py.PyErr_Clear();
    py.PyEval_SaveThread();             /* every FMI call takes the GIL with PyGILState_Ensure */
    free(saved);
    return rc;
}

static int start_python(const Comp *m, const Runtime *rt)
{
    static int started;                 /* per copy of this library; the interpreter is per process */
    char err[4400] = "";
    Dl_info self;
    int rc = 0, gil;
    pthread_mutex_lock(&start_lock);
    if (!started) {
        rc = load_api(rt, err, sizeof err);
        if (rc == 0 && !py.Py_IsInitialized()) {
            rc = initialize(rt, err, sizeof err);
        } else if (rc == 0) {
            gil = py.PyGILState_Ensure();
            rc = load_helper(err, sizeof err);
            py.PyGILState_Release(gil);
        }
        /* pin this library: a dlclose by the host must not unmap code while the interpreter lives on */
        if ((started = rc == 0) && dladdr(&helper, &self) && self.dli_fname)
            dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    }
    pthread_mutex_unlock(&start_lock);
    if (rc != 0)
        say(m, fmi2Error, SOFTROLL_MODEL_IDENTIFIER ": cannot start Python: %s", err);
    return rc;
}

/* (Re-)create the slave as pythonfmu does: cls(instance_name=, resources=, logger=, visible=). */
static fmi2Status new_slave(Comp *m)
{
    PyObject *args = py.Py_BuildValue("()"), *kwargs = py.Py_BuildValue(
        "{sssssnsi}", "instance_name", m->name, "resources", m->resources, "logger", (Py_ssize_t)(intptr_t)m,
        "visible", m->visible);
    forward_log(m);                     /* what the old instance still queued */
    forget_methods(m);
    py.Py_DecRef(m->queue);
    py.Py_DecRef(m->slave);
    m->queue = NULL;
    m->slave = args && kwargs ? py.PyObject_Call(m->cls, args, kwargs) : NULL;
    py.Py_DecRef(args);
    py.Py_DecRef(kwargs);
    if (m->slave)
        m->queue = call(m->slave, "_get_log_queue", py.Py_BuildValue("()"));
    if (!m->queue) {
        report(m, "creating the slave instance");
        py.Py_DecRef(m->slave);
        m->slave = NULL;
        return fmi2Error;
    }
    forward_log(m);
    return fmi2OK;
}

static void free_comp(Comp *m)
{
    size_t i;
    if (m->cls || m->slave || m->strings) {
        int gil = py.PyGILState_Ensure();
        forward_log(m);
        forget_methods(m);
        py.Py_DecRef(m->strings);
        py.Py_DecRef(m->queue);
        py.Py_DecRef(m->slave);
        py.Py_DecRef(m->cls);
        py.PyGILState_Release(gil);
    }
    for (i = 0; i < m->ncategories; i++)
        free(m->categories[i]);
    free(m->categories);
    free(m->name);
    free(m->resources);
    free(m);
}

/* ------------------------------------------------------------------ FMI 2.0 functions */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Comp *m = functions ? calloc(1, sizeof *m) : NULL;
    Runtime *rt = NULL;
    int gil;
    (void)fmuGUID;                      /* not checked, as by pythonfmu */
    if (!m)
        return NULL;
    m->cb = *functions;
    m->name = strdup(instanceName ? instanceName : "");
    m->visible = visible != 0;
    m->logging_on = loggingOn != 0;
    m->last_time = NAN;
    if (!m->name || !instanceName || !fmuResourceLocation || fmuType != fmi2CoSimulation) {
        if (m->name)
            say(m, fmi2Error, "fmi2Instantiate: needs an instance name, a resource location and fmi2CoSimulation");
        goto fail;
    }
    if (!(m->resources = uri_to_path(fmuResourceLocation)) || !(rt = malloc(sizeof *rt)))
        goto fail;
    read_runtime(m->resources, rt);
    if (start_python(m, rt) != 0)
        goto fail;
    gil = py.PyGILState_Ensure();
    {
        PyObject *warning = call(helper, "start", py.Py_BuildValue("(sssi)", m->resources, rt->paths, rt->version,
                                                                   own_python));
        if (!warning)
            report(m, "fmi2Instantiate: setting up sys.path");
        else if (*py.PyBytes_AsString(warning))
            say(m, fmi2Warning, "%s", py.PyBytes_AsString(warning));
        py.Py_DecRef(warning);
        if (warning && !(m->cls = call(helper, "slave_class", py.Py_BuildValue("(s)", m->resources))))
            report(m, "fmi2Instantiate: finding the slave class (resources/slavemodule.txt)");
    }
    if (m->cls)
        new_slave(m);
    py.PyGILState_Release(gil);
    if (!m->slave)
        goto fail;
    free(rt);
    return m;
fail:
    free(rt);
    free_comp(m);
    return NULL;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (c)
        free_comp(c);                   /* Python stays initialised: other FMUs may use it */
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[])
{
    Comp *m = c;
    size_t i;
    if (!m || (nCategories && !categories))
        return fmi2Error;
    for (i = 0; i < m->ncategories; i++)
        free(m->categories[i]);
    free(m->categories);
    m->ncategories = 0;
    m->logging_on = loggingOn != 0;
    if (!(m->categories = nCategories ? calloc(nCategories, sizeof *m->categories) : NULL) && nCategories)
        return fmi2Error;
    for (i = 0; i < nCategories; i++, m->ncategories++)
        if (!(m->categories[i] = strdup(categories[i] ? categories[i] : "")))
            return fmi2Error;
    return fmi2OK;
}

/* slave.<method>() */
static fmi2Status method(fmi2Component c, int which)
{
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    s = finish(m, method_names[which], slave_call(m, which, py.PyTuple_New(0)), NULL);
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    s = finish(m, "setup_experiment", slave_call(m, M_SETUP_EXPERIMENT, py.Py_BuildValue(
        "(dNN)", startTime, py.Py_BuildValue(stopTimeDefined ? "d" : "", stopTime),
        py.Py_BuildValue(toleranceDefined ? "d" : "", tolerance))), NULL);
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return method(c, M_ENTER_INITIALIZATION); }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return method(c, M_EXIT_INITIALIZATION); }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return method(c, M_TERMINATE); }

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Comp *m = c;
    fmi2Status s;
    int gil;
    if (!m)
        return fmi2Error;
    gil = py.PyGILState_Ensure();
    s = new_slave(m);                   /* pythonfmu: a new instance of the slave class */
    m->last_time = NAN;
    m->wants_to_terminate = 0;
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                             fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    double t = currentCommunicationPoint, h = communicationStepSize;
    PyObject *result = NULL;
    int gil, ok;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!m)
        return fmi2Error;
    s = finish(m, "do_step", slave_call(m, M_DO_STEP, tuple(2, py.PyFloat_FromDouble(t), py.PyFloat_FromDouble(h))),
               &result);
    if (s == fmi2OK) {
        ok = py.PyObject_IsTrue(result);
        py.Py_DecRef(result);
        if (ok < 0) {
            s = report(m, "do_step");
        } else if (ok) {
            m->last_time = t + h;
        } else {                        /* as pythonfmu: False is fmi2Discard */
            m->last_time = t;
            m->wants_to_terminate = 1;
            s = say(m, fmi2Discard, "do_step(%g, %g) returned False", t, h);
        }
    }
    py.PyGILState_Release(gil);
    return s;
}

/* ------------------------------------------------------------------ values */
/* Numbers: the value references and values go to set_<kind> and come from get_<kind> as Python lists,
 * converted here. Strings: packed bytes, converted by the helper (set_values, get_strings). */
enum { REAL, INTEGER, BOOLEAN };
static const struct {
    const char *kind;
    int get, set;                       /* M_GET_*, M_SET_* */
    size_t size;                        /* of one value */
} kinds[] = {{"real", M_GET_REAL, M_SET_REAL, sizeof(fmi2Real)},
             {"integer", M_GET_INTEGER, M_SET_INTEGER, sizeof(fmi2Integer)},
             {"boolean", M_GET_BOOLEAN, M_SET_BOOLEAN, sizeof(fmi2Boolean)}};

/* [data[0], ..., data[n - 1]] as set_<kind> takes them: floats, ints, or bools (value != 0). */
static PyObject *number_list(int kind, const void *data, size_t n)
{
    PyObject *list = py.PyList_New((Py_ssize_t)n), *item;
    size_t i;
    for (i = 0; list && i < n; i++) {
        item = kind == REAL      ? py.PyFloat_FromDouble(((const fmi2Real *)data)[i])
             : kind == INTEGER   ? py.PyLong_FromLong(((const fmi2Integer *)data)[i])
                                 : py.PyBool_FromLong(((const fmi2Boolean *)data)[i] != 0);
        if (!item) {
            py.Py_DecRef(list);
            return NULL;
        }
        py.PyList_SetItem(list, (Py_ssize_t)i, item);
    }
    return list;
}

/* What get_<kind> returned into out[n], where it is a list of n values of the types the slaves return
 * (floats; ints or bools): 0. Else -1, out unchanged and no error pending: helper.get_values converts it, or
 * raises as struct.pack does. */
static int convert(int kind, PyObject *values, size_t n, void *out)
{
    PyObject *item, *type;
    size_t i;
    long x;
    if (!exact_type(values, py.PyList_Type) || py.PyList_Size(values) != (Py_ssize_t)n)
        return -1;
    for (i = 0; i < n; i++) {
        item = py.PyList_GetItem(values, (Py_ssize_t)i);
        type = py.PyObject_Type(item);
        py.Py_DecRef(type);             /* item keeps its type alive */
        if (kind == REAL && type == py.PyFloat_Type)
            continue;
        if (kind == REAL || (type != py.PyLong_Type && type != py.PyBool_Type))
            return -1;
        x = py.PyLong_AsLong(item);
        if (x == -1 && py.PyErr_Occurred()) {   /* beyond a long */
            py.PyErr_Clear();
            return -1;
        }
        if (kind == INTEGER && (x < INT32_MIN || x > INT32_MAX))
            return -1;
    }
    for (i = 0; i < n; i++) {           /* all convertible: write them */
        item = py.PyList_GetItem(values, (Py_ssize_t)i);
        if (kind == REAL)
            ((fmi2Real *)out)[i] = py.PyFloat_AsDouble(item);
        else if (kind == INTEGER)
            ((fmi2Integer *)out)[i] = (fmi2Integer)py.PyLong_AsLong(item);
        else
            ((fmi2Boolean *)out)[i] = py.PyLong_AsLong(item) != 0;
    }
    return 0;
}

static fmi2Status set_numbers(fmi2Component c, const char *what, int kind, const fmi2ValueReference vr[],
                              size_t nvr, const void *data)
{
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (nvr && (!vr || !data))
        s = say(m, fmi2Error, "%s: NULL value reference or value array", what);
    else
        s = finish(m, what, slave_call(m, kinds[kind].set, tuple(2, vr_list(vr, nvr), number_list(kind, data, nvr))),
                   NULL);
    py.PyGILState_Release(gil);
    return s;
}

static fmi2Status get_numbers(fmi2Component c, const char *what, int kind, const fmi2ValueReference vr[],
                              size_t nvr, void *value)
{
    PyObject *values = NULL, *packed = NULL;
    size_t size = nvr * kinds[kind].size;
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (nvr && (!vr || !value))
        s = say(m, fmi2Error, "%s: NULL value reference or value array", what);
    else if ((s = finish(m, what, slave_call(m, kinds[kind].get, tuple(1, vr_list(vr, nvr), NULL)), &values))
             == fmi2OK) {
        if (convert(kind, values, nvr, value) != 0 &&
            (s = finish(m, what, call(helper, "get_values", py.Py_BuildValue("(snO)", kinds[kind].kind, (Py_ssize_t)nvr,
                                                                       values)), &packed)) == fmi2OK) {
            if ((size_t)py.PyBytes_Size(packed) == size)
                memcpy(value, py.PyBytes_AsString(packed), size);
            else
                s = say(m, fmi2Error, "%s: wrong size of the packed values", what);
            py.Py_DecRef(packed);
        }
        py.Py_DecRef(values);
    }
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_numbers(c, "fmi2GetReal", REAL, vr, nvr, value);
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_numbers(c, "fmi2GetInteger", INTEGER, vr, nvr, value);
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_numbers(c, "fmi2GetBoolean", BOOLEAN, vr, nvr, value);
}

/* Strings, packed NUL-terminated and concatenated, through the helper. */
static fmi2Status set_values(fmi2Component c, const char *what, const char *kind, const fmi2ValueReference vr[],
                             size_t nvr, const void *data, size_t size)
{
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (nvr && (!vr || !data))
        s = say(m, fmi2Error, "%s: NULL value reference or value array", what);
    else
        s = finish(m, what, call(helper, "set_values", py.Py_BuildValue(
            "(OsNN)", m->slave, kind, bytes(vr, nvr * sizeof *vr), bytes(data, size))), NULL);
    py.PyGILState_Release(gil);
    return s;
}

/* GIL held by the caller. */
static fmi2Status get_strings(Comp *m, const char *what, const fmi2ValueReference vr[], size_t nvr, const void *out,
                              PyObject **packed)
{
    if (nvr && (!vr || !out))
        return say(m, fmi2Error, "%s: NULL value reference or value array", what);
    return finish(m, what, call(helper, "get_strings", py.Py_BuildValue("(ON)", m->slave, bytes(vr, nvr * sizeof *vr))),
                  packed);
}

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    PyObject *packed = NULL;
    int gil;
    size_t i;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if ((s = get_strings(m, "fmi2GetString", vr, nvr, value, &packed)) == fmi2OK) {
        const char *p = py.PyBytes_AsString(packed);
        py.Py_DecRef(m->strings);       /* the previous strings are no longer valid */
        m->strings = packed;
        for (i = 0; i < nvr; p += strlen(p) + 1)
            value[i++] = p;
    }
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return set_numbers(c, "fmi2SetReal", REAL, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[])
{
    return set_numbers(c, "fmi2SetInteger", INTEGER, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[])
{
    return set_numbers(c, "fmi2SetBoolean", BOOLEAN, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    size_t i, size = 0;
    char *joined, *p;
    fmi2Status s;
    for (i = 0; value && i < nvr && value[i]; i++)
        size += strlen(value[i]) + 1;
    if (i < nvr)                        /* NULL array or a NULL string: refused (and logged) there */
        return set_values(c, "fmi2SetString", "string", vr, nvr, NULL, 0);
    if (!(p = joined = malloc(size + 1)))
        return fmi2Error;
    for (i = 0; i < nvr; i++)
        p = stpcpy(p, value[i]) + 1;
    s = set_values(c, "fmi2SetString", "string", vr, nvr, joined, size);
    free(joined);
    return s;
}

/* ------------------------------------------------------------------ FMU state: the object _get_fmu_state returns */
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    PyObject *result = NULL;
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (!state)
        s = say(m, fmi2Error, "fmi2GetFMUstate: NULL state pointer");
    else if ((s = finish(m, "_get_fmu_state", slave_call(m, M_GET_FMU_STATE, py.PyTuple_New(0)), &result))
             == fmi2OK) {
        py.Py_DecRef(*state);           /* a non-NULL *state is a state returned before: replaced */
        *state = result;
    }
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    s = state ? finish(m, "_set_fmu_state", slave_call(m, M_SET_FMU_STATE, py.Py_BuildValue("(O)", state)), NULL)
              : say(m, fmi2Error, "fmi2SetFMUstate: NULL state");
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    int gil;
    if (!c)
        return fmi2Error;
    if (state && *state) {
        gil = py.PyGILState_Ensure();
        py.Py_DecRef(*state);
        py.PyGILState_Release(gil);
        *state = NULL;
    }
    return fmi2OK;
}

/* slave class._fmu_state_to_bytes(state), as pythonfmu; GIL held by the caller. */
static fmi2Status state_bytes(Comp *m, const char *what, fmi2FMUstate state, PyObject **data)
{
    if (!state)
        return say(m, fmi2Error, "%s: NULL state", what);
    if (finish(m, what, call(m->cls, "_fmu_state_to_bytes", py.Py_BuildValue("(O)", state)), data) != fmi2OK)
        return fmi2Error;
    if (py.PyBytes_Size(*data) >= 0)
        return fmi2OK;
    py.Py_DecRef(*data);
    return report(m, what);             /* not bytes */
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    PyObject *data = NULL;
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (!size)
        s = say(m, fmi2Error, "fmi2SerializedFMUstateSize: NULL size pointer");
    else if ((s = state_bytes(m, "fmi2SerializedFMUstateSize", state, &data)) == fmi2OK)
        *size = (size_t)py.PyBytes_Size(data);
    py.Py_DecRef(data);
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[],
                                        size_t size)
{
    PyObject *data = NULL;
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (!serializedState)
        s = say(m, fmi2Error, "fmi2SerializeFMUstate: NULL buffer");
    else if ((s = state_bytes(m, "fmi2SerializeFMUstate", state, &data)) == fmi2OK) {
        if ((size_t)py.PyBytes_Size(data) <= size)
            memcpy(serializedState, py.PyBytes_AsString(data), (size_t)py.PyBytes_Size(data));
        else
            s = say(m, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes, the state needs %zd", size,
                    py.PyBytes_Size(data));
    }
    py.Py_DecRef(data);
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                          fmi2FMUstate *state)
{
    PyObject *result = NULL;
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if (!state || (size && !serializedState))
        s = say(m, fmi2Error, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
    else if ((s = finish(m, "_fmu_state_from_bytes", call(m->cls, "_fmu_state_from_bytes",
                         py.Py_BuildValue("(N)", bytes(serializedState, size))), &result)) == fmi2OK)
        *state = result;
    py.PyGILState_Release(gil);
    return s;
}

/* ------------------------------------------------------------------ status inquiry and unsupported functions */
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Comp *m = c;
    if (!m || !value)
        return fmi2Error;
    if (s != fmi2LastSuccessfulTime)
        return say(m, fmi2Discard, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
    *value = m->last_time;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Comp *m = c;
    if (!m || !value)
        return fmi2Error;
    if (s != fmi2Terminated)
        return say(m, fmi2Discard, "fmi2GetBooleanStatus: only fmi2Terminated is available");
    *value = m->wants_to_terminate;
    return fmi2OK;
}

static fmi2Status unsupported(fmi2Component c, fmi2Status status, const char *function)
{
    return c ? say(c, status, "FMI function not supported: %s", function) : fmi2Error;
}

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s, (void)value;
    return unsupported(c, fmi2Error, "fmi2GetStatus");
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    return unsupported(c, fmi2Discard, "fmi2GetIntegerStatus");
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    return unsupported(c, fmi2Discard, "fmi2GetStringStatus");
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, fmi2Error, "fmi2CancelStep"); }

/* The slave's get_directional_derivative(unknowns, knowns, seeds): a list of nUnknown floats. */
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                               size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                               size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    static const char what[] = "fmi2GetDirectionalDerivative";
    PyObject *unknowns, *knowns, *seeds, *args = NULL, *values = NULL;
    int gil;
    Comp *m = enter(c, &gil);
    fmi2Status s;
    if (!m)
        return fmi2Error;
    if ((nUnknown && (!vUnknown_ref || !dvUnknown)) || (nKnown && (!vKnown_ref || !dvKnown))) {
        s = say(m, fmi2Error, "%s: NULL value reference or value array", what);
    } else {
        unknowns = vr_list(vUnknown_ref, nUnknown);
        knowns = vr_list(vKnown_ref, nKnown);
        seeds = number_list(REAL, dvKnown, nKnown);
        if (unknowns && knowns && seeds && (args = py.PyTuple_New(3))) {
            py.PyTuple_SetItem(args, 0, unknowns);          /* steals the references */
            py.PyTuple_SetItem(args, 1, knowns);
            py.PyTuple_SetItem(args, 2, seeds);
        } else {
            py.Py_DecRef(unknowns);
            py.Py_DecRef(knowns);
            py.Py_DecRef(seeds);
        }
        s = finish(m, what, slave_call(m, M_GET_DIRECTIONAL_DERIVATIVE, args), &values);
        if (s == fmi2OK && convert(REAL, values, nUnknown, dvUnknown) != 0)
            s = say(m, fmi2Error, "%s: the slave did not return %zu floats", what, nUnknown);
        py.Py_DecRef(values);
    }
    py.PyGILState_Release(gil);
    return s;
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, fmi2Error, "fmi2SetRealInputDerivatives");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, fmi2Error, "fmi2GetRealOutputDerivatives");
}
