/*
 * vt_device.c - requests, tables, rendering, heartbeat and telemetry of the device core.
 *
 * The reference for every behaviour is docs/wire-protocol.md and, where the document is
 * silent, the Python emulator (experiment/display/emulator); the host tests replay this
 * core's traffic through the emulator and compare the replies and the output.
 *
 * Arithmetic is integer only (no FPU needed; binary64 fields are decoded bit by bit).
 *
 * Rendering (protocol section 5): s = p / dx - 1/2, i = floor(s) mod 2N, f = s - floor(s),
 * out = e(i) + (e(i+1) - e(i)) f on the table mirrored to period 2N. With dx held as
 * dx_fx / 2^m nm (dx_fx an integer below 2^44), s is the fraction
 *     s = (2 p 2^m - dx_fx) / (2 dx_fx),
 * so i and f = rem / (2 dx_fx) come from one 64-bit division and the interpolated height
 * is the exact fraction (e(i) den + (e(i+1) - e(i)) rem) / den, rounded half to even
 * (numpy's rint) at the end. Outside a ramp the output is exactly the protocol's formula
 * rounded; the only approximation is dx itself (44 significant bits, or 2^-30 nm below
 * 16 um; for decimal spacings such as 5 or 3.7 um it is exact).
 *
 * Ramps (section 6): the gain falls linearly from g0 to 0. Times are half refresh periods
 * ("half-ticks", u): refresh k is at 2k, a request handled between refreshes k-1 and k at
 * 2k-1 (the middle of the period, as the emulator's replay assumes). A ramp of ms
 * milliseconds lasts ms * fs / 500 u. The gain is Q31 and the ramped height Q16 before the
 * final rounding, both within 2^-16 counts of the exact product.
 *
 * Time signals (extension 1, section 8): PlaySignal plays the selected table by time from
 * the next refresh k0, sample (k - k0) / D at refresh k (D = VT_REFRESH_HZ /
 * VT_SIGNAL_RATE_HZ), through the same ramp gain, then 0; after its last sample the device
 * is idle again by itself (unless a fault ramp runs: that one ends in FAULT as always).
 */
#include "vt_device.h"

#include <string.h>

#include "vt_cobs.h"
#include "vt_crc.h"

/* A board may place the refresh path in RAM (e.g. -DVT_FAST='__attribute__((section(
 * ".time_critical.vt")))' with the Pico SDK), away from flash wait states. */
#ifndef VT_FAST
#define VT_FAST
#endif

#define ONE_Q31 (UINT32_C(1) << 31)
#define U_PER_MS (VT_REFRESH_HZ / 500)
#define FAULT_RAMP_MS 20 /* heartbeat, link lost, Hello while playing */
#define SIGNAL_D (VT_REFRESH_HZ / VT_SIGNAL_RATE_HZ) /* refreshes per signal sample */
#define HAS_TIME_SIGNAL ((VT_FEATURES & VT_FEATURE_TIME_SIGNAL) != 0)

/* ----------------------------------------------------------------- little helpers */

static void lock(vt_device *d)
{
    if (d->port->lock)
        d->port->lock(d->port->ctx);
}

static void unlock(vt_device *d)
{
    if (d->port->unlock)
        d->port->unlock(d->port->ctx);
}

static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static uint64_t rd64(const uint8_t *p) { return (uint64_t)rd32(p) | ((uint64_t)rd32(p + 4) << 32); }

static int16_t to_i16(uint16_t u) { return (int16_t)(u >= 0x8000u ? (int32_t)u - 0x10000 : (int32_t)u); }

static void wr16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void wr32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static void wr64(uint8_t *p, uint64_t v)
{
    wr32(p, (uint32_t)v);
    wr32(p + 4, (uint32_t)(v >> 32));
}

static uint16_t u16_of_i16(int16_t v) { return (uint16_t)(v < 0 ? (int32_t)v + 0x10000 : v); }

/* floor(a / b) for b > 0 */
VT_FAST static int64_t fdiv(int64_t a, int64_t b)
{
    int64_t q = a / b;
    if (a % b != 0 && a < 0)
        q--;
    return q;
}

/* num / den rounded half to even, den > 0 */
VT_FAST static int64_t rhe(int64_t num, int64_t den)
{
    int64_t q = fdiv(num, den);
    int64_t r = num - q * den; /* 0 <= r < den */
    if (2 * r > den || (2 * r == den && q % 2 != 0))
        q++;
    return q;
}

