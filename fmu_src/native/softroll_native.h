/*
 * softroll_native.h - what softroll's two FMU binaries share: the ordinary FMU's native loader
 * (softroll_fmi2.c) and the standalone FMU's proxy (softroll_proxy.c): the FMI 2.0 types, the URI of the
 * resources as a path, the logger's escaping. Each includes it once; its functions are static, so each binary
 * keeps its own copy and exports nothing more.
 */
#ifndef SOFTROLL_NATIVE_H
#define SOFTROLL_NATIVE_H

#include <stddef.h>
#include <stdlib.h>
#include <string.h>

/* FMI 2.0 types (fmi2TypesPlatform.h, fmi2FunctionTypes.h) */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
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

static inline int hex(char ch)
{
    return ch >= '0' && ch <= '9' ? ch - '0' : (ch | 32) >= 'a' && (ch | 32) <= 'f' ? (ch | 32) - 'a' + 10 : -1;
}

/* file:///a%20b, file:/a%20b, file://localhost/a%20b -> /a b; anything else is taken as a path. */
static inline char *uri_to_path(const char *uri)
{
    const char *p = uri;
    char *path = malloc(strlen(uri) + 1), *o = path;
    int is_uri = strncmp(p, "file:", 5) == 0;
    if (!path)
        return NULL;
    if (is_uri) {
        p += 5;
        if (strncmp(p, "//", 2) == 0)
            p += strncmp(p + 2, "localhost/", 10) == 0 ? 11 : 2;
    }
    for (; *p; p++) {
        if (is_uri && p[0] == '%' && hex(p[1]) >= 0 && hex(p[2]) >= 0) {
            *o++ = (char)(hex(p[1]) * 16 + hex(p[2]));
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    *o = '\0';
    while (o > path + 1 && o[-1] == '/')
        *--o = '\0';
    return path;
}

/* A message as a printf format with no arguments, as the FMI logger takes it: each '%' doubled; malloc'd,
 * NULL when out of memory. */
static inline char *printf_escaped(const char *message)
{
    size_t i, k = 0, n = 0;
    char *text;
    for (i = 0; message[i]; i++)
        n += message[i] == '%' ? 2 : 1;
    if (!(text = malloc(n + 1)))
        return NULL;
    for (i = 0; message[i]; i++)
        if ((text[k++] = message[i]) == '%')
            text[k++] = '%';
    text[k] = '\0';
    return text;
}

#endif
