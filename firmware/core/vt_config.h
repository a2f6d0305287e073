/*
 * vt_config.h - compile-time capabilities of the vibrotex device core.
 *
 * Every buffer of the core is sized from these constants; nothing is allocated at run
 * time. What they are is what the device reports in Caps (docs/wire-protocol.md,
 * section 3), so a host never uploads more than fits. Override any of them with -D on
 * the compiler's command line (a board's CMakeLists.txt or firmware/Makefile).
 *
 * RAM of the tables: (VT_SLOTS + 1) * VT_MAX_TABLE * 2 bytes: one buffer per slot plus
 * one for the upload in progress, so that Commit swaps a finished table in at once,
 * also while it plays. The defaults (8 slots of 8192 samples: 10.24 mm of texture at the
 * 1.25 um that vibrotex chooses for 10-200 mm/s and a 1 kHz band) take 144 KiB and fit
 * an RP2040 (264 KiB SRAM) with room for the USB stack.
 */
#ifndef VT_CONFIG_H
#define VT_CONFIG_H

#include "vt_wire.h"

/* Table slots (Caps.slots, 1..254). */
#ifndef VT_SLOTS
#define VT_SLOTS 8
#endif

/* Samples per slot (Caps.max_table). */
#ifndef VT_MAX_TABLE
#define VT_MAX_TABLE 8192
#endif

/* Samples per Chunk and per ReadTable (Caps.max_chunk, <= 1021 so a Chunk fits a frame). */
#ifndef VT_MAX_CHUNK
#define VT_MAX_CHUNK 512
#endif

/* Refresh rate in Hz (Caps.refresh_hz): the seed paper's 3.0 kHz. It must be a multiple
 * of 500 Hz so that every duration in ms is a whole number of half refresh periods, the
 * core's unit of time (vt_device.c). */
#ifndef VT_REFRESH_HZ
#define VT_REFRESH_HZ 3000
#endif

/* Wire-protocol extension 1, the time-signal mode (docs/wire-protocol.md, section 8): on
 * unless -DVT_NO_TIME_SIGNAL, which builds a device of version 1 without extensions (it
 * answers the 8-byte Hello with BAD_LENGTH and PlaySignal with UNKNOWN_TYPE). */
#ifdef VT_NO_TIME_SIGNAL
#define VT_FEATURES 0u
#else
#define VT_FEATURES VT_FEATURE_TIME_SIGNAL
#endif

/* The rate at which a signal plays (Caps.signal_rate_hz): one sample every
 * VT_REFRESH_HZ / VT_SIGNAL_RATE_HZ refreshes, a whole number. */
#ifndef VT_SIGNAL_RATE_HZ
#define VT_SIGNAL_RATE_HZ VT_REFRESH_HZ
#endif

/* Resolution of the output stage (Caps.dac_bits). */
#ifndef VT_DAC_BITS
#define VT_DAC_BITS 16
#endif

/* Length of the linear guide in um (Caps.travel_um). */
#ifndef VT_TRAVEL_UM
#define VT_TRAVEL_UM 80000
#endif

/* The latency from reading the position to the output that the device guarantees
 * (Caps.deadline_us); a later output is a missed deadline. */
#ifndef VT_DEADLINE_US
#define VT_DEADLINE_US 1000
#endif

/* Telemetry records buffered between the refresh interrupt and the main loop (a power
 * of two). At 3 kHz and decimation 1, 256 records are 85 ms of slack. */
#ifndef VT_TELEMETRY_RING
#define VT_TELEMETRY_RING 256
#endif

/* Records per Telemetry frame (13 bytes each). */
#ifndef VT_TELEMETRY_PER_FRAME
#define VT_TELEMETRY_PER_FRAME 64
#endif

/* Caps.name (UTF-8, at most 64 bytes). */
#ifndef VT_NAME
#define VT_NAME "vibrotex-device"
#endif

#if VT_SLOTS < 1 || VT_SLOTS > 254
#error "VT_SLOTS must be in 1..254 (255 means 'no slot' on the wire)"
#endif
#if VT_MAX_TABLE < 1 || VT_MAX_TABLE > (1L << 24)
#error "VT_MAX_TABLE must be in 1..2^24"
#endif
#if VT_MAX_CHUNK < 1 || VT_MAX_CHUNK > 1021
#error "VT_MAX_CHUNK must be in 1..1021"
#endif
#if VT_REFRESH_HZ < 500 || VT_REFRESH_HZ > 100000 || VT_REFRESH_HZ % 500 != 0
#error "VT_REFRESH_HZ must be a multiple of 500 in 500..100000"
#endif
#if VT_SIGNAL_RATE_HZ < 1 || VT_SIGNAL_RATE_HZ > VT_REFRESH_HZ || \
    VT_REFRESH_HZ % VT_SIGNAL_RATE_HZ != 0
#error "VT_SIGNAL_RATE_HZ must divide VT_REFRESH_HZ (a whole number of refreshes per sample)"
#endif
#if VT_DAC_BITS < 1 || VT_DAC_BITS > 32
#error "VT_DAC_BITS must be in 1..32"
#endif
#if VT_DEADLINE_US < 1 || VT_DEADLINE_US > 1000000
#error "VT_DEADLINE_US must be in 1..1000000"
#endif
#if VT_TELEMETRY_RING < 2 || (VT_TELEMETRY_RING & (VT_TELEMETRY_RING - 1)) != 0
#error "VT_TELEMETRY_RING must be a power of two"
#endif
#if VT_TELEMETRY_PER_FRAME < 1 || VT_TELEMETRY_PER_FRAME > 157
#error "VT_TELEMETRY_PER_FRAME must be in 1..157 (a frame body holds 2048 bytes)"
#endif

#endif /* VT_CONFIG_H */