/* IEEE 754 binary64 bits of an integer below 2^32 (exact). */
static uint64_t f64_of_u32(uint32_t v)
{
    if (v == 0)
        return 0;
    int e = 31;
    while (!(v >> e))
        e--;
    uint64_t mant = ((uint64_t)v << (52 - e)) & ((UINT64_C(1) << 52) - 1);
    return ((uint64_t)(e + 1023) << 52) | mant;
}

static int f64_positive_finite(uint64_t bits)
{
    unsigned exp = (unsigned)((bits >> 52) & 0x7FFu);
    return !(bits >> 63) && exp != 0x7FFu && (bits & ~(UINT64_C(1) << 63)) != 0;
}

static const char *fault_name(unsigned f)
{
    switch (f) {
    case VT_FAULT_HEARTBEAT: return "heartbeat";
    case VT_FAULT_TRAVEL: return "travel";
    case VT_FAULT_INTERNAL: return "internal";
    case VT_FAULT_LINK_LOST: return "link_lost";
    default: return "none";
    }
}

/* ----------------------------------------------------------------- fixed point */

int vt_dx_from_f64(uint64_t bits, uint64_t *dx_fx, uint8_t *dx_shift)
{
    if (!f64_positive_finite(bits))
        return 0;
    unsigned exp = (unsigned)((bits >> 52) & 0x7FFu);
    uint64_t mant = bits & ((UINT64_C(1) << 52) - 1);
    uint64_t m53 = exp ? (mant | (UINT64_C(1) << 52)) : mant;
    int e2 = exp ? (int)exp - 1075 : -1074;
    uint64_t p = m53 * 1000u; /* dx in nm = p * 2^e2, p < 2^63 */
    int bl = 0;
    while (bl < 64 && (p >> bl))
        bl++;
    int m = 44 - bl - e2; /* p 2^(e2 + m) in [2^43, 2^44): 44 significant bits ... */
    if (m > 30)
        m = 30; /* ... or, below 16 um, dx to 2^-30 nm (2 p 2^m must fit 63 bits) */
    if (m < 0)
        return 0; /* dx of 2^44 nm (17.6 km) or more */
    int sh = -(e2 + m);
    uint64_t fx;
    if (sh >= 64)
        fx = 0;
    else if (sh > 0)
        fx = (p >> sh) + ((p >> (sh - 1)) & 1u);
    else
        fx = p << (-sh); /* p < 2^(44 - e2 - m) here: no overflow */
    if (fx >> 44) { /* rounded up to 2^44 */
        fx >>= 1;
        m--;
        if (m < 0)
            return 0;
    }
    if (fx < (UINT64_C(1) << 31)) /* dx < 2 nm */
        return 0;
    *dx_fx = fx;
    *dx_shift = (uint8_t)m;
    return 1;
}

VT_FAST static int32_t ext(const int16_t *h, uint32_t n, int64_t j)
{
    return j < (int64_t)n ? h[j] : h[2 * (int64_t)n - 1 - j];
}

VT_FAST int64_t vt_sample(const int16_t *h, const vt_table_info *t, int32_t pos_nm, int64_t *den)
{
    int64_t dfx = (int64_t)t->dx_fx; /* < 2^44: every product below stays under 2^62 */
    int64_t dn = 2 * dfx;
    int64_t num = 2 * ((int64_t)pos_nm * ((int64_t)1 << t->dx_shift)) - dfx;
    int64_t i = fdiv(num, dn);
    int64_t rem = num - i * dn; /* 0 <= rem < dn */
    int64_t period = 2 * (int64_t)t->n;
    int64_t j = i % period;
    if (j < 0)
        j += period;
    int32_t e0 = ext(h, t->n, j);
    int32_t e1 = ext(h, t->n, j + 1 == period ? 0 : j + 1);
    *den = dn;
    return (int64_t)e0 * dn + (int64_t)(e1 - e0) * rem;
}

/* Gain (Q31) at half-tick u of the current ramp. */
VT_FAST static uint32_t gain_at(const vt_device *d, int64_t u)
{
    if (u < d->ramp_a)
        return ONE_Q31;
    int64_t left = d->ramp_a + d->ramp_len - u;
    if (left <= 0)
        return 0;
    return (uint32_t)(((uint64_t)d->ramp_g0 * (uint64_t)left) / (uint64_t)d->ramp_len);
}

