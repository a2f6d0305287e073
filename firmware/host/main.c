/*
 * main.c - vibrotex-device: the firmware core on a POSIX host, over TCP or a pty.
 *
 *   vibrotex-device [--listen HOST:PORT | --pty] [--trajectory CSV] [--record FILE] ...
 *
 * The first line on stdout is the URL to pass to vibrotex --device (socket://HOST:PORT, or
 * the pty's path with --pty), as `vibrotex emulator` prints it. The options are those of
 * `vibrotex emulator` that are not compile-time capabilities (slots, table size, refresh
 * rate and deadline are fixed in firmware; see vt_config.h and `vibrotex-device --caps`).
 *
 * The hardware this layer stands in for:
 *  - the refresh interrupt: refreshes are rendered in batches at every tick (0.5 ms while
 *    active) up to the current time, as the emulator does. The modelled DAC plays refresh
 *    k a fixed deadline after its position sample (an output FIFO), so the latency is
 *    max(deadline, now - t_k) and a refresh computed later is a missed deadline;
 *  - the position sensor: a scripted trajectory or stroke hand (hand.c) rounded to 1 nm;
 *  - the amplifier: the output log (record.c);
 *  - the link: a TCP connection (one host at a time; a second one is closed at once) or a pty,
 *    with the emulator's fault injection (per-frame drops and bit flips both ways, a
 *    stall, a disconnect).
 */
#define _XOPEN_SOURCE 700
#define _DEFAULT_SOURCE

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <arpa/inet.h>
#include <sys/select.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "hand.h"
#include "record.h"
#include "vt_device.h"

#define PROG "vibrotex-device"
#define MAX_BATCH 30000u /* refreshes rendered per tick at most; a longer stall is counted */
#define OUT_MAX (1u << 20)

typedef struct {
    const char *listen, *trajectory, *record;
    int pty, caps;
    double speed, speed_sd, stroke_mm, drop_rate, corrupt_rate, stall_ms, stall_after;
    double disconnect_after, tick_ms, idle_tick_ms;
    unsigned long long seed;
} options;

static volatile sig_atomic_t stop_flag;
static vt_device dev;
static vt_hand hand;
static vt_record rec;
static uint64_t t0_ns, fault_rng;
static options opt;
static uint8_t outbuf[OUT_MAX];
static size_t out_len;
static int connected;
static unsigned long long dropped_rx, dropped_tx, corrupted_rx, corrupted_tx;

/* ------------------------------------------------------------------------ helpers */

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, PROG ": error: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    exit(2);
}

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static uint64_t now_ns(void) { return mono_ns() - t0_ns; }

static void on_signal(int sig)
{
    (void)sig;
    stop_flag = 1;
}

static double number_arg(const char *name, const char *v)
{
    char *end;
    errno = 0;
    double x = strtod(v, &end);
    if (end == v || *end || errno || !isfinite(x))
        die("%s must be a number, got '%s'", name, v);
    return x;
}

/* s as a JSON string (quotes included) into out; control characters become \u00XX. */
static void json_string(char *out, size_t cap, const char *s)
{
    size_t w = 0;
    if (cap < 3)
        return;
    out[w++] = '"';
    for (; *s && w + 7 < cap; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') {
            out[w++] = '\\';
            out[w++] = (char)c;
        } else if (c < 0x20) {
            w += (size_t)snprintf(out + w, cap - w, "\\u%04x", c);
        } else {
            out[w++] = (char)c;
        }
    }
    out[w++] = '"';
    out[w] = '\0';
}

static void check(const char *name, double v, int ok)
{
    if (!ok)
        die("%s = %g is out of range", name, v);
}

/* ------------------------------------------------------------------------ fault injection */

/* Per frame, as the emulator: drop with drop_rate, else flip one bit (never of the
 * delimiter; a byte that becomes 0 becomes 0x55) with corrupt_rate. Returns 0 if dropped. */
