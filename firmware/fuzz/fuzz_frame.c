/*
 * fuzz_frame.c - libFuzzer harness of the device's frame parser and request handling.
 *
 *   make fuzz && build/fuzz_frame -max_total_time=30 CORPUS_DIR
 *
 * Built with clang -fsanitize=fuzzer,address,undefined (firmware/Makefile), so an
 * out-of-bounds access, a signed overflow or a shift out of range in the core stops the run.
 * An input is a program of operations (the first byte of each selects one):
 *   0  raw bytes to vt_rx (the COBS/CRC parser: garbage, split frames, overlong runs)
 *   1  a well-formed frame around (seq, type, body) from the input (reaches every handler)
 *   2  an upload with a correct CRC-32 (BeginUpload, Chunks, Commit) of the input's
 *      samples, its dx as raw binary64 bits from the input (the fixed-point conversion)
 *   3  refreshes at positions from the input (rendering, ramps, heartbeat, telemetry)
 *   4  link lost
 * Every frame the device sends must be a valid frame of a device message type, and the
 * COBS decoder must invert the encoder on the raw input.
 */
#include <stdlib.h>
#include <string.h>

#include "vt_cobs.h"
#include "vt_crc.h"
#include "vt_device.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static vt_device dev;
static uint8_t scratch[2 * VT_MAX_ENCODED + 16];
static uint8_t raw[VT_MAX_ENCODED + 16];

static void check_frame(void *ctx, const uint8_t *f, size_t n)
{
    (void)ctx;
    if (n < 2 || n > sizeof scratch || f[n - 1] != 0)
        abort();
    for (size_t i = 0; i + 1 < n; i++)
        if (f[i] == 0)
            abort();
    memcpy(scratch, f, n - 1);
    size_t m = vt_cobs_decode(scratch, n - 1);
    if (m == (size_t)-1 || m < 4 || m - 4 > VT_MAX_BODY)
        abort();
    if (vt_crc16(0xFFFFu, scratch, m - 2) != (uint16_t)(scratch[m - 2] | (scratch[m - 1] << 8)))
        abort();
    if (scratch[1] < VT_ACK || scratch[1] > VT_TABLE_DATA)
        abort();
}

static uint64_t fake_uptime(void *ctx)
{
    (void)ctx;
    return dev.k * 333u;
}

static const vt_port port = {NULL, check_frame, NULL, NULL, fake_uptime, NULL, NULL};

/* Frame (seq, type, body) and hand it to the device. */
static void send_frame(uint8_t seq, uint8_t type, const uint8_t *body, size_t n)
{
    if (n > VT_MAX_BODY)
        n = VT_MAX_BODY;
    raw[0] = seq;
    raw[1] = type;
    memcpy(raw + 2, body, n);
    uint16_t crc = vt_crc16(0xFFFFu, raw, n + 2);
    raw[n + 2] = (uint8_t)crc;
    raw[n + 3] = (uint8_t)(crc >> 8);
    size_t len = vt_cobs_encode(scratch, raw, n + 4);
    scratch[len++] = 0;
    vt_rx(&dev, scratch, len);
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static void upload(const uint8_t *p, size_t n)
{
    if (n < 10)
        return;
    uint8_t slot = p[0] % (VT_SLOTS + 1);
    uint8_t dx[8];
    memcpy(dx, p + 1, 8);
    const uint8_t *samples = p + 9;
    size_t count = (n - 9) / 2;
    if (count == 0)
        return;
    uint8_t begin[25];
    begin[0] = slot;
    put32(begin + 1, (uint32_t)count);
    memcpy(begin + 5, dx, 8);
    memcpy(begin + 13, "\x00\x00\x00\x00\x00\x00\xf0\x3f", 8); /* um_per_count = 1.0 */
    put32(begin + 21, vt_crc32(0, samples, 2 * count));
    send_frame(1, VT_BEGIN_UPLOAD, begin, sizeof begin);
    static uint8_t chunk[5 + 2 * VT_MAX_CHUNK];
    for (size_t off = 0; off < count; off += VT_MAX_CHUNK) {
        size_t c = count - off < VT_MAX_CHUNK ? count - off : VT_MAX_CHUNK;
        chunk[0] = slot;
        put32(chunk + 1, (uint32_t)off);
        memcpy(chunk + 5, samples + 2 * off, 2 * c);
        send_frame((uint8_t)(2 + off / VT_MAX_CHUNK), VT_CHUNK, chunk, 5 + 2 * c);
    }
    send_frame(0, VT_COMMIT, &slot, 1);
}

static void refreshes(const uint8_t *p, size_t n)
{
    if (n < 9)
        return;
    unsigned count = 1u + p[0] * 4u; /* up to 1021: a 20 ms ramp is 60 */
    int32_t pos = (int32_t)((uint32_t)p[1] | ((uint32_t)p[2] << 8) | ((uint32_t)p[3] << 16) |
                            ((uint32_t)p[4] << 24));
    int32_t step = (int32_t)((uint32_t)p[5] | ((uint32_t)p[6] << 8)) - 32768;
    uint32_t latency = (uint32_t)p[7] * 20000u; /* 0..5.1 ms: some deadlines missed */
    for (unsigned i = 0; i < count; i++) {
        int16_t out;
        if (!vt_refresh(&dev, pos, &out) && out != 0)
            abort(); /* idle (also after a time signal's end) is exactly 0 */
        vt_refresh_done(&dev, latency);
        pos = (int32_t)((uint32_t)pos + (uint32_t)step); /* wraps: the extremes of int32 */
        if (i % 64 == 63)
            vt_poll(&dev);
    }
    vt_poll(&dev);
    if (p[8] & 1)
        vt_refresh_skip(&dev, p[8]);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    /* COBS: encoding then decoding the raw input gives it back */
    if (size <= VT_MAX_ENCODED) {
        size_t e = vt_cobs_encode(scratch, data, size);
        if (e > VT_ENCODED_MAX(size))
            abort();
        for (size_t i = 0; i < e; i++)
            if (scratch[i] == 0)
                abort();
        size_t d = vt_cobs_decode(scratch, e);
        if (d != size || memcmp(scratch, data, size) != 0)
            abort();
    }
    vt_init(&dev, &port);
    size_t i = 0;
    while (i < size) {
        uint8_t op = data[i++] % 5;
        size_t len = 0;
        if (i + 2 <= size) {
            len = (size_t)(data[i] | (data[i + 1] << 8)) % 2200;
            i += 2;
        }
        if (len > size - i)
            len = size - i;
        const uint8_t *p = data + i;
        i += len;
        switch (op) {
        case 0:
            vt_rx(&dev, p, len);
            break;
        case 1:
            if (len >= 2)
                send_frame(p[0], p[1] < 0x40 ? (uint8_t)(p[1] % 16) : p[1], p + 2, len - 2);
            break;
        case 2:
            upload(p, len);
            break;
        case 3:
            refreshes(p, len);
            break;
        default:
            vt_link_lost(&dev);
            break;
        }
    }
    return 0;
}
