// Request handling of the serial protocol (PROTOCOL.md). Every valid host frame is a heartbeat;
// every request is answered exactly once (ACK, NACK or its reply), and a frame identical to the
// previous one (a retransmission after a lost answer) gets the same answer again, unapplied.
#include <Arduino.h>
#include <avr/wdt.h>
#include "pp_codec.h"
#include "pp_config.h"
#include "pp_link.h"
#include "pp_player.h"
#include "pp_protocol.h"
#include "pp_storage.h"

static uint8_t s_rx[PP_MAX_ENCODED];
static uint8_t s_rx_len = 0;
static bool s_rx_overflow = false;
static uint8_t s_last_reply[PP_MAX_ENCODED + 1];
static uint8_t s_last_reply_len = 0;
static uint16_t s_last_rx_crc = 0;
static uint8_t s_last_rx_len = 0;
static uint8_t s_tx_seq = 0;
static uint32_t s_last_host_ms = 0;
static uint16_t s_heartbeat_ms = PP_DEFAULT_HEARTBEAT_MS;
static bool s_hb_tripped = false;
static bool s_autostarted = false;
static uint8_t s_sd_status = 0;  // pp_sd_status; 1 = playing PUMP.TBL
static uint8_t s_reset_flags = 0;
static uint16_t s_bad_crc = 0, s_bad_frame = 0, s_nacks_dropped = 0;

// Upload in progress
static bool s_up_active = false;
static uint8_t s_up_kind = 0;
static uint16_t s_up_n = 0, s_up_crc = 0, s_up_received = 0;
static uint8_t s_up_buf = 0;          // fixed at TABLE_BEGIN: the playing chunk may end meanwhile
static bool s_up_follower = false;    // the next chunk of the chained play-once playing

static void send_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t n, bool is_reply) {
  uint8_t out[PP_MAX_ENCODED + 1];
  uint8_t m = (uint8_t)pp_frame_build(type, seq, payload, n, out);
  Serial.write(out, m);  // may wait for room: at most one 64-byte frame, ~0.7 ms at 1 Mbaud
  if (is_reply) {
    for (uint8_t i = 0; i < m; ++i) s_last_reply[i] = out[i];
    s_last_reply_len = m;
  }
}

static void ack(uint8_t type, uint8_t seq) { send_frame(PP_T_ACK, seq, &type, 1, true); }

static void nack(uint8_t type, uint8_t seq, uint8_t reason, uint16_t detail) {
  uint8_t p[4] = {type, reason, 0, 0};
  pp_put_u16(p + 2, detail);
  send_frame(PP_T_NACK, seq, p, 4, true);
}

// NACK of a frame that could not be read. Skipped (and counted) while more input waits or the
// transmit buffer is full: building a NACK costs ~100 us, more than a short frame takes on the
// wire at 1 Mbaud, so answering every piece of a garbage flood would fall behind until the
// 64-byte receive buffer overflows and bytes are lost. Reading comes first.
static void nack_garbled(uint8_t seq, uint8_t reason, uint16_t detail) {
  if (Serial.available() > 8 || Serial.availableForWrite() < 12) {
    ++s_nacks_dropped;
    return;
  }
  uint8_t p[4] = {0xFF, reason, 0, 0};
  pp_put_u16(p + 2, detail);
  send_frame(PP_T_NACK, seq, p, 4, false);
}

static void send_event(uint8_t code, uint16_t arg, uint32_t arg2) {
  uint8_t p[7];
  p[0] = code;
  pp_put_u16(p + 1, arg);
  pp_put_u32(p + 3, arg2);
  send_frame(PP_T_EVENT, s_tx_seq++, p, 7, false);
}

void link_send_hello(uint8_t seq) {
  uint8_t p[16];
  p[0] = PP_PROTOCOL_VERSION;
  p[1] = PP_FW_VERSION_MAJOR;
  p[2] = PP_FW_VERSION_MINOR;
  p[3] = (PP_FOUR_QUADRANT ? PP_CAP_FOUR_QUADRANT : 0) | (PP_HAVE_SD ? PP_CAP_SD : 0) | PP_CAP_EEPROM | PP_CAP_CHAIN;
  pp_put_u16(p + 4, PP_TABLE_CAPACITY);
  pp_put_u16(p + 6, PP_EE_CAPACITY);
  pp_put_u16(p + 8, player_rate());
  pp_put_u16(p + 10, player_top());
  p[12] = s_reset_flags;
  p[13] = player_mode();
#if PP_HAVE_SD
  p[14] = s_autostarted ? 1 : (s_sd_status == 1 ? 2 : 0);  // 1 EEPROM, 2 SD card
  p[15] = s_sd_status;
#else
  p[14] = s_autostarted ? 1 : 0;
  p[15] = 0;
#endif
  send_frame(PP_T_HELLO_R, seq, p, 16, true);
}

