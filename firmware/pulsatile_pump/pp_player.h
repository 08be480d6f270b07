// Hardware-timed duty output: Timer1 fast PWM on OC1A (pin 11) whose period is the sample
// clock. The overflow interrupt computes the next sample and writes OCR1A, which the timer
// double-buffers and applies exactly at the next BOTTOM: sample timing is set by the crystal,
// not by interrupt latency (a serial interrupt delaying the ISR by a few us changes nothing).
#pragma once
#include <stdint.h>
#include "pp_config.h"

extern int16_t pp_tables[2][PP_TABLE_CAPACITY];  // q15 duty samples (32767 = full duty)

struct PPPeriodEvent {
  uint32_t index;
  uint32_t micros_at_start;
  uint32_t tick;
  uint16_t table_crc;
  int16_t offset;
  uint8_t mode;
};

struct PPSnapshot {
  uint8_t mode;
  uint8_t flags;
  int16_t applied_q15;
  int16_t offset_q15;
  uint32_t period_index;
  uint32_t tick;
  uint16_t play_len;
  uint16_t play_crc;
  uint16_t sample_index;
  uint16_t isr_max_cycles;
};

// Events raised by the ISR for loop() to report (bit mask).
#define PP_EV_SWAPPED 0x01
#define PP_EV_ONCE_DONE 0x02
#define PP_EV_ONCE_STARTED 0x04
#define PP_EV_CHAIN_NEXT 0x08
#define PP_EV_CHAIN_UNDERRUN 0x10

void player_init(uint16_t rate_hz);
bool player_set_rate(uint16_t rate_hz);  // false unless stopped or streaming; callers check pp_rate_ok
uint16_t player_rate();
uint16_t player_top();
void player_set_limits(int16_t min_q15, int16_t max_q15, uint32_t slew_q15_per_s);
void player_get_limits(int16_t *min_q15, int16_t *max_q15, uint32_t *slew_q15_per_s);
void player_stop();                 // duty 0 at once: OC1A disconnected, pin driven low
void player_stream(int16_t duty_q15);
void player_offset(int16_t offset_q15);
uint8_t player_mode();
uint8_t player_upload_buffer();     // the buffer not being played (periodic tables, EEPROM, SD)
// Where a host upload of `kind` goes: 0 and its buffer (follower: the next chunk of the chained
// play-once now playing), or the NACK BUSY detail (2 a play-once holds the buffers, 3 the
// chain's next chunk is already armed). A periodic upload cancels a pending table swap.
uint8_t player_begin_upload(uint8_t kind, uint8_t *buf, bool *follower);
bool player_next_pending();
void player_arm_periodic(uint16_t n, uint16_t crc);  // table in player_upload_buffer()
// A play-once table (or chunk) in `buf`; open: a follower chunk will come (kind CHAIN). A
// follower is armed to take over at the playing chunk's end; false when that chain is over.
bool player_arm_once(uint16_t n, uint16_t crc, uint8_t buf, bool open, bool follower);
void player_take_chain(uint16_t *crc, uint16_t *started, uint32_t *underrun_tick);
const int16_t *player_periodic_table(uint16_t *n, uint16_t *crc, int16_t *offset_q15);
void player_snapshot(PPSnapshot *s);
bool player_take_period(PPPeriodEvent *e);
uint8_t player_take_events(uint16_t *swapped_crc, uint32_t *swapped_index);
void player_reset_isr_max();
