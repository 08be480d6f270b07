// Message types, NACK reasons, modes and events of the serial protocol (firmware/PROTOCOL.md).
// The Python codec (pulsatile_pump.protocol) mirrors these numbers; test_vectors/ pins them.
#pragma once

// Host -> firmware requests. Each is answered by ACK, NACK or the reply named.
enum pp_host_type {
  PP_T_HELLO = 0x01,         // [proto u8] -> HELLO
  PP_T_STATUS_REQ = 0x02,    // [] -> STATUS (also the heartbeat)
  PP_T_SET_LIMITS = 0x10,    // [min i16][max i16][slew_q15_per_s u32][heartbeat_ms u16]
  PP_T_SET_RATE = 0x11,      // [rate_hz u16]  (only while stopped)
  PP_T_DUTY = 0x12,          // [duty q15 i16] -> streaming mode
  PP_T_OFFSET = 0x13,        // [offset q15 i16] from the next period boundary
  PP_T_TABLE_BEGIN = 0x20,   // [kind u8][n u16][crc u16]  kind: pp_table_kind
  PP_T_TABLE_CHUNK = 0x21,   // [first u16][q15 i16 x k], k <= 28
  PP_T_TABLE_COMMIT = 0x22,  // [] -> armed (periodic: swap at boundary; once: play)
  PP_T_STOP = 0x30,          // [] duty 0 at once, playback stopped
  PP_T_SAVE = 0x31,          // [autostart u8] playing table + offset + limits -> EEPROM
  PP_T_SET_AUTOSTART = 0x32, // [autostart u8]
  PP_T_TEST_HANG = 0x3E,     // [0xDE 0xAD] loop forever: the watchdog test
};

// Firmware -> host.
enum pp_dev_type {
  PP_T_ACK = 0x80,      // [ref_type u8]
  PP_T_NACK = 0x81,     // [ref_type u8][reason u8][detail u16]
  PP_T_HELLO_R = 0x82,  // see PROTOCOL.md
  PP_T_STATUS = 0x83,
  PP_T_PERIOD = 0x84,   // [index u32][micros u32][tick u32][table_crc u16][offset i16][mode u8]
  PP_T_EVENT = 0x85,    // [code u8][arg u16][arg2 u32]
};

enum pp_nack_reason {
  PP_R_BAD_CRC = 1,
  PP_R_BAD_COBS = 2,
  PP_R_TOO_SHORT = 3,
  PP_R_TOO_LONG = 4,
  PP_R_UNKNOWN_TYPE = 5,
  PP_R_BAD_LENGTH = 6,      // payload length wrong for the type (detail = expected)
  PP_R_OUT_OF_RANGE = 7,    // detail = field index
  PP_R_TABLE_TOO_BIG = 8,   // detail = capacity in samples
  PP_R_NO_UPLOAD = 9,
  PP_R_CHUNK_GAP = 10,      // detail = next expected sample
  PP_R_INCOMPLETE = 11,     // detail = samples received
  PP_R_TABLE_CRC = 12,      // detail = crc computed by the firmware
  PP_R_BUSY = 13,           // detail = what is busy (1 EEPROM save, 2 play-once, 3 chain's next chunk armed)
  PP_R_NO_TABLE = 14,
  PP_R_BAD_VERSION = 15,    // detail = firmware protocol version
  PP_R_NOT_STOPPED = 16,
  PP_R_RX_OVERFLOW = 17,    // serial buffer overflowed, bytes were lost
  PP_R_CHAIN_OVER = 18,     // a follower chunk after the chain ended (underrun, STOP); detail = chunks played
};

enum pp_mode { PP_MODE_STOP = 0, PP_MODE_STREAM = 1, PP_MODE_PERIODIC = 2, PP_MODE_ONCE = 3 };

// A chained play-once (firmware 1.1): CHAIN_FIRST opens it (a follower will come), each
// follower is uploaded while the chunk before plays and says whether another follows
// (CHAIN_MORE) or it ends the programme (CHAIN_LAST). A follower is refused once the chain is
// over (underrun, STOP), so a late host can never start the middle of a programme.
enum pp_table_kind {
  PP_KIND_PERIODIC = 0,
  PP_KIND_ONCE = 1,
  PP_KIND_CHAIN_FIRST = 2,
  PP_KIND_CHAIN_MORE = 3,
  PP_KIND_CHAIN_LAST = 4,
};
#define PP_KIND_IS_FOLLOWER(k) ((k) == PP_KIND_CHAIN_MORE || (k) == PP_KIND_CHAIN_LAST)
#define PP_BUSY_CHAIN_OVER 0xFF  // player_begin_upload: a follower, but no chain plays

enum pp_event {
  PP_E_HEARTBEAT_TIMEOUT = 1,  // streaming duty dropped to 0
  PP_E_ONCE_DONE = 2,
  PP_E_SAVE_DONE = 3,          // arg = bytes written
  PP_E_TABLE_SWAPPED = 4,      // arg = crc of the table now playing, arg2 = period index
  PP_E_ONCE_STARTED = 5,
  PP_E_SAVE_FAILED = 6,
  PP_E_CHAIN_NEXT = 7,         // the next chunk took over seamlessly: arg = its crc, arg2 = chunks started
  PP_E_CHAIN_UNDERRUN = 8,     // a chunk ended, none armed: duty 0 (STOP); arg = chunks played, arg2 = tick
};

// STATUS flags
#define PP_F_HB_TRIPPED 0x01
#define PP_F_SAVING 0x02
#define PP_F_NEXT_PENDING 0x04
#define PP_F_OFFSET_PENDING 0x08
#define PP_F_AUTOSTARTED 0x10
#define PP_F_ONCE_PENDING 0x20
#define PP_F_CHAIN_OPEN 0x40      // chained play-once: the chunk playing waits for a follower

// HELLO capability bits
#define PP_CAP_FOUR_QUADRANT 0x01
#define PP_CAP_SD 0x02
#define PP_CAP_EEPROM 0x04
#define PP_CAP_CHAIN 0x08          // chained play-once (TABLE_BEGIN kinds 2-4)
