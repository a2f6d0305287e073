/*
 * testlib.c - the core behind a C ABI for the host tests (ctypes), with explicit time.
 *
 * One static device. tl_rx() and tl_link_lost() act between refreshes, tl_refresh() runs
 * one refresh; everything the core sends is kept until tl_take(). This is the firmware's
 * logic exactly as a board runs it, minus the hardware; tests/test_firmware_core.py
 * drives it and the Python emulator with the same frames at the same refresh boundaries.
 */
#include <string.h>

#include "vt_crc.h"
#include "vt_cobs.h"
#include "vt_device.h"

#define TL_OUT (1u << 22)

int tl_init(void);
int tl_rx(const uint8_t *data, size_t n);
int tl_link_lost(void);
int tl_refresh(int32_t pos_nm, uint32_t latency_ns, int16_t *out);
void tl_skip(uint64_t n);
size_t tl_take(uint8_t *dst, size_t cap);
uint64_t tl_next_k(void);
size_t tl_sizeof_device(void);
int tl_config(uint32_t *values, size_t n);

static vt_device dev;
static uint8_t out[TL_OUT];
static size_t out_len, out_lost;

static void port_write(void *ctx, const uint8_t *frame, size_t len)
{
    (void)ctx;
    if (out_len + len > TL_OUT) {
        out_lost += len;
        return;
    }
    memcpy(out + out_len, frame, len);
    out_len += len;
}

static uint64_t port_uptime(void *ctx)
{
    (void)ctx;
    return dev.k * 1000000u / VT_REFRESH_HZ;
}

static const vt_port port = {NULL, port_write, NULL, NULL, port_uptime, NULL, NULL};

int tl_init(void)
{
    vt_init(&dev, &port);
    out_len = out_lost = 0;
    return 0;
}

int tl_rx(const uint8_t *data, size_t n)
{
    vt_rx(&dev, data, n);
    return dev.state;
}

int tl_link_lost(void)
{
    vt_link_lost(&dev);
    return dev.state;
}

/* One refresh: bit 0 rendering, bit 1 ramped (gain below 1). */
int tl_refresh(int32_t pos_nm, uint32_t latency_ns, int16_t *o)
{
    int rendering = vt_refresh(&dev, pos_nm, o);
    vt_refresh_done(&dev, latency_ns);
    vt_poll(&dev);
    return rendering | (dev.cur_ramped << 1);
}

/* A stall: n refreshes that could not be rendered. */
void tl_skip(uint64_t n) { vt_refresh_skip(&dev, n); }

size_t tl_take(uint8_t *dst, size_t cap)
{
    size_t n = out_len < cap ? out_len : cap;
    memcpy(dst, out, n);
    memmove(out, out + n, out_len - n);
    out_len -= n;
    return n;
}

uint64_t tl_next_k(void) { return dev.k; }

size_t tl_sizeof_device(void) { return sizeof dev; }

/* refresh_hz, dac_bits, travel_um, max_table, max_chunk, slots, deadline_us, ring,
 * features (the extension bits of the build), signal_rate_hz */
int tl_config(uint32_t *v, size_t n)
{
    const uint32_t c[10] = {VT_REFRESH_HZ, VT_DAC_BITS, VT_TRAVEL_UM,      VT_MAX_TABLE,
                            VT_MAX_CHUNK,  VT_SLOTS,    VT_DEADLINE_US,    VT_TELEMETRY_RING,
                            VT_FEATURES,   VT_SIGNAL_RATE_HZ};
    for (size_t i = 0; i < n && i < 10; i++)
        v[i] = c[i];
    return 10;
}
