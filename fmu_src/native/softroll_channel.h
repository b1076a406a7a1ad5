/*
 * softroll_channel.h - the wire between a standalone softroll FMU's binary (softroll_proxy.c, in the host) and
 * its model process (softroll_server.c): the ops, the byte buffers requests and replies are built in, and the
 * channel that carries them. Each includes it once; its functions are static.
 *
 * The channel is a shared memory page set (a memfd both processes map) plus a Unix socket pair:
 *  - One message is in flight at a time (a request, then its reply). The sender writes it into the shared
 *    area and counts it in posted[side]; the receiver, which spins for a while on that count (yielding the
 *    CPU every few microseconds, so that on a busy machine a spinning side never holds up the one it waits
 *    for), takes it there. A round trip so costs about a microsecond where a socket's costs about ten, which is most of
 *    what the standalone FMU adds to a small model's step (benchmarks/bench_standalone.py).
 *  - A receiver that has spun long enough says so in sleeping[side] and blocks on the socket; the sender that
 *    finds it asleep sends it one byte. Whichever of the two clears the flag (an atomic exchange) decides
 *    whether that byte comes, so no wake-up is lost and no stray byte is left.
 *  - A message larger than the shared area (1 MiB; SOFTROLL_CHANNEL_BYTES in the host's environment sets
 *    another size, from 64 bytes to 2 GiB) goes through the socket after its count.
 *  - The peer's death ends a blocking receive (end of file): the proxy reports it, the model process exits.
 *
 * Messages (native byte order, both ends on one machine): a request is u32 op, then its arguments; a reply is
 * i32 status, u32 n_logs, n_logs x (i32 status, str category, str message), then the call's results. A str is
 * u32 length and its UTF-8 bytes.
 */
#ifndef SOFTROLL_CHANNEL_H
#define SOFTROLL_CHANNEL_H

#include <errno.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

/* The ops a request names. */
enum op {
    OP_INSTANTIATE, OP_FREE, OP_SET_DEBUG_LOGGING, OP_SETUP_EXPERIMENT, OP_ENTER_INITIALIZATION,
    OP_EXIT_INITIALIZATION, OP_TERMINATE, OP_RESET, OP_GET_REAL, OP_GET_INTEGER, OP_GET_BOOLEAN, OP_GET_STRING,
    OP_SET_REAL, OP_SET_INTEGER, OP_SET_BOOLEAN, OP_SET_STRING, OP_DO_STEP, OP_CANCEL_STEP, OP_GET_STATUS,
    OP_GET_REAL_STATUS, OP_GET_INTEGER_STATUS, OP_GET_BOOLEAN_STATUS, OP_GET_STRING_STATUS, OP_GET_FMU_STATE,
    OP_SET_FMU_STATE, OP_FREE_FMU_STATE, OP_SERIALIZED_SIZE, OP_SERIALIZE, OP_DESERIALIZE,
    OP_GET_DIRECTIONAL_DERIVATIVE, OP_SET_REAL_INPUT_DERIVATIVES, OP_GET_REAL_OUTPUT_DERIVATIVES, N_OPS
};

/* ------------------------------------------------------------------ byte buffers */
typedef struct {
    char *data;
    size_t size, cap, at;               /* at: read position */
    int failed;                         /* a put ran out of memory: the message is incomplete */
} Buf;

static int put(Buf *b, const void *p, size_t n)
{
    if (b->size + n > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        char *data;
        while (cap < b->size + n)
            cap *= 2;
        if (!(data = realloc(b->data, cap))) {
            b->failed = 1;
            return -1;
        }
        b->data = data, b->cap = cap;
    }
    if (n)
        memcpy(b->data + b->size, p, n);
    b->size += n;
    return 0;
}
static int put_u32(Buf *b, uint32_t v) { return put(b, &v, sizeof v); }
static int put_i32(Buf *b, int32_t v) { return put(b, &v, sizeof v); }
static int put_u64(Buf *b, uint64_t v) { return put(b, &v, sizeof v); }
static int put_f64(Buf *b, double v) { return put(b, &v, sizeof v); }
static int put_text(Buf *b, const char *s, size_t n)
{
    return put_u32(b, (uint32_t)n) || put(b, s, n);
}
static int put_str(Buf *b, const char *s) { return put_text(b, s ? s : "", s ? strlen(s) : 0); }