/* The output at pos for refresh 2k = two_k (k = d->k); *ramped: rendered with a gain below
 * 1. A time signal outputs sample (k - k0) / D while there is one, then 0. */
VT_FAST static int16_t render(const vt_device *d, int32_t pos, int64_t two_k, uint8_t *ramped)
{
    uint8_t b = d->slot_buf[d->slot];
    uint32_t g = d->ramp_on ? gain_at(d, two_k) : ONE_Q31;
    *ramped = g != ONE_Q31;
    if (b == VT_NO_BUF)
        return 0;
    int64_t den = 1, num;
    if (HAS_TIME_SIGNAL && d->signal) {
        uint64_t n = (d->k - d->k0) / SIGNAL_D;
        if (n >= d->info[b].n)
            return 0;
        num = d->buf[b][n];
    } else {
        num = vt_sample(d->buf[b], &d->info[b], pos, &den);
    }
    if (g == ONE_Q31)
        return (int16_t)rhe(num, den);
    int64_t q = fdiv(num, den);
    int64_t r = num - q * den;
    int64_t h16 = q * 65536 + (r * 65536) / den; /* floor(h 2^16), |h16| <= 2^31; r < 2^45 */
    return (int16_t)rhe(h16 * (int64_t)g, (int64_t)1 << 47);
}

/* ----------------------------------------------------------------- state machine */

/* Start a ramp to zero at half-tick a over len_u half-ticks (under lock). */
VT_FAST static void start_ramp(vt_device *d, int64_t a, int64_t len_u, unsigned fault)
{
    if (d->state != VT_PLAYING && d->state != VT_STOPPING) {
        if (fault != VT_FAULT_NONE) {
            d->state = VT_FAULT;
            d->fault = (uint8_t)fault;
        }
        return;
    }
    uint32_t g0 = (d->state == VT_STOPPING && d->ramp_on) ? gain_at(d, a) : ONE_Q31;
    d->state = VT_STOPPING;
    d->ramp_on = 1;
    d->ramp_a = a;
    d->ramp_len = len_u < 2 ? 2 : len_u; /* at least one refresh period */
    d->ramp_g0 = g0;
    d->ramp_fault = (uint8_t)fault;
    if (fault != VT_FAULT_NONE) {
        d->fault = (uint8_t)fault;
        d->fault_pending = (uint8_t)fault;
        d->fault_at_u = a;
    }
}

/* Heartbeat watchdog at half-tick u (under lock, or in the interrupt). */
VT_FAST static void watch_heartbeat(vt_device *d, int64_t u)
{
    if (d->state == VT_PLAYING && d->heartbeat_u > 0 && u - d->last_rx_u > d->heartbeat_u)
        start_ramp(d, d->last_rx_u + d->heartbeat_u, FAULT_RAMP_MS * U_PER_MS, VT_FAULT_HEARTBEAT);
}

static int64_t now_u(const vt_device *d) { return 2 * (int64_t)d->k - 1; }

void vt_init(vt_device *d, const vt_port *port)
{
    memset(d, 0, sizeof *d);
    d->port = port;
    memset(d->slot_buf, VT_NO_BUF, sizeof d->slot_buf);
    d->slot = VT_NO_SLOT;
    d->state = VT_IDLE;
    d->ramp_g0 = ONE_Q31;
    atomic_init(&d->ring_head, 0u);
    atomic_init(&d->ring_tail, 0u);
}

int vt_active(const vt_device *d)
{
    return d->state == VT_PLAYING || d->state == VT_STOPPING || d->decimation > 0;
}

/* ----------------------------------------------------------------- refresh (interrupt) */

/* After refresh d->k of a time signal: the refresh of its last sample (or any later one)
 * ends it, idle with output 0, unless a fault ramp runs (it ends in FAULT). */
VT_FAST static void finish_signal(vt_device *d)
{
    if (d->state == VT_STOPPING && d->ramp_on && d->ramp_fault != VT_FAULT_NONE)
        return;
    uint8_t b = d->slot_buf[d->slot];
    uint64_t n = b == VT_NO_BUF ? 0 : d->info[b].n;
    if (d->k - d->k0 + 1 >= n * SIGNAL_D) {
        d->state = VT_IDLE;
        d->ramp_on = 0;
        d->signal = 0;
        d->last_output = 0;
    }
}

