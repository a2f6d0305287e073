/*
 * vt_device.h - the device side of the vibrotex wire protocol, version 1 with extension 1
 * (the time-signal mode; none with -DVT_NO_TIME_SIGNAL), in portable C11.
 *
 * The core knows nothing of its hardware: a board (or the POSIX host build) hands it the
 * bytes that arrived from the host, calls vt_refresh() once per refresh period with the
 * hand position, writes the returned output to its amplifier, and gives the core a
 * vt_port to send frames through. Time is the refresh count: the core's clock is the
 * refresh interrupt, so the heartbeat, the ramps and the telemetry need no other timer.
 *
 * Contexts. vt_refresh() and vt_refresh_done() run in the refresh interrupt; vt_rx(),
 * vt_link_lost() and vt_poll() in the main loop. The main loop touches the state the
 * interrupt reads only between port->lock() and port->unlock() (a board masks the refresh
 * interrupt there; the host build, single-threaded, passes NULL). Telemetry goes from the
 * interrupt to the main loop through a lock-free single-producer ring.
 *
 * Memory. A vt_device holds every buffer (tables, receive buffer, reply cache); its size
 * is fixed by vt_config.h. Nothing is allocated; a board declares one static vt_device.
 *
 * Differences from the Python emulator (experiment/display/emulator), all allowed by
 * docs/wire-protocol.md:
 *  - one upload in progress at a time: BeginUpload discards another slot's unfinished
 *    upload (the emulator keeps one per slot);
 *  - BeginUpload refuses dx_um below 0.002 um (2 nm) with BAD_ARGUMENT (the fixed-point
 *    renderer's range; vibrotex uses 0.5 to 50 um);
 *  - StatusReport.refreshes counts every refresh since power-up, position_nm is the
 *    position of the last refresh (the emulator counts refreshes while active and reports
 *    the position at the request);
 *  - a time signal may play at VT_SIGNAL_RATE_HZ below the refresh rate (each sample held
 *    D = VT_REFRESH_HZ / VT_SIGNAL_RATE_HZ refreshes; the emulator plays D = 1 only).
 */
#ifndef VT_DEVICE_H
#define VT_DEVICE_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "vt_config.h"
#include "vt_wire.h"

/* One table: its length, its spacing as the renderer uses it, and what the host sent. */
typedef struct {
    uint32_t n;                 /* samples */
    uint64_t dx_fx;             /* dx in nm times 2^dx_shift, in [2^31, 2^44) */
    uint8_t dx_shift;           /* 0..30 */
    uint64_t dx_um_bits;        /* BeginUpload.dx_um as sent (IEEE 754 binary64) */
    uint64_t um_per_count_bits; /* BeginUpload.um_per_count as sent */
    uint32_t crc32;             /* CRC-32 of the int16 little-endian samples */
} vt_table_info;

typedef struct {
    uint32_t index;      /* refresh number, low 32 bits */
    int32_t pos_nm;
    int16_t out;
    uint16_t latency_us;
    uint8_t flags;       /* bit 0: deadline missed */
} vt_telemetry_record;

/* What the core needs from its platform. write is required; the rest may be NULL. */
typedef struct {
    void *ctx;
    /* Send one encoded frame, delimiter included (main loop only). */
    void (*write)(void *ctx, const uint8_t *frame, size_t len);
    /* Mask and unmask the refresh interrupt (with a compiler barrier). */
    void (*lock)(void *ctx);
    void (*unlock)(void *ctx);
    /* Microseconds since power-up, for StatusReport.uptime_us. */
    uint64_t (*uptime_us)(void *ctx);
    /* A table was committed to slot (for a log; main loop). */
    void (*on_table)(void *ctx, unsigned slot, const int16_t *data, const vt_table_info *info);
    /* A fault ramp started at half refresh period half_ticks (for a log; main loop). */
    void (*on_fault)(void *ctx, unsigned fault, int64_t half_ticks);
} vt_port;

#define VT_NO_BUF 0xFFu
#define VT_RAW_MAX_(a, b) ((a) > (b) ? (a) : (b))
/* Largest reply body: TableData with max_chunk samples, or Caps with a 64-byte name and the
 * extension block. */
#define VT_REPLY_BODY_MAX \
    VT_RAW_MAX_(5u + 2u * VT_MAX_CHUNK, VT_CAPS_FIXED + 1u + VT_NAME_MAX + VT_CAPS_EXT)
/* Largest unsolicited body: a full Telemetry frame (FaultReport and Nak are shorter). */
#define VT_ASYNC_BODY_MAX VT_RAW_MAX_(2u + VT_TELEMETRY_RECORD * VT_TELEMETRY_PER_FRAME, 32u)
#define VT_TX_RAW_MAX (VT_RAW_MAX_(VT_REPLY_BODY_MAX, VT_ASYNC_BODY_MAX) + 4u)