static void send_status(uint8_t seq) {
  PPSnapshot s;
  player_snapshot(&s);
  uint8_t flags = s.flags | (s_hb_tripped ? PP_F_HB_TRIPPED : 0) | (storage_saving() ? PP_F_SAVING : 0) |
                  (s_autostarted ? PP_F_AUTOSTARTED : 0);
  uint8_t p[32];
  p[0] = s.mode;
  p[1] = flags;
  pp_put_u16(p + 2, (uint16_t)s.applied_q15);
  pp_put_u16(p + 4, (uint16_t)s.offset_q15);
  pp_put_u32(p + 6, s.period_index);
  pp_put_u32(p + 10, s.tick);
  pp_put_u32(p + 14, micros());
  pp_put_u16(p + 18, s.play_len);
  pp_put_u16(p + 20, s.play_crc);
  pp_put_u16(p + 22, s.sample_index);
  pp_put_u16(p + 24, s.isr_max_cycles);
  pp_put_u16(p + 26, s_bad_crc);
  pp_put_u16(p + 28, s_bad_frame);
  pp_put_u16(p + 30, s_nacks_dropped);
  send_frame(PP_T_STATUS, seq, p, 32, true);
}

static uint16_t chain_started() {
  uint16_t crc, started;
  uint32_t tick;
  player_take_chain(&crc, &started, &tick);
  return started;
}

static int16_t q15_at(const uint8_t *p) { return (int16_t)pp_get_u16(p); }

static bool duty_ok(int16_t v) {
  if (v > PP_DUTY_CEILING_Q15) return false;  // never beyond the compiled-in ceiling
#if PP_FOUR_QUADRANT
  return v >= -PP_DUTY_CEILING_Q15;
#else
  return v >= 0;
#endif
}