VT_FAST int vt_refresh(vt_device *d, int32_t pos_nm, int16_t *out)
{
    int64_t two_k = 2 * (int64_t)d->k;
    watch_heartbeat(d, two_k);
    int rendering = d->state == VT_PLAYING || d->state == VT_STOPPING;
    d->cur_ramped = 0;
    int16_t o = rendering ? render(d, pos_nm, two_k, &d->cur_ramped) : 0;
    d->cur_index = d->k;
    d->cur_pos = pos_nm;
    d->cur_out = o;
    d->cur_rendering = (uint8_t)rendering;
    d->last_output = o;
    d->last_pos = pos_nm;
    if (d->state == VT_STOPPING && d->ramp_on) {
        if (two_k - d->ramp_a >= d->ramp_len) { /* the gain has reached 0 */
            d->state = d->ramp_fault != VT_FAULT_NONE ? VT_FAULT : VT_IDLE;
            d->ramp_on = 0;
            d->last_output = 0;
        }
    }
    if (HAS_TIME_SIGNAL && rendering && d->signal &&
        (d->state == VT_PLAYING || d->state == VT_STOPPING))
        finish_signal(d);
    d->k++;
    d->refreshes++;
    *out = o;
    return rendering;
}

VT_FAST void vt_refresh_done(vt_device *d, uint32_t latency_ns)
{
    int late = latency_ns > (uint32_t)VT_DEADLINE_US * 1000u;
    if (d->cur_rendering && late)
        d->missed++;
    if (d->decimation && d->cur_index % d->decimation == 0) {
        unsigned head = atomic_load_explicit(&d->ring_head, memory_order_relaxed);
        unsigned tail = atomic_load_explicit(&d->ring_tail, memory_order_acquire);
        if (head - tail >= VT_TELEMETRY_RING) {
            d->telemetry_dropped++;
            return;
        }
        vt_telemetry_record *r = &d->ring[head & (VT_TELEMETRY_RING - 1u)];
        uint32_t us = (latency_ns + 500u) / 1000u;
        r->index = (uint32_t)d->cur_index;
        r->pos_nm = d->cur_pos;
        r->out = d->cur_out;
        r->latency_us = (uint16_t)(us > 65535u ? 65535u : us);
        r->flags = (uint8_t)(late && d->cur_rendering);
        atomic_store_explicit(&d->ring_head, head + 1u, memory_order_release);
    }
}

VT_FAST void vt_refresh_skip(vt_device *d, uint64_t n)
{
    if (d->state == VT_PLAYING || d->state == VT_STOPPING)
        d->missed += (uint32_t)n;
    d->k += n;
    d->refreshes += n;
}

/* ----------------------------------------------------------------- transmit */

/* Frame d->raw (seq, type and a body of n bytes already in place) into dst. */
static size_t frame(vt_device *d, uint8_t seq, uint8_t type, size_t n, uint8_t *dst)
{
    d->raw[0] = seq;
    d->raw[1] = type;
    uint16_t crc = vt_crc16(0xFFFFu, d->raw, n + 2);
    wr16(d->raw + 2 + n, crc);
    size_t len = vt_cobs_encode(dst, d->raw, n + 4);
    dst[len] = 0;
    return len + 1;
}

static uint8_t *body(vt_device *d) { return d->raw + 2; }

static void send_async(vt_device *d, uint8_t type, size_t n)
{
    d->dev_seq = (uint8_t)(d->dev_seq + 1u);
    size_t len = frame(d, d->dev_seq, type, n, d->tx);
    d->port->write(d->port->ctx, d->tx, len);
}