static int inject(uint8_t *frame, size_t n, int rx)
{
    if (opt.drop_rate > 0 && vt_uniform(&fault_rng) < opt.drop_rate) {
        ++*(rx ? &dropped_rx : &dropped_tx);
        return 0;
    }
    if (opt.corrupt_rate > 0 && vt_uniform(&fault_rng) < opt.corrupt_rate && n > 1) {
        size_t i = (size_t)(vt_splitmix64(&fault_rng) % (n - 1));
        frame[i] ^= (uint8_t)(1u << (vt_splitmix64(&fault_rng) % 8));
        if (frame[i] == 0)
            frame[i] = 0x55;
        ++*(rx ? &corrupted_rx : &corrupted_tx);
    }
    return 1;
}

/* ------------------------------------------------------------------------ the port */

static void port_write(void *ctx, const uint8_t *frame, size_t len)
{
    (void)ctx;
    vt_record_bytes(&rec, "tx", dev.k, frame, len);
    if (!connected || out_len + len > OUT_MAX)
        return; /* nobody listens, or a full buffer: lost, as on a wire */
    memcpy(outbuf + out_len, frame, len);
    if (inject(outbuf + out_len, len, 0))
        out_len += len;
}

static uint64_t port_uptime(void *ctx)
{
    (void)ctx;
    return now_ns() / 1000u;
}

static double f64(uint64_t bits)
{
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

static void port_table(void *ctx, unsigned slot, const int16_t *data, const vt_table_info *t)
{
    (void)ctx;
    vt_record_table(&rec, slot, data, t->n, f64(t->dx_um_bits), f64(t->um_per_count_bits),
                    t->crc32);
}

static void port_fault(void *ctx, unsigned fault, int64_t half_ticks)
{
    (void)ctx;
    static const char *names[] = {"none", "heartbeat", "travel", "internal", "link_lost"};
    vt_record_fault(&rec, fault < 5 ? names[fault] : "unknown",
                    (double)half_ticks / (2.0 * VT_REFRESH_HZ));
}

static const vt_port port = {
    .ctx = NULL,
    .write = port_write,
    .lock = NULL,
    .unlock = NULL,
    .uptime_us = port_uptime,
    .on_table = port_table,
    .on_fault = port_fault,
};

/* ------------------------------------------------------------------------ the refresh clock */

static int32_t position_nm(uint64_t k)
{
    double x = vt_hand_position_um(&hand, (double)k * (1.0 / VT_REFRESH_HZ));
    double nm = rint(x * 1000.0);
    if (nm > 2147483647.0)
        return INT32_MAX;
    if (nm < -2147483648.0)
        return INT32_MIN;
    return (int32_t)nm;
}

/* Render every refresh due at the current time (the refresh interrupt, batched). */
static void render_due(void)
{
    uint64_t now = now_ns();
    uint64_t k_end = now / 1000000000u * VT_REFRESH_HZ +
                     (now % 1000000000u) * VT_REFRESH_HZ / 1000000000u; /* floor(t fs) */
    if (k_end < dev.k)
        return;
    uint64_t due = k_end - dev.k + 1;
    if (due > MAX_BATCH) {
        vt_refresh_skip(&dev, due - MAX_BATCH);
        due = MAX_BATCH;
    }
    const uint64_t deadline_ns = (uint64_t)VT_DEADLINE_US * 1000u;
    for (uint64_t i = 0; i < due; i++) {
        uint64_t k = dev.k;
        int32_t pos = position_nm(k);
        int16_t out;
        int rendering = vt_refresh(&dev, pos, &out);
        uint64_t tk_ns = k / VT_REFRESH_HZ * 1000000000u +
                         k % VT_REFRESH_HZ * 1000000000u / VT_REFRESH_HZ;
        uint64_t lat = now > tk_ns + deadline_ns ? now - tk_ns : deadline_ns;
        vt_refresh_done(&dev, lat > UINT32_MAX ? UINT32_MAX : (uint32_t)lat);
        if (rendering)
            vt_record_render(&rec, k, pos, out, now);
        if (i % 64 == 63)
            vt_poll(&dev); /* drain telemetry as a main loop would */
    }
    vt_poll(&dev);
}

/* Hand bytes from the host to the core, frame by frame through the fault injection. */
static void receive(uint8_t *data, size_t n)
{
    render_due();
    size_t start = 0;
    while (start < n) {
        uint8_t *z = memchr(data + start, 0, n - start);
        size_t end = z ? (size_t)(z - data) + 1 : n;
        size_t len = end - start;
        int whole = z != NULL && len > 1;
        if (!whole || inject(data + start, len, 1)) {
            vt_record_bytes(&rec, "rx", dev.k, data + start, len);
            vt_rx(&dev, data + start, len);
        }
        start = end;
    }
}

static void link_lost(void)
{
    render_due();
    vt_record_link_lost(&rec, dev.k);
    vt_link_lost(&dev);
}

/* ------------------------------------------------------------------------ connection timers */

typedef struct {
    int have_rx, stalled;
    uint64_t first_rx;
} timers;

static int stall_due(timers *t, uint64_t now)
{
    if (opt.stall_ms <= 0 || t->stalled || !t->have_rx)
        return 0;
    if ((double)(now - t->first_rx) >= opt.stall_after * 1e9) {
        t->stalled = 1;
        return 1;
    }
    return 0;
}

static int disconnect_due(const timers *t, uint64_t now)
{
    return opt.disconnect_after > 0 && t->have_rx &&
           (double)(now - t->first_rx) >= opt.disconnect_after * 1e9;
}

static void sleep_ms(double ms)
{
    struct timespec ts = {(time_t)(ms / 1000.0), (long)(fmod(ms, 1000.0) * 1e6)};
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR && !stop_flag) {
    }
}