static void handle(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t n) {
  switch (type) {
    case PP_T_HELLO:
      if (n != 1) return nack(type, seq, PP_R_BAD_LENGTH, 1);
      if (p[0] != PP_PROTOCOL_VERSION) return nack(type, seq, PP_R_BAD_VERSION, PP_PROTOCOL_VERSION);
      return link_send_hello(seq);
    case PP_T_STATUS_REQ:
      if (n != 0) return nack(type, seq, PP_R_BAD_LENGTH, 0);
      return send_status(seq);
    case PP_T_SET_LIMITS: {
      if (n != 10) return nack(type, seq, PP_R_BAD_LENGTH, 10);
      int16_t mn = q15_at(p), mx = q15_at(p + 2);
      uint32_t slew = pp_get_u32(p + 4);
      uint16_t hb = pp_get_u16(p + 8);
      if (!duty_ok(mn) || mn > mx) return nack(type, seq, PP_R_OUT_OF_RANGE, 0);
      if (!duty_ok(mx)) return nack(type, seq, PP_R_OUT_OF_RANGE, 1);
      if (hb < PP_MIN_HEARTBEAT_MS) return nack(type, seq, PP_R_OUT_OF_RANGE, 3);
      player_set_limits(mn, mx, slew);
      s_heartbeat_ms = hb;
      return ack(type, seq);
    }
    case PP_T_SET_RATE: {
      if (n != 2) return nack(type, seq, PP_R_BAD_LENGTH, 2);
      uint16_t r = pp_get_u16(p);
      if (r < PP_MIN_RATE_HZ || r > PP_MAX_RATE_HZ || F_CPU % r) return nack(type, seq, PP_R_OUT_OF_RANGE, 0);
      if (r == player_rate()) return ack(type, seq);
      if (!player_set_rate(r)) return nack(type, seq, PP_R_NOT_STOPPED, player_mode());
      return ack(type, seq);
    }
    case PP_T_DUTY: {
      if (n != 2) return nack(type, seq, PP_R_BAD_LENGTH, 2);
      int16_t v = q15_at(p);
      if (!duty_ok(v)) return nack(type, seq, PP_R_OUT_OF_RANGE, 0);
      s_hb_tripped = false;
      player_stream(v);
      return ack(type, seq);
    }
    case PP_T_OFFSET: {
      if (n != 2) return nack(type, seq, PP_R_BAD_LENGTH, 2);
      int16_t v = q15_at(p);
      if (v < -32767) return nack(type, seq, PP_R_OUT_OF_RANGE, 0);
      player_offset(v);
      return ack(type, seq);
    }
    case PP_T_TABLE_BEGIN: {
      if (n != 5) return nack(type, seq, PP_R_BAD_LENGTH, 5);
      uint8_t kind = p[0];
      uint16_t len = pp_get_u16(p + 1);
      if (kind > PP_KIND_CHAIN_LAST) return nack(type, seq, PP_R_OUT_OF_RANGE, 0);
      if (len == 0) return nack(type, seq, PP_R_OUT_OF_RANGE, 1);
      if (len > PP_TABLE_CAPACITY) return nack(type, seq, PP_R_TABLE_TOO_BIG, PP_TABLE_CAPACITY);
      if (storage_saving()) return nack(type, seq, PP_R_BUSY, 1);
      s_up_active = false;
      uint8_t busy = player_begin_upload(kind, &s_up_buf, &s_up_follower);
      if (busy == PP_BUSY_CHAIN_OVER) return nack(type, seq, PP_R_CHAIN_OVER, chain_started());
      if (busy) return nack(type, seq, PP_R_BUSY, busy);
      s_up_active = true;
      s_up_kind = kind;
      s_up_n = len;
      s_up_crc = pp_get_u16(p + 3);
      s_up_received = 0;
      return ack(type, seq);
    }
    case PP_T_TABLE_CHUNK: {
      if (!s_up_active) return nack(type, seq, PP_R_NO_UPLOAD, 0);
      if (n < 4 || (n & 1)) return nack(type, seq, PP_R_BAD_LENGTH, 4);
      uint16_t first = pp_get_u16(p);
      uint16_t k = (uint16_t)((n - 2) / 2);
      if (first > s_up_received) return nack(type, seq, PP_R_CHUNK_GAP, s_up_received);
      if ((uint32_t)first + k > s_up_n) return nack(type, seq, PP_R_OUT_OF_RANGE, 0);
      int16_t *dst = pp_tables[s_up_buf];
      for (uint16_t i = 0; i < k; ++i) dst[first + i] = q15_at(p + 2 + 2 * i);
      if (first + k > s_up_received) s_up_received = first + k;
      return ack(type, seq);
    }
    case PP_T_TABLE_COMMIT: {
      if (n != 0) return nack(type, seq, PP_R_BAD_LENGTH, 0);
      if (!s_up_active) return nack(type, seq, PP_R_NO_UPLOAD, 0);
      if (s_up_received != s_up_n) return nack(type, seq, PP_R_INCOMPLETE, s_up_received);
      uint16_t crc = pp_crc16((const uint8_t *)pp_tables[s_up_buf], 2 * s_up_n, 0xFFFF);
      s_up_active = false;
      if (crc != s_up_crc) return nack(type, seq, PP_R_TABLE_CRC, crc);
      if (s_up_kind == PP_KIND_PERIODIC) {
        player_arm_periodic(s_up_n, crc);
      } else {
        bool open = s_up_kind == PP_KIND_CHAIN_FIRST || s_up_kind == PP_KIND_CHAIN_MORE;
        if (!player_arm_once(s_up_n, crc, s_up_buf, open, s_up_follower)) {
          return nack(type, seq, PP_R_CHAIN_OVER, chain_started());  // underrun or stop meanwhile
        }
      }
      s_hb_tripped = false;
      return ack(type, seq);
    }
    case PP_T_STOP:
      if (n != 0) return nack(type, seq, PP_R_BAD_LENGTH, 0);
      player_stop();
      s_up_active = false;
      return ack(type, seq);
    case PP_T_SAVE: {
      if (n != 1) return nack(type, seq, PP_R_BAD_LENGTH, 1);
      uint16_t len, crc;
      int16_t off;
      player_periodic_table(&len, &crc, &off);
      if (len == 0) return nack(type, seq, PP_R_NO_TABLE, 0);
      if (len > PP_EE_CAPACITY) return nack(type, seq, PP_R_TABLE_TOO_BIG, PP_EE_CAPACITY);
      if (s_up_active || !storage_begin_save(p[0] != 0)) return nack(type, seq, PP_R_BUSY, 1);
      return ack(type, seq);
    }
    case PP_T_SET_AUTOSTART:
      if (n != 1) return nack(type, seq, PP_R_BAD_LENGTH, 1);
      if (!storage_set_autostart(p[0] != 0)) return nack(type, seq, PP_R_NO_TABLE, 0);
      return ack(type, seq);
    case PP_T_TEST_HANG:
      if (n != 2 || p[0] != 0xDE || p[1] != 0xAD) return nack(type, seq, PP_R_BAD_LENGTH, 2);
      ack(type, seq);
      Serial.flush();
      for (;;) {
      }  // the watchdog resets the chip; it starts again with duty 0
    default:
      return nack(type, seq, PP_R_UNKNOWN_TYPE, type);
  }
}