typedef struct vt_device {
    const vt_port *port;

    /* Tables: VT_SLOTS + 1 buffers; slot_buf maps a slot to its buffer. */
    int16_t buf[VT_SLOTS + 1][VT_MAX_TABLE];
    vt_table_info info[VT_SLOTS + 1];
    uint8_t slot_buf[VT_SLOTS];

    /* The upload in progress (main loop only). */
    uint8_t up_active, up_slot, up_buf;
    vt_table_info up_info;
    uint32_t up_filled_count;
    uint32_t up_filled[(VT_MAX_TABLE + 31) / 32];

    /* Shared with the refresh interrupt (main loop: under lock). Times are in half
     * refresh periods ("half-ticks"): refresh k happens at 2k, a request handled
     * between refresh k-1 and k at 2k-1. */
    uint8_t state, fault, slot;
    uint8_t signal; /* PLAYING/STOPPING a time signal (extension 1): by time, not position */
    uint64_t k0;    /* the signal's first refresh */
    uint16_t heartbeat_ms;
    int64_t heartbeat_u;
    uint16_t decimation;
    int64_t last_rx_u;
    uint64_t k; /* index of the next refresh */
    uint8_t ramp_on, ramp_fault;
    int64_t ramp_a, ramp_len; /* the gain falls from ramp_g0 at ramp_a to 0 at ramp_a + ramp_len */
    uint32_t ramp_g0;         /* Q31: 2^31 is a gain of 1 */
    uint64_t refreshes;
    uint32_t missed;
    int16_t last_output;
    int32_t last_pos;
    uint8_t fault_pending;
    int64_t fault_at_u;
    uint32_t telemetry_dropped;

    /* The refresh between vt_refresh() and vt_refresh_done(). */
    uint64_t cur_index;
    int32_t cur_pos;
    int16_t cur_out;
    uint8_t cur_rendering;
    uint8_t cur_ramped; /* rendered with a gain below 1 */

    /* Telemetry ring: the interrupt advances head, the main loop tail. */
    vt_telemetry_record ring[VT_TELEMETRY_RING];
    atomic_uint ring_head, ring_tail;

    /* Receiver (main loop only). */
    uint8_t rx[VT_MAX_ENCODED];
    size_t rx_len;
    uint8_t rx_overflow;
    uint32_t bad_frames;

    /* The last request (seq, type, body) and its encoded reply, for retransmissions. */
    uint8_t last_key[VT_MAX_ENCODED];
    size_t last_key_len;
    uint8_t have_last;
    uint8_t last_reply[VT_ENCODED_MAX(VT_TX_RAW_MAX) + 1u];
    size_t last_reply_len;

    /* Transmit scratch. */
    uint8_t raw[VT_TX_RAW_MAX];
    uint8_t tx[VT_ENCODED_MAX(VT_TX_RAW_MAX) + 1u];
    uint8_t dev_seq;
} vt_device;

/* Power-up state: no tables, idle, heartbeat off. */
void vt_init(vt_device *d, const vt_port *port);

/* Main loop: bytes from the host (any split; frames end at 0x00). */
void vt_rx(vt_device *d, const uint8_t *data, size_t n);

/* Main loop: the link went away (USB detach, TCP close): ramp to zero, fault LINK_LOST. */
void vt_link_lost(vt_device *d);

/* Main loop: send pending fault reports and telemetry. */
void vt_poll(vt_device *d);

/* Refresh interrupt, once per refresh: the output for hand position pos_nm. Returns 1
 * while rendering (PLAYING or STOPPING), 0 when the output is idle (0). */
int vt_refresh(vt_device *d, int32_t pos_nm, int16_t *out);

/* Refresh interrupt, after the output was written: its latency from reading the
 * position (ns), for the deadline count and telemetry. */
void vt_refresh_done(vt_device *d, uint32_t latency_ns);

/* Refresh interrupt or host loop: n refreshes that could not be rendered (a stall),
 * counted as refreshes and, while rendering, as missed deadlines. */
void vt_refresh_skip(vt_device *d, uint64_t n);

/* Whether the device renders or streams (a host build then wakes at every tick). */
int vt_active(const vt_device *d);

/* Convert BeginUpload.dx_um (binary64 bits) to the renderer's fixed point; 0 if not
 * finite, not positive or outside the supported range. */
int vt_dx_from_f64(uint64_t bits, uint64_t *dx_fx, uint8_t *dx_shift);

/* The interpolated height (section 5 of the protocol) of table h at position pos_nm as
 * an exact fraction num / den (den > 0). */
int64_t vt_sample(const int16_t *h, const vt_table_info *t, int32_t pos_nm, int64_t *den);

#endif /* VT_DEVICE_H */