/* Wait until fd (or fd2) is readable or a tick (0.5 ms while active) has passed. */
static void wait_readable(int fd, int fd2, int *ready, int *ready2)
{
    double ms = vt_active(&dev) ? opt.tick_ms : opt.idle_tick_ms;
    struct timeval tv = {(time_t)(ms / 1000.0), (suseconds_t)(fmod(ms, 1000.0) * 1000.0)};
    fd_set rs;
    FD_ZERO(&rs);
    FD_SET(fd, &rs);
    if (fd2 >= 0)
        FD_SET(fd2, &rs);
    int top = fd2 > fd ? fd2 : fd;
    *ready = *ready2 = 0;
    if (select(top + 1, &rs, NULL, NULL, &tv) > 0) {
        *ready = FD_ISSET(fd, &rs) != 0;
        *ready2 = fd2 >= 0 && FD_ISSET(fd2, &rs);
    }
}

/* ------------------------------------------------------------------------ TCP */

static int write_all(int fd, const uint8_t *p, size_t n)
{
    while (n) {
        ssize_t k = send(fd, p, n, 0); /* SIGPIPE is ignored */
        if (k < 0) {
            if (errno == EINTR)
                continue;
            return -1;
        }
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

static void serve_tcp(const char *host, const char *port_s)
{
    struct addrinfo hints = {0}, *ai;
    hints.ai_family = AF_INET;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE;
    int gai = getaddrinfo(host, port_s, &hints, &ai);
    if (gai != 0)
        die("cannot listen on %s:%s: %s", host, port_s, gai_strerror(gai));
    int srv = socket(AF_INET, SOCK_STREAM, 0);
    int one = 1;
    setsockopt(srv, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (srv < 0 || bind(srv, ai->ai_addr, ai->ai_addrlen) != 0 || listen(srv, 2) != 0)
        die("cannot listen on %s:%s: %s", host, port_s, strerror(errno));
    freeaddrinfo(ai);
    struct sockaddr_in sa;
    socklen_t sl = sizeof sa;
    getsockname(srv, (struct sockaddr *)&sa, &sl);
    char ip[INET_ADDRSTRLEN];
    inet_ntop(AF_INET, &sa.sin_addr, ip, sizeof ip);
    printf("socket://%s:%u\n", ip, (unsigned)ntohs(sa.sin_port));
    fflush(stdout);
    fprintf(stderr, PROG ": serving on socket://%s:%u (Ctrl-C stops)\n", ip,
            (unsigned)ntohs(sa.sin_port));
    int client = -1;
    unsigned long refused = 0;
    timers tm = {0};
    static uint8_t buf[65536];
    while (!stop_flag) {
        int srv_ready, client_ready;
        wait_readable(srv, client, &srv_ready, &client_ready);
        uint64_t now = now_ns();
        if (srv_ready) {
            int c = accept(srv, NULL, NULL);
            if (c >= 0 && client >= 0) {
                /* one host at a time: a second connection is closed at once (refused), and
                   the host being served keeps the device (the emulator does the same) */
                close(c);
                refused++;
            } else if (c >= 0) {
                setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
                struct timeval tv = {1, 0}; /* a host that does not read: give up after 1 s */
                setsockopt(c, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
                client = c;
                connected = 1;
                memset(&tm, 0, sizeof tm);
                out_len = 0;
            }
        }
        if (client >= 0 && client_ready) {
            ssize_t n = recv(client, buf, sizeof buf, 0);
            if (n <= 0 && !(n < 0 && errno == EINTR)) {
                close(client);
                client = -1;
                connected = 0;
                link_lost();
            } else if (n > 0) {
                if (!tm.have_rx) {
                    tm.have_rx = 1;
                    tm.first_rx = now;
                }
                receive(buf, (size_t)n);
            }
        }
        render_due();
        if (client >= 0) {
            if (stall_due(&tm, now)) {
                sleep_ms(opt.stall_ms);
                continue;
            }
            if (disconnect_due(&tm, now)) {
                close(client);
                client = -1;
                connected = 0;
                link_lost();
                continue;
            }
            if (out_len) {
                size_t n = out_len;
                out_len = 0;
                if (write_all(client, outbuf, n) != 0) {
                    close(client);
                    client = -1;
                    connected = 0;
                    link_lost();
                }
            }
        } else {
            out_len = 0;
        }
    }
    if (client >= 0)
        close(client);
    close(srv);
    if (refused)
        fprintf(stderr, PROG ": refused %lu connection(s) while a host was served\n", refused);
}

/* ------------------------------------------------------------------------ pty */

static void serve_pty(void)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0)
        die("cannot open a pseudo-terminal: %s", strerror(errno));
    const char *name = ptsname(master);
    if (!name)
        die("cannot open a pseudo-terminal: %s", strerror(errno));
    char path[256];
    snprintf(path, sizeof path, "%s", name);
    /* keep the slave open, so hosts may open and close it repeatedly; raw mode */
    int slave = open(path, O_RDWR | O_NOCTTY);
    if (slave < 0)
        die("cannot open %s: %s", path, strerror(errno));
    struct termios t;
    if (tcgetattr(slave, &t) == 0) {
        cfmakeraw(&t);
        tcsetattr(slave, TCSANOW, &t);
    }
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    printf("%s\n", path);
    fflush(stdout);
    fprintf(stderr, PROG ": serving on %s (Ctrl-C stops)\n", path);
    connected = 1; /* output to a pty nobody reads is dropped by the write below */
    timers tm = {0};
    static uint8_t buf[65536];
    while (!stop_flag) {
        int ready, unused;
        wait_readable(master, -1, &ready, &unused);
        uint64_t now = now_ns();
        if (ready) {
            ssize_t n = read(master, buf, sizeof buf);
            if (n > 0) {
                if (!tm.have_rx) {
                    tm.have_rx = 1;
                    tm.first_rx = now;
                }
                receive(buf, (size_t)n);
            } else if (n < 0 && errno != EAGAIN && errno != EINTR && errno != EIO) {
                break;
            }
        }
        render_due();
        if (stall_due(&tm, now)) {
            sleep_ms(opt.stall_ms);
            continue;
        }
        if (disconnect_due(&tm, now)) {
            link_lost();
            break; /* the pty closes for good: the host sees EIO */
        }
        size_t off = 0;
        while (off < out_len) {
            ssize_t k = write(master, outbuf + off, out_len - off);
            if (k <= 0)
                break; /* nobody reads: the bytes are lost, as on a wire */
            off += (size_t)k;
        }
        out_len = 0;
    }
    close(master);
    close(slave);
}

/* ------------------------------------------------------------------------ command line */

static void usage(FILE *f)
{
    fprintf(f,
            "usage: " PROG " [--listen HOST:PORT | --pty] [--trajectory CSV] [--record FILE]\n"
            "       [--speed MM_S] [--speed-sd SD] [--stroke-mm MM] [--seed N]\n"
            "       [--drop-rate P] [--corrupt-rate P] [--stall-ms MS] [--stall-after S]\n"
            "       [--disconnect-after S] [--tick-ms MS] | --caps\n"
            "The vibrotex display firmware on this computer: prints its URL (socket://HOST:PORT\n"
            "or the pty path) on the first line of stdout, then serves the wire protocol.\n"
            "--caps prints the compiled-in capabilities and sizes as JSON.\n");
}

/* features and signal_rate_hz as the driver reports a device's Caps: the extension names
 * (wire-protocol section 8), and the signal rate only with the time-signal mode. */
static void print_caps(void)
{
    char rate[16] = "null";
    if (VT_FEATURES & VT_FEATURE_TIME_SIGNAL)
        snprintf(rate, sizeof rate, "%d", VT_SIGNAL_RATE_HZ);
    printf("{\"name\": \"%s\", \"protocol\": %u, \"refresh_hz\": %d, \"dac_bits\": %d, "
           "\"travel_um\": %d, \"max_table\": %ld, \"max_chunk\": %d, \"slots\": %d, "
           "\"deadline_us\": %d, \"features\": [%s], \"signal_rate_hz\": %s, "
           "\"telemetry_ring\": %d, \"sizeof_device\": %zu, \"table_bytes\": %zu}\n",
           VT_NAME, VT_PROTOCOL_VERSION, VT_REFRESH_HZ, VT_DAC_BITS, VT_TRAVEL_UM,
           (long)VT_MAX_TABLE, VT_MAX_CHUNK, VT_SLOTS, VT_DEADLINE_US,
           (VT_FEATURES & VT_FEATURE_TIME_SIGNAL) ? "\"time_signal\"" : "", rate,
           VT_TELEMETRY_RING, sizeof(vt_device), sizeof dev.buf);
}

static void parse(int argc, char **argv)
{
    opt.listen = "127.0.0.1:0";
    opt.speed = 50.0;
    opt.speed_sd = 0.2;
    opt.stroke_mm = 40.0;
    opt.stall_after = 1.0;
    opt.tick_ms = 0.5;
    opt.idle_tick_ms = 20.0;
    int listen_given = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = NULL;
        char name[64];
        const char *eq = strchr(a, '=');
        if (strncmp(a, "--", 2) == 0 && eq && (size_t)(eq - a) < sizeof name) {
            memcpy(name, a, (size_t)(eq - a));
            name[eq - a] = '\0';
            v = eq + 1;
            a = name;
        }
#define VALUE() (v ? v : (i + 1 < argc ? argv[++i] : (die("%s needs a value", a), "")))
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(a, "--caps")) {
            opt.caps = 1;
        } else if (!strcmp(a, "--pty")) {
            opt.pty = 1;
        } else if (!strcmp(a, "--listen")) {
            opt.listen = VALUE();
            listen_given = 1;
        } else if (!strcmp(a, "--trajectory")) {
            opt.trajectory = VALUE();
        } else if (!strcmp(a, "--record")) {
            opt.record = VALUE();
        } else if (!strcmp(a, "--speed")) {
            opt.speed = number_arg(a, VALUE());
        } else if (!strcmp(a, "--speed-sd")) {
            opt.speed_sd = number_arg(a, VALUE());
        } else if (!strcmp(a, "--stroke-mm")) {
            opt.stroke_mm = number_arg(a, VALUE());
        } else if (!strcmp(a, "--drop-rate")) {
            opt.drop_rate = number_arg(a, VALUE());
        } else if (!strcmp(a, "--corrupt-rate")) {
            opt.corrupt_rate = number_arg(a, VALUE());
        } else if (!strcmp(a, "--stall-ms")) {
            opt.stall_ms = number_arg(a, VALUE());
        } else if (!strcmp(a, "--stall-after")) {
            opt.stall_after = number_arg(a, VALUE());
        } else if (!strcmp(a, "--disconnect-after")) {
            opt.disconnect_after = number_arg(a, VALUE());
            if (!(opt.disconnect_after > 0))
                die("--disconnect-after must be positive");
        } else if (!strcmp(a, "--tick-ms")) {
            opt.tick_ms = number_arg(a, VALUE());
        } else if (!strcmp(a, "--seed")) {
            const char *s = VALUE();
            char *end;
            errno = 0;
            long long x = strtoll(s, &end, 10);
            if (end == s || *end || errno)
                die("--seed must be an integer, got '%s'", s);
            opt.seed = (unsigned long long)x;
        } else {
            die("unknown option '%s' (see --help; slots, table size, refresh rate and deadline "
                "are compile-time settings in firmware/core/vt_config.h)",
                argv[i]);
        }
#undef VALUE
    }
    if (opt.pty && listen_given)
        die("--pty and --listen exclude each other");
    check("drop_rate", opt.drop_rate, opt.drop_rate >= 0 && opt.drop_rate < 1);
    check("corrupt_rate", opt.corrupt_rate, opt.corrupt_rate >= 0 && opt.corrupt_rate < 1);
    check("stall_ms", opt.stall_ms, opt.stall_ms >= 0 && opt.stall_ms <= 3600000);
    check("stall_after", opt.stall_after, opt.stall_after >= 0);
    check("speed_mm_s", opt.speed, opt.speed > 0 && opt.speed <= 10000);
    check("speed_sd", opt.speed_sd, opt.speed_sd >= 0 && opt.speed_sd <= 2);
    check("stroke_mm", opt.stroke_mm, opt.stroke_mm > 0 && opt.stroke_mm * 1000 <= VT_TRAVEL_UM);
    check("tick_ms", opt.tick_ms, opt.tick_ms >= 0.05 && opt.tick_ms <= 1000);
}