void vt_poll(vt_device *d)
{
    lock(d);
    unsigned f = d->fault_pending;
    int64_t at = d->fault_at_u;
    d->fault_pending = 0;
    unlock(d);
    if (f) {
        const char *name = fault_name(f);
        size_t n = strlen(name);
        body(d)[0] = (uint8_t)f;
        memcpy(body(d) + 1, name, n);
        send_async(d, VT_FAULT_REPORT, n + 1);
        if (d->port->on_fault)
            d->port->on_fault(d->port->ctx, f, at);
    }
    for (;;) {
        unsigned tail = atomic_load_explicit(&d->ring_tail, memory_order_relaxed);
        unsigned head = atomic_load_explicit(&d->ring_head, memory_order_acquire);
        unsigned avail = head - tail;
        if (avail == 0)
            break;
        unsigned cnt = avail < VT_TELEMETRY_PER_FRAME ? avail : VT_TELEMETRY_PER_FRAME;
        uint8_t *b = body(d);
        wr16(b, (uint16_t)cnt);
        for (unsigned i = 0; i < cnt; i++) {
            const vt_telemetry_record *r = &d->ring[(tail + i) & (VT_TELEMETRY_RING - 1u)];
            uint8_t *p = b + 2 + VT_TELEMETRY_RECORD * i;
            wr32(p, r->index);
            wr32(p + 4, (uint32_t)r->pos_nm);
            wr16(p + 8, u16_of_i16(r->out));
            wr16(p + 10, r->latency_us);
            p[12] = r->flags;
        }
        atomic_store_explicit(&d->ring_tail, tail + cnt, memory_order_release);
        send_async(d, VT_TELEMETRY, 2 + VT_TELEMETRY_RECORD * cnt);
    }
}

/* ----------------------------------------------------------------- requests */

static size_t ack(vt_device *d, uint8_t type, uint8_t status, uint32_t value)
{
    uint8_t *b = body(d);
    b[0] = type;
    b[1] = status;
    wr32(b + 2, value);
    return 6;
}

/* Caps; ext: the Hello had 8 bytes, so the extension block follows the name (features: the
 * bits the host asked for that this build has, and the signal rate). */
static size_t caps(vt_device *d, int ext, uint32_t extensions)
{
    static const char name[] = VT_NAME;
    _Static_assert(sizeof name - 1 <= VT_NAME_MAX, "VT_NAME is longer than 64 bytes");
    uint8_t *b = body(d);
    wr16(b, VT_PROTOCOL_VERSION);
    wr64(b + 2, f64_of_u32(VT_REFRESH_HZ));
    b[10] = VT_DAC_BITS;
    wr64(b + 11, f64_of_u32(VT_TRAVEL_UM));
    wr32(b + 19, VT_MAX_TABLE);
    wr16(b + 23, VT_MAX_CHUNK);
    b[25] = VT_SLOTS;
    wr16(b + 26, d->heartbeat_ms);
    wr32(b + 28, VT_DEADLINE_US);
    b[32] = (uint8_t)(sizeof name - 1);
    memcpy(b + 33, name, sizeof name - 1);
    size_t len = 33 + sizeof name - 1;
    if (!HAS_TIME_SIGNAL || !ext) /* (a build without extensions refuses an 8-byte Hello) */
        return len;
    wr32(b + len, extensions & VT_FEATURES);
    wr32(b + len + 4, VT_SIGNAL_RATE_HZ);
    return len + VT_CAPS_EXT;
}

static size_t status_report(vt_device *d)
{
    uint8_t *b = body(d);
    uint64_t up = d->port->uptime_us ? d->port->uptime_us(d->port->ctx) : 0;
    lock(d);
    b[0] = d->state;
    b[1] = d->slot;
    b[2] = d->fault;
    wr32(b + 3, (uint32_t)d->last_pos);
    wr64(b + 7, up);
    wr64(b + 15, d->refreshes);
    wr32(b + 23, d->missed);
    wr32(b + 27, d->bad_frames);
    wr16(b + 31, u16_of_i16(d->last_output));
    unlock(d);
    return VT_STATUS_BODY;
}

static size_t do_hello(vt_device *d, const uint8_t *q, size_t n)
{
    uint16_t version = rd16(q), hb = rd16(q + 2);
    uint32_t extensions = n == 8 ? rd32(q + 4) : 0;
    if (version != VT_PROTOCOL_VERSION)
        return ack(d, VT_HELLO, VT_BAD_VERSION, VT_PROTOCOL_VERSION);
    lock(d);
    d->heartbeat_ms = hb;
    d->heartbeat_u = (int64_t)hb * U_PER_MS;
    if (d->state == VT_PLAYING || d->state == VT_STOPPING)
        start_ramp(d, now_u(d), FAULT_RAMP_MS * U_PER_MS, VT_FAULT_NONE);
    else if (d->state == VT_FAULT)
        d->state = VT_IDLE;
    d->fault = VT_FAULT_NONE;
    d->decimation = 0;
    unlock(d);
    d->up_active = 0;
    return caps(d, n == 8, extensions);
}