static void on_block() {
  size_t n = 0;
  uint8_t raw_len = s_rx_len;
  if (s_rx_overflow) {
    s_rx_overflow = false;
    ++s_bad_frame;
    return nack_garbled(0xFF, PP_R_TOO_LONG, PP_MAX_ENCODED);
  }
  int r = pp_frame_check(s_rx, raw_len, &n);
  if (r == PP_DECODE_EMPTY) return;
  uint8_t seq = raw_len >= 3 ? s_rx[1] : 0xFF;
  if (r == PP_DECODE_BAD_CRC) {
    ++s_bad_crc;
    return nack_garbled(seq, PP_R_BAD_CRC, 0);
  }
  if (r != PP_DECODE_OK) {
    ++s_bad_frame;
    return nack_garbled(0xFF, r == PP_DECODE_BAD_COBS ? PP_R_BAD_COBS : PP_R_TOO_SHORT, 0);
  }
  s_last_host_ms = millis();
  uint16_t crc = pp_get_u16(s_rx + n + 2);
  if (s_last_reply_len && crc == s_last_rx_crc && n == s_last_rx_len) {
    Serial.write(s_last_reply, s_last_reply_len);  // retransmission: same answer, not re-applied
    return;
  }
  s_last_rx_crc = crc;
  s_last_rx_len = (uint8_t)n;
  handle(s_rx[0], s_rx[1], s_rx + 2, (uint8_t)n);
}

void link_begin(uint8_t reset_flags) {
  s_reset_flags = reset_flags;
  Serial.begin(PP_BAUD);
  s_last_host_ms = millis();
}

void link_mark_autostarted() { s_autostarted = true; }
void link_set_sd_status(uint8_t status) { s_sd_status = status; }

void link_poll() {
  int c;
  uint8_t budget = 80;  // bounded so events and the watchdog are served under a flood
  while (budget-- && (c = Serial.read()) >= 0) {
    if (c == 0) {
      on_block();
      s_rx_len = 0;
    } else if (s_rx_len < PP_MAX_ENCODED) {
      s_rx[s_rx_len++] = (uint8_t)c;
    } else {
      s_rx_overflow = true;  // dropped until the next delimiter, then NACK TOO_LONG
    }
  }
}

void link_send_events() {
  PPPeriodEvent e;
  if (player_take_period(&e)) {
    uint8_t p[17];
    pp_put_u32(p, e.index);
    pp_put_u32(p + 4, e.micros_at_start);
    pp_put_u32(p + 8, e.tick);
    pp_put_u16(p + 12, e.table_crc);
    pp_put_u16(p + 14, (uint16_t)e.offset);
    p[16] = e.mode;
    send_frame(PP_T_PERIOD, s_tx_seq++, p, 17, false);
  }
  uint16_t crc;
  uint32_t idx;
  uint8_t ev = player_take_events(&crc, &idx);
  if (ev & PP_EV_SWAPPED) send_event(PP_E_TABLE_SWAPPED, crc, idx);
  if (ev & PP_EV_ONCE_STARTED) send_event(PP_E_ONCE_STARTED, 0, 0);
  if (ev & (PP_EV_CHAIN_NEXT | PP_EV_CHAIN_UNDERRUN)) {
    uint16_t chain_crc, started;
    uint32_t underrun_tick;
    player_take_chain(&chain_crc, &started, &underrun_tick);
    if (ev & PP_EV_CHAIN_NEXT) send_event(PP_E_CHAIN_NEXT, chain_crc, started);
    if (ev & PP_EV_CHAIN_UNDERRUN) send_event(PP_E_CHAIN_UNDERRUN, started, underrun_tick);
  }
  if (ev & PP_EV_ONCE_DONE) send_event(PP_E_ONCE_DONE, 0, 0);
  uint16_t written = 0;
  int8_t s = storage_poll(&written);
  if (s > 0) send_event(PP_E_SAVE_DONE, written, 0);
  if (s < 0) send_event(PP_E_SAVE_FAILED, written, 0);
}

void link_check_heartbeat() {
  if (player_mode() != PP_MODE_STREAM) return;
  if ((uint32_t)(millis() - s_last_host_ms) > s_heartbeat_ms) {
    player_stop();
    s_hb_tripped = true;
    send_event(PP_E_HEARTBEAT_TIMEOUT, s_heartbeat_ms, millis() - s_last_host_ms);
  }
}