static void split_listen(const char *text, char *host, size_t hl, char *port_s, size_t pl)
{
    const char *colon = strrchr(text, ':');
    if (!colon || colon == text)
        die("--listen must be HOST:PORT, got '%s'", text);
    const char *p = colon + 1;
    char *end;
    errno = 0;
    long port_n = strtol(p, &end, 10);
    if (end == p || *end || errno)
        die("--listen port must be a number, got '%s'", p);
    if (port_n < 0 || port_n > 65535)
        die("--listen port must be in 0..65535, got %ld", port_n);
    if ((size_t)(colon - text) >= hl)
        die("--listen host is too long");
    memcpy(host, text, (size_t)(colon - text));
    host[colon - text] = '\0';
    snprintf(port_s, pl, "%ld", port_n);
}

int main(int argc, char **argv)
{
    parse(argc, argv);
    if (opt.caps) {
        print_caps();
        return 0;
    }
    char host[256] = "", port_s[16] = "";
    if (!opt.pty)
        split_listen(opt.listen, host, sizeof host, port_s, sizeof port_s);
    char err[512];
    if (opt.trajectory) {
        if (!vt_hand_load(&hand, opt.trajectory, err, sizeof err))
            die("%s", err);
    } else {
        vt_hand_strokes(&hand, opt.speed, opt.speed_sd, opt.stroke_mm, VT_TRAVEL_UM, opt.seed);
    }
    fault_rng = opt.seed ^ UINT64_C(0x6661756C74); /* "fault" */
    if (opt.record) {
        char traj[1200] = "null", config[2048];
        if (opt.trajectory)
            json_string(traj, sizeof traj, opt.trajectory);
        snprintf(config, sizeof config,
                 "{\"device\": \"%s\", \"refresh_hz\": %d, \"max_table\": %ld, \"slots\": %d, "
                 "\"deadline_us\": %d, \"drop_rate\": %.17g, \"corrupt_rate\": %.17g, "
                 "\"stall_ms\": %.17g, \"seed\": %llu, \"trajectory\": %s}",
                 VT_NAME, VT_REFRESH_HZ, (long)VT_MAX_TABLE, VT_SLOTS, VT_DEADLINE_US,
                 opt.drop_rate, opt.corrupt_rate, opt.stall_ms, opt.seed, traj);
        if (!vt_record_open(&rec, opt.record, config))
            die("%s: cannot write the record: %s", opt.record, strerror(errno));
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    vt_init(&dev, &port);
    t0_ns = mono_ns();
    if (opt.pty)
        serve_pty();
    else
        serve_tcp(host, port_s);
    vt_record_close(&rec);
    vt_hand_free(&hand);
    return 0;
}