static uint8_t free_buffer(const vt_device *d)
{
    for (unsigned b = 0; b <= VT_SLOTS; b++) {
        int used = 0;
        for (unsigned s = 0; s < VT_SLOTS; s++)
            used |= d->slot_buf[s] == b;
        if (!used)
            return (uint8_t)b;
    }
    return VT_NO_BUF; /* unreachable: VT_SLOTS + 1 buffers, at most VT_SLOTS in use */
}

static size_t do_begin_upload(vt_device *d, const uint8_t *q)
{
    uint8_t slot = q[0];
    uint32_t n = rd32(q + 1);
    uint64_t dx = rd64(q + 5), upc = rd64(q + 13);
    uint32_t crc = rd32(q + 21);
    if (slot >= VT_SLOTS)
        return ack(d, VT_BEGIN_UPLOAD, VT_BAD_SLOT, 0);
    if (n < 1 || n > VT_MAX_TABLE)
        return ack(d, VT_BEGIN_UPLOAD, VT_TOO_LARGE, VT_MAX_TABLE);
    vt_table_info info = {0};
    if (!f64_positive_finite(upc) || !vt_dx_from_f64(dx, &info.dx_fx, &info.dx_shift))
        return ack(d, VT_BEGIN_UPLOAD, VT_BAD_ARGUMENT, 0);
    info.n = n;
    info.dx_um_bits = dx;
    info.um_per_count_bits = upc;
    info.crc32 = crc;
    d->up_active = 0; /* one upload at a time: this one replaces any other */
    d->up_buf = free_buffer(d);
    if (d->up_buf == VT_NO_BUF)
        return ack(d, VT_BEGIN_UPLOAD, VT_BAD_STATE, 0);
    d->up_info = info;
    d->up_slot = slot;
    d->up_filled_count = 0;
    memset(d->up_filled, 0, ((n + 31u) / 32u) * sizeof d->up_filled[0]);
    d->up_active = 1;
    return ack(d, VT_BEGIN_UPLOAD, VT_OK, 0);
}

static size_t do_chunk(vt_device *d, const uint8_t *q, size_t n)
{
    uint8_t slot = q[0];
    uint32_t offset = rd32(q + 1);
    uint32_t count = (uint32_t)((n - 5) / 2);
    if (!d->up_active || d->up_slot != slot)
        return ack(d, VT_CHUNK, VT_BAD_STATE, 0);
    if (count > VT_MAX_CHUNK || (uint64_t)offset + count > d->up_info.n)
        return ack(d, VT_CHUNK, VT_BAD_LENGTH, 0);
    int16_t *dst = d->buf[d->up_buf]; /* not visible to the refresh interrupt */
    for (uint32_t i = 0; i < count; i++) {
        uint32_t m = offset + i;
        dst[m] = to_i16(rd16(q + 5 + 2 * i));
        uint32_t bit = UINT32_C(1) << (m % 32);
        if (!(d->up_filled[m / 32] & bit)) {
            d->up_filled[m / 32] |= bit;
            d->up_filled_count++;
        }
    }
    return ack(d, VT_CHUNK, VT_OK, offset + count);
}

static uint32_t table_crc(const int16_t *h, uint32_t n)
{
    uint32_t crc = 0;
    for (uint32_t i = 0; i < n; i++) {
        uint16_t u = u16_of_i16(h[i]);
        uint8_t le[2] = {(uint8_t)u, (uint8_t)(u >> 8)};
        crc = vt_crc32(crc, le, 2);
    }
    return crc;
}

static size_t do_commit(vt_device *d, const uint8_t *q)
{
    uint8_t slot = q[0];
    if (!d->up_active || d->up_slot != slot)
        return ack(d, VT_COMMIT, VT_BAD_STATE, 0);
    d->up_active = 0;
    if (d->up_filled_count != d->up_info.n)
        return ack(d, VT_COMMIT, VT_BAD_LENGTH, d->up_filled_count);
    uint32_t crc = table_crc(d->buf[d->up_buf], d->up_info.n);
    if (crc != d->up_info.crc32)
        return ack(d, VT_COMMIT, VT_CRC_MISMATCH, crc);
    d->info[d->up_buf] = d->up_info;
    lock(d);
    d->slot_buf[slot] = d->up_buf; /* atomic for the renderer: the next refresh sees it */
    unlock(d);
    if (d->port->on_table)
        d->port->on_table(d->port->ctx, slot, d->buf[d->up_buf], &d->info[d->up_buf]);
    return ack(d, VT_COMMIT, VT_OK, crc);
}