static int take(Buf *b, void *p, size_t n)
{
    if (n > b->size - b->at)
        return -1;
    if (n)
        memcpy(p, b->data + b->at, n);
    b->at += n;
    return 0;
}
static const char *take_text(Buf *b, uint32_t *n)    /* points into the buffer; not terminated */
{
    const char *s;
    if (take(b, n, sizeof *n) || *n > b->size - b->at)
        return NULL;
    s = b->data + b->at;
    b->at += *n;
    return s;
}
/* ------------------------------------------------------------------ the channel */
#define CHANNEL_BYTES ((size_t)1 << 20)     /* the shared area's default size */
enum { PROXY_SIDE, MODEL_SIDE };

typedef struct {
    _Atomic uint32_t posted[2];             /* messages each side has posted */
    _Atomic uint32_t sleeping[2];           /* the side blocks on the socket, waiting for a byte */
    uint64_t capacity;                      /* of data; set by the proxy before the model process starts */
    uint64_t length;                        /* of the message in flight */
    _Alignas(64) char data[];               /* capacity bytes; a larger message goes through the socket */
} Channel;

/* Send (sending) or receive all n bytes at p; 0, or -1 where the peer is gone. */
static int transfer_all(int fd, char *p, size_t n, int sending)
{
    while (n) {
        ssize_t k = sending ? send(fd, p, n, MSG_NOSIGNAL) : recv(fd, p, n, 0);
        if (k < 0 && errno == EINTR)
            continue;
        if (k <= 0)
            return -1;
        p += k, n -= (size_t)k;
    }
    return 0;
}
static int send_all(int fd, const char *p, size_t n) { return transfer_all(fd, (char *)p, n, 1); }
static int recv_all(int fd, char *p, size_t n) { return transfer_all(fd, p, n, 0); }

static double seconds_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Post message bytes [data, data + n) from side; 0, or -1 where the peer is gone. */
static int channel_send(Channel *ch, int sock, int side, const char *data, size_t n)
{
    char wake = 0;
    ch->length = n;
    if (n <= ch->capacity)
        memcpy(ch->data, data, n);
    atomic_fetch_add(&ch->posted[side], 1);
    if (atomic_exchange(&ch->sleeping[!side], 0) && send_all(sock, &wake, 1))
        return -1;
    return n > ch->capacity ? send_all(sock, data, n) : 0;
}

/* Wait for the peer's next message (after *seen of them) and copy it into b (b->at = 0): spinning for spin_s
 * seconds, then blocking on the socket. 0, or -1 where the peer is gone or memory ran out. */
static int channel_receive(Channel *ch, int sock, int side, uint32_t *seen, Buf *b, double spin_s)
{
    const int peer = !side;
    char wake;
    if (atomic_load_explicit(&ch->posted[peer], memory_order_acquire) == *seen) {
        double until = seconds_now() + spin_s;
        unsigned spins = 0;
        while (atomic_load_explicit(&ch->posted[peer], memory_order_acquire) == *seen) {
            if (++spins % 64 == 0) {            /* every few microseconds: the time, and the CPU to any other */
                if (seconds_now() >= until)     /* thread that wants it (a spin must not starve the peer) */
                    break;
                sched_yield();
            }
            __builtin_ia32_pause();
        }
        if (atomic_load(&ch->posted[peer]) == *seen) {
            atomic_store(&ch->sleeping[side], 1);
            if (atomic_load(&ch->posted[peer]) == *seen || !atomic_exchange(&ch->sleeping[side], 0)) {
                if (recv_all(sock, &wake, 1))           /* the peer's byte, or the end of the peer */
                    return -1;
            }
        }
    }
    (*seen)++;
    b->size = b->at = 0;
    b->failed = 0;
    if (ch->length > ch->capacity) {
        if (b->cap < ch->length) {
            char *data = realloc(b->data, ch->length);
            if (!data)
                return -1;
            b->data = data, b->cap = ch->length;
        }
        b->size = ch->length;
        return recv_all(sock, b->data, b->size);
    }
    return put(b, ch->data, ch->length);
}

#endif
