/*
 * vt_wire.h - constants of the vibrotex wire protocol, version 1 with extension 1
 * (docs/wire-protocol.md).
 *
 * The same numbers as experiment/display/framing.py and messages.py; the tests on the
 * host check the two sides against each other on the wire.
 */
#ifndef VT_WIRE_H
#define VT_WIRE_H

#define VT_PROTOCOL_VERSION 1u

/* Largest message body, and the largest encoded frame (delimiter excluded) a receiver
 * accepts: body + seq + type + crc16, plus one COBS code byte per 254, plus one. */
#define VT_MAX_BODY 2048u
#define VT_ENCODED_MAX(raw) ((raw) + (raw) / 254u + 1u)
#define VT_MAX_ENCODED (VT_MAX_BODY + 4u + (VT_MAX_BODY + 4u) / 254u + 2u) /* 2062 */

/* Host to device. */
enum {
    VT_HELLO = 0x01,
    VT_PING = 0x02,
    VT_BEGIN_UPLOAD = 0x03,
    VT_CHUNK = 0x04,
    VT_COMMIT = 0x05,
    VT_SELECT = 0x06,
    VT_PLAY = 0x07,
    VT_STOP = 0x08,
    VT_HEARTBEAT = 0x09,
    VT_GET_STATUS = 0x0A,
    VT_TELEMETRY_CONTROL = 0x0B,
    VT_CLEAR_FAULT = 0x0C,
    VT_READ_TABLE = 0x0D,
    VT_PLAY_SIGNAL = 0x0E /* extension 1 (section 8) */
};

/* Device to host. */
enum {
    VT_ACK = 0x80,
    VT_NAK = 0x81,
    VT_CAPS = 0x82,
    VT_STATUS_REPORT = 0x83,
    VT_TELEMETRY = 0x84,
    VT_FAULT_REPORT = 0x85,
    VT_TABLE_DATA = 0x86
};

/* Ack.status */
enum {
    VT_OK = 0,
    VT_BAD_SLOT = 1,
    VT_BAD_LENGTH = 2,
    VT_TOO_LARGE = 3,
    VT_CRC_MISMATCH = 4,
    VT_NO_TABLE = 5,
    VT_FAULT_ACTIVE = 6,
    VT_UNKNOWN_TYPE = 7,
    VT_BAD_STATE = 8,
    VT_BAD_VERSION = 9,
    VT_BAD_ARGUMENT = 10
};

/* StatusReport.state */
enum { VT_IDLE = 0, VT_PLAYING = 1, VT_STOPPING = 2, VT_FAULT = 3 };

/* fault */
enum {
    VT_FAULT_NONE = 0,
    VT_FAULT_HEARTBEAT = 1,
    VT_FAULT_TRAVEL = 2,
    VT_FAULT_INTERNAL = 3,
    VT_FAULT_LINK_LOST = 4
};

/* Nak.reason */
enum { VT_NAK_BAD_FRAME = 1, VT_NAK_UNKNOWN_TYPE = 2, VT_NAK_BAD_LENGTH = 3 };

#define VT_NO_SLOT 255u
#define VT_STATUS_BODY 33u
#define VT_TELEMETRY_RECORD 13u
#define VT_CAPS_FIXED 32u /* Caps body without name_len and name */
#define VT_NAME_MAX 64u
#define VT_CAPS_EXT 8u /* the extension block after name: features u32, signal_rate_hz u32 */

/* Feature bits of Hello.extensions and Caps.features (section 8). */
#define VT_FEATURE_TIME_SIGNAL (1u << 0)

#endif /* VT_WIRE_H */