static size_t do_read_table(vt_device *d, const uint8_t *q)
{
    uint8_t slot = q[0];
    uint32_t offset = rd32(q + 1);
    uint16_t count = rd16(q + 5);
    uint8_t b = slot < VT_SLOTS ? d->slot_buf[slot] : VT_NO_BUF;
    if (b == VT_NO_BUF)
        return ack(d, VT_READ_TABLE, VT_NO_TABLE, 0);
    if (count > VT_MAX_CHUNK || (uint64_t)offset + count > d->info[b].n)
        return ack(d, VT_READ_TABLE, VT_BAD_LENGTH, 0);
    uint8_t *o = body(d);
    o[0] = slot;
    wr32(o + 1, offset);
    for (uint32_t i = 0; i < count; i++)
        wr16(o + 5 + 2 * i, u16_of_i16(d->buf[b][offset + i]));
    return 5 + 2 * (size_t)count;
}

/* Expected body length of a request type; -1: variable (Chunk), -2: not a request, -3:
 * Hello (4 bytes, or 8 with extensions on a build that has any). */
static int body_length(uint8_t type)
{
    switch (type) {
    case VT_HELLO: return VT_FEATURES != 0u ? -3 : 4;
    case VT_PING: return 4;
    case VT_BEGIN_UPLOAD: return 25;
    case VT_CHUNK: return -1;
    case VT_COMMIT: return 1;
    case VT_SELECT: return 1;
    case VT_PLAY: return 0;
    case VT_STOP: return 2;
    case VT_HEARTBEAT: return 0;
    case VT_GET_STATUS: return 0;
    case VT_TELEMETRY_CONTROL: return 2;
    case VT_CLEAR_FAULT: return 0;
    case VT_READ_TABLE: return 7;
    case VT_PLAY_SIGNAL: return HAS_TIME_SIGNAL ? 0 : -2;
    default: return -2;
    }
}

/* Execute one request; the reply body is left in d->raw + 2. */
static size_t execute(vt_device *d, uint8_t type, const uint8_t *q, size_t n, uint8_t *reply_type)
{
    *reply_type = VT_ACK;
    int want = body_length(type);
    if (want == -2)
        return ack(d, type, VT_UNKNOWN_TYPE, 0);
    int bad = want == -1   ? n < 5 || (n - 5) % 2 != 0
              : want == -3 ? n != 4 && n != 8
                           : n != (size_t)want;
    if (bad)
        return ack(d, type, VT_BAD_LENGTH, 0);
    size_t len;
    switch (type) {
    case VT_HELLO:
        len = do_hello(d, q, n);
        if (len != 6)
            *reply_type = VT_CAPS;
        return len;
    case VT_PING:
        return ack(d, type, VT_OK, rd32(q));
    case VT_HEARTBEAT:
        return ack(d, type, VT_OK, 0);
    case VT_GET_STATUS:
        *reply_type = VT_STATUS_REPORT;
        return status_report(d);
    case VT_BEGIN_UPLOAD:
        return do_begin_upload(d, q);
    case VT_CHUNK:
        return do_chunk(d, q, n);
    case VT_COMMIT:
        return do_commit(d, q);
    case VT_SELECT: {
        uint8_t slot = q[0];
        if (slot >= VT_SLOTS || d->slot_buf[slot] == VT_NO_BUF)
            return ack(d, type, VT_NO_TABLE, 0);
        lock(d);
        d->slot = slot;
        unlock(d);
        return ack(d, type, VT_OK, 0);
    }
    case VT_PLAY:
    case VT_PLAY_SIGNAL: { /* by position, or (extension 1) by time from the next refresh */
        uint8_t status = VT_OK;
        uint32_t value = 0;
        lock(d);
        if (d->state == VT_FAULT) {
            status = VT_FAULT_ACTIVE;
            value = d->fault;
        } else if (d->slot == VT_NO_SLOT || d->slot_buf[d->slot] == VT_NO_BUF) {
            status = VT_NO_TABLE;
        } else {
            d->state = VT_PLAYING;
            d->ramp_on = 0;
            d->signal = HAS_TIME_SIGNAL && type == VT_PLAY_SIGNAL;
            d->k0 = d->k;
        }
        unlock(d);
        return ack(d, type, status, value);
    }
    case VT_STOP:
        lock(d);
        if (d->state == VT_PLAYING)
            start_ramp(d, now_u(d), (int64_t)rd16(q) * U_PER_MS, VT_FAULT_NONE);
        unlock(d);
        return ack(d, type, VT_OK, 0);
    case VT_TELEMETRY_CONTROL:
        lock(d);
        d->decimation = rd16(q);
        unlock(d);
        return ack(d, type, VT_OK, 0);
    case VT_CLEAR_FAULT:
        lock(d);
        if (d->state == VT_FAULT)
            d->state = VT_IDLE;
        d->fault = VT_FAULT_NONE;
        unlock(d);
        return ack(d, type, VT_OK, 0);
    case VT_READ_TABLE:
        len = do_read_table(d, q);
        if (len != 6) /* TableData bodies have an odd length, an Ack is 6 bytes */
            *reply_type = VT_TABLE_DATA;
        return len;
    default:
        return ack(d, type, VT_UNKNOWN_TYPE, 0); /* unreachable */
    }
}

/* A valid frame: raw = seq, type, body (n bytes, CRC removed), in d->rx. */
static void handle(vt_device *d, size_t n)
{
    const uint8_t *raw = d->rx;
    uint8_t seq = raw[0], type = raw[1];
    if (type != VT_HELLO && d->have_last && d->last_key_len == n && memcmp(d->last_key, raw, n) == 0) {
        d->port->write(d->port->ctx, d->last_reply, d->last_reply_len); /* a retransmission */
        return;
    }
    uint8_t reply_type;
    size_t len = execute(d, type, raw + 2, n - 2, &reply_type);
    d->last_reply_len = frame(d, seq, reply_type, len, d->last_reply);
    memcpy(d->last_key, raw, n);
    d->last_key_len = n;
    d->have_last = 1;
    d->port->write(d->port->ctx, d->last_reply, d->last_reply_len);
}

static void garbled(vt_device *d)
{
    d->bad_frames++;
    body(d)[0] = VT_NAK_BAD_FRAME;
    send_async(d, VT_NAK, 1);
}

static void end_of_frame(vt_device *d)
{
    if (d->rx_overflow) {
        d->rx_overflow = 0;
        garbled(d);
        return;
    }
    if (d->rx_len == 0)
        return; /* an empty frame (two delimiters): nothing */
    size_t m = vt_cobs_decode(d->rx, d->rx_len);
    d->rx_len = 0;
    if (m == (size_t)-1 || m < 4 || vt_crc16(0xFFFFu, d->rx, m - 2) != rd16(d->rx + m - 2)) {
        garbled(d);
        return;
    }
    lock(d);
    d->last_rx_u = now_u(d); /* any valid frame is a sign of life */
    unlock(d);
    handle(d, m - 2);
}

void vt_rx(vt_device *d, const uint8_t *data, size_t n)
{
    lock(d);
    watch_heartbeat(d, now_u(d));
    unlock(d);
    vt_poll(d); /* what the refreshes so far produced goes out before any reply */
    for (size_t i = 0; i < n; i++) {
        uint8_t c = data[i];
        if (c == 0) {
            end_of_frame(d);
        } else if (!d->rx_overflow) {
            if (d->rx_len == VT_MAX_ENCODED) {
                d->rx_overflow = 1; /* discard up to the next delimiter */
                d->rx_len = 0;
            } else {
                d->rx[d->rx_len++] = c;
            }
        }
    }
    vt_poll(d);
}

void vt_link_lost(vt_device *d)
{
    lock(d);
    watch_heartbeat(d, now_u(d));
    unlock(d);
    vt_poll(d);
    d->rx_len = 0;
    d->rx_overflow = 0;
    lock(d);
    if (d->state == VT_PLAYING)
        start_ramp(d, now_u(d), FAULT_RAMP_MS * U_PER_MS, VT_FAULT_LINK_LOST);
    d->decimation = 0;
    unlock(d);
    vt_poll(d);
}
