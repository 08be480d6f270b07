// Sample clock, table playback, limits and slew (see pp_player.h).
#include <Arduino.h>
#include <util/atomic.h>
#include "pp_player.h"
#include "pp_protocol.h"

int16_t pp_tables[2][PP_TABLE_CAPACITY];

#define SYNC_BIT _BV(PB7)
#define DIR_BIT _BV(PB6)
#define PWM_BIT _BV(PB5)

static volatile uint8_t s_mode = PP_MODE_STOP;
static volatile uint8_t s_play_sel = 0;          // buffer holding the periodic table
static volatile uint8_t s_once_active = 0;       // ONCE reads the other buffer
static volatile uint16_t s_play_len = 0, s_play_crc = 0;
static volatile uint16_t s_next_len = 0, s_next_crc = 0;
static volatile uint8_t s_next_pending = 0;
static volatile uint16_t s_once_len = 0, s_once_crc = 0;
static volatile uint8_t s_once_pending = 0;
static volatile uint8_t s_once_sel = 0;          // buffer the play-once (chunk) playing reads
// Chained play-once: the chunk playing promised a follower (s_chain_open); the follower, once
// committed, waits in the other buffer and takes over at the sample after the last one.
static volatile uint8_t s_chain_open = 0, s_chain_next_pending = 0, s_chain_next_open = 0;
static volatile uint8_t s_chain_cont = 0;        // next sample starts a follower: no boundary
static volatile uint16_t s_chain_next_len = 0, s_chain_next_crc = 0;
static volatile uint16_t s_chain_started = 0;    // chunks of this chain started
static volatile uint32_t s_chain_underrun_tick = 0;
// The run that reads a play-once's last sample writes it for the next PWM period; the STOP that
// follows must let that period play out (one run writing 0) before it disconnects the pin.
static volatile uint8_t s_once_tail = 0;
static volatile uint16_t s_idx = 0;
static volatile int16_t s_offset = 0, s_offset_next = 0;
static volatile uint8_t s_offset_pending = 0;
static volatile int16_t s_stream_target = 0;
static volatile int16_t s_applied = 0;
static volatile int16_t s_min = 0, s_max = PP_DUTY_CEILING_Q15;
static volatile uint32_t s_slew_per_s = 0;
static volatile uint32_t s_slew_step_q8 = 0;     // q15/256 per sample, 0 = unlimited
static uint16_t s_slew_acc_q8 = 0;               // fraction carried to the next sample
static volatile uint32_t s_period_index = 0;
static volatile uint32_t s_tick = 0;
static volatile uint8_t s_sync_set = 0, s_sync_left = 0;
static volatile uint8_t s_events = 0;
static volatile uint16_t s_swapped_crc = 0;
static volatile uint32_t s_swapped_index = 0;
static volatile uint16_t s_isr_max = 0;
static volatile uint8_t s_period_ready = 0;
static PPPeriodEvent s_period;
static uint16_t s_rate = PP_DEFAULT_RATE_HZ;
static uint16_t s_top = 15999;

// The slew limit in q15/256 per sample, so 1.0/s at 1 kHz (32.767 q15 per sample) is kept
// exactly on average instead of rounding the step to 32 or 33.
static inline void apply_target(int16_t target);

static void update_slew_step() {
  uint32_t step = (s_slew_per_s > 0xFFFFFFUL) ? 0 : (s_slew_per_s << 8) / s_rate;
  s_slew_step_q8 = (s_slew_per_s == 0 || step > (65535UL << 8)) ? 0 : (step ? step : 1);
  s_slew_acc_q8 = 0;
}

static inline void pwm_connect(bool on) {
  if (on) {
    TCCR1A |= _BV(COM1A1);
  } else {
    TCCR1A &= (uint8_t)~(_BV(COM1A1) | _BV(COM1A0));
    PORTB &= (uint8_t)~PWM_BIT;
  }
}

void player_init(uint16_t rate_hz) {
  // Safe state first: pin driven low, not connected to the timer.
  PORTB &= (uint8_t)~(PWM_BIT | SYNC_BIT | DIR_BIT);
  DDRB |= PWM_BIT | SYNC_BIT;
#if PP_FOUR_QUADRANT
  DDRB |= DIR_BIT;
#endif
  TIMSK1 = 0;
  TCCR1B = 0;
  TCCR1A = _BV(WGM11);                         // mode 14: fast PWM, TOP = ICR1
  s_rate = rate_hz;
  s_top = (uint16_t)(F_CPU / rate_hz - 1);
  ICR1 = s_top;
  OCR1A = 0;
  TCNT1 = 0;
  update_slew_step();
  TIFR1 = _BV(TOV1);
  TIMSK1 = _BV(TOIE1);
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS10);  // prescaler 1: 62.5 ns per count
}

bool player_set_rate(uint16_t rate_hz) {
  if (s_mode == PP_MODE_PERIODIC || s_mode == PP_MODE_ONCE) return false;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    s_rate = rate_hz;
    s_top = (uint16_t)(F_CPU / rate_hz - 1);
    if (OCR1A > s_top) OCR1A = s_top;
    ICR1 = s_top;
    TCNT1 = 0;
    update_slew_step();
    s_isr_max = 0;
  }
  return true;
}

uint16_t player_rate() { return s_rate; }
uint16_t player_top() { return s_top; }

void player_set_limits(int16_t min_q15, int16_t max_q15, uint32_t slew_q15_per_s) {
  // Clamp to the compiled-in ceiling whatever the caller (host frame, EEPROM image) asks.
  if (max_q15 > PP_DUTY_CEILING_Q15) max_q15 = PP_DUTY_CEILING_Q15;
  if (min_q15 < -PP_DUTY_CEILING_Q15) min_q15 = -PP_DUTY_CEILING_Q15;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    s_min = min_q15;
    s_max = max_q15;
    s_slew_per_s = slew_q15_per_s;
    update_slew_step();
  }
}

void player_get_limits(int16_t *mn, int16_t *mx, uint32_t *slew) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    *mn = s_min;
    *mx = s_max;
    *slew = s_slew_per_s;
  }
}

void player_stop() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    s_mode = PP_MODE_STOP;
    pwm_connect(false);
    OCR1A = 0;
    s_applied = 0;
    s_stream_target = 0;
    s_next_pending = 0;
    s_once_pending = 0;
    s_once_active = 0;
    s_chain_open = s_chain_next_pending = s_chain_cont = 0;
    s_once_tail = 0;
  }
}

void player_stream(int16_t duty_q15) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    s_stream_target = duty_q15;
    s_once_pending = 0;
    s_once_active = 0;
    s_chain_open = s_chain_next_pending = s_chain_cont = 0;
    s_next_pending = 0;
    s_mode = PP_MODE_STREAM;
    // Without a slew limit the register is written now (the timer still applies it at the
    // next BOTTOM), not at the next sample interrupt: half a sample less latency on average.
    // Not in the four-quadrant build, whose direction logic needs one writer per period.
#if !PP_FOUR_QUADRANT
    if (s_slew_step_q8 == 0) apply_target(duty_q15);
#endif
  }
}

void player_offset(int16_t offset_q15) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (s_mode == PP_MODE_PERIODIC) {
      s_offset_next = offset_q15;
      s_offset_pending = 1;
    } else {
      s_offset = offset_q15;
      s_offset_pending = 0;
    }
  }
}

uint8_t player_mode() { return s_mode; }
uint8_t player_upload_buffer() { return (uint8_t)(1 - s_play_sel); }
bool player_next_pending() { return s_next_pending; }

uint8_t player_begin_upload(uint8_t kind, uint8_t *buf, bool *follower) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    bool follows = PP_KIND_IS_FOLLOWER(kind);
    if (follows && !(s_once_active && s_chain_open)) return PP_BUSY_CHAIN_OVER;
    if (follows) {
      if (s_chain_next_pending) return 3;  // both buffers in use: wait for CHAIN_NEXT
      *buf = (uint8_t)(1 - s_once_sel);
      *follower = true;
      if (*buf == s_play_sel) {            // the follower overwrites the periodic table
        s_play_len = 0;
        s_play_crc = 0;
      }
      return 0;
    }
    if (s_once_pending || s_once_active) return 2;  // a new programme needs STOP first
    s_next_pending = 0;                    // the upload overwrites the spare buffer
    *buf = (uint8_t)(1 - s_play_sel);
    *follower = false;
  }
  return 0;
}

void player_arm_periodic(uint16_t n, uint16_t crc) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (s_mode == PP_MODE_PERIODIC) {
      s_next_len = n;
      s_next_crc = crc;
      s_next_pending = 1;                // swapped in by the ISR at the next boundary
    } else {
      s_play_sel = (uint8_t)(1 - s_play_sel);
      s_play_len = n;
      s_play_crc = crc;
      s_idx = 0;
      if (s_offset_pending) {
        s_offset = s_offset_next;
        s_offset_pending = 0;
      }
      s_mode = PP_MODE_PERIODIC;
    }
  }
}

bool player_arm_once(uint16_t n, uint16_t crc, uint8_t buf, bool open, bool follower) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (follower) {
      if (!(s_once_active && s_chain_open) || s_chain_next_pending) return false;  // underrun or stop
      s_chain_next_len = n;
      s_chain_next_crc = crc;
      s_chain_next_open = open;
      s_chain_next_pending = 1;          // takes over after the playing chunk's last sample
      return true;
    }
    s_once_sel = buf;
    s_once_len = n;
    s_once_crc = crc;
    s_chain_open = open;
    s_chain_next_pending = 0;
    s_chain_cont = 0;
    if (s_mode == PP_MODE_PERIODIC) {
      s_once_pending = 1;                // starts at the next boundary
    } else {
      s_once_active = 1;
      s_chain_started = 1;
      s_idx = 0;
      s_mode = PP_MODE_ONCE;
      s_events |= PP_EV_ONCE_STARTED;
    }
  }
  return true;
}

const int16_t *player_periodic_table(uint16_t *n, uint16_t *crc, int16_t *offset_q15) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    *n = s_play_len;
    *crc = s_play_crc;
    *offset_q15 = s_offset_pending ? s_offset_next : s_offset;
  }
  return pp_tables[s_play_sel];
}

void player_snapshot(PPSnapshot *s) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    s->mode = s_mode;
    s->flags = ((s_next_pending || s_chain_next_pending) ? PP_F_NEXT_PENDING : 0) |
               (s_offset_pending ? PP_F_OFFSET_PENDING : 0) | (s_once_pending ? PP_F_ONCE_PENDING : 0) |
               (s_chain_open ? PP_F_CHAIN_OPEN : 0);
    s->applied_q15 = s_applied;
    s->offset_q15 = s_offset;
    s->period_index = s_period_index;
    s->tick = s_tick;
    s->play_len = s_once_active ? s_once_len : s_play_len;
    s->play_crc = s_once_active ? s_once_crc : s_play_crc;
    s->sample_index = s_idx;
    s->isr_max_cycles = s_isr_max;
  }
}

bool player_take_period(PPPeriodEvent *e) {
  bool ready = false;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (s_period_ready) {
      *e = s_period;
      s_period_ready = 0;
      ready = true;
    }
  }
  return ready;
}

uint8_t player_take_events(uint16_t *swapped_crc, uint32_t *swapped_index) {
  uint8_t ev;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    ev = s_events;
    s_events = 0;
    *swapped_crc = s_swapped_crc;
    *swapped_index = s_swapped_index;
  }
  return ev;
}

void player_take_chain(uint16_t *crc, uint16_t *started, uint32_t *underrun_tick) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    *crc = s_once_crc;
    *started = s_chain_started;
    *underrun_tick = s_chain_underrun_tick;
  }
}

void player_reset_isr_max() { ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { s_isr_max = 0; } }

static inline int16_t sat_add(int16_t a, int16_t b) {
  int32_t v = (int32_t)a + b;
  if (v > 32767) return 32767;
  if (v < -32767) return -32767;
  return (int16_t)v;
}

// Limits, slew, then the duty register. Called from the ISR, or with interrupts off.
static inline void apply_target(int16_t target) {
  if (target > s_max) target = s_max;
  if (target < s_min) target = s_min;
  int16_t prev = s_applied;
  uint32_t step_q8 = s_slew_step_q8;
  if (step_q8) {
    uint32_t allow_q8 = step_q8 + s_slew_acc_q8;
    int32_t step = (int32_t)(allow_q8 >> 8);
    int32_t d = (int32_t)target - prev;
    if (d > step) {
      target = (int16_t)(prev + step);
      s_slew_acc_q8 = (uint16_t)(allow_q8 & 0xFF);
    } else if (d < -step) {
      target = (int16_t)(prev - step);
      s_slew_acc_q8 = (uint16_t)(allow_q8 & 0xFF);
    } else {
      s_slew_acc_q8 = 0;  // reached: no allowance is banked for later
    }
  }
#if PP_FOUR_QUADRANT
  // The direction pin changes only while the output is 0 (prev is the sample in effect now:
  // in this build only the ISR writes the duty). A reversal therefore passes through one
  // sample at 0, and the H-bridge never switches direction under load.
  if (target != 0 && prev != 0 && ((target < 0) != (prev < 0))) {
    target = 0;
  } else if (target != 0 && prev == 0) {
    if (target < 0) PORTB |= DIR_BIT; else PORTB &= (uint8_t)~DIR_BIT;
  }
#endif
  s_applied = target;
  uint16_t mag = (uint16_t)(target < 0 ? -target : target);
  OCR1A = (uint16_t)(((uint32_t)mag * (uint32_t)(s_top + 1)) >> 15);
  if (!(TCCR1A & _BV(COM1A1))) pwm_connect(true);
}

// One PWM period per sample. Entered just after BOTTOM: the OCR1A written by the previous
// run has just taken effect, so the sync edge that belongs to that sample is set first, then
// the next sample is computed and written.
ISR(TIMER1_OVF_vect) {
  if (s_sync_set) {
    PORTB |= SYNC_BIT;
    s_sync_set = 0;
    s_sync_left = PP_SYNC_PULSE_SAMPLES;
    s_period.micros_at_start = micros();
    s_period_ready = 1;
  } else if (s_sync_left && --s_sync_left == 0) {
    PORTB &= (uint8_t)~SYNC_BIT;
  }
  ++s_tick;

  int16_t target = 0;
  uint8_t mode = s_mode;
  if (mode == PP_MODE_PERIODIC || mode == PP_MODE_ONCE) {
    if (s_idx == 0 && s_chain_cont) {
      s_chain_cont = 0;  // a chained chunk continues the programme: no period, no sync pulse
    } else if (s_idx == 0) {  // period boundary: the only place a table, an offset or a programme changes
      if (mode == PP_MODE_PERIODIC && s_once_pending) {
        s_once_pending = 0;
        s_once_active = 1;
        s_chain_started = 1;
        mode = s_mode = PP_MODE_ONCE;
        s_events |= PP_EV_ONCE_STARTED;
      } else if (mode == PP_MODE_PERIODIC && s_next_pending) {
        s_play_sel = (uint8_t)(1 - s_play_sel);
        s_play_len = s_next_len;
        s_play_crc = s_next_crc;
        s_next_pending = 0;
        s_swapped_crc = s_play_crc;
        s_swapped_index = s_period_index + 1;
        s_events |= PP_EV_SWAPPED;
      }
      if (s_offset_pending) {
        s_offset = s_offset_next;
        s_offset_pending = 0;
      }
      ++s_period_index;
      s_sync_set = 1;
      s_period.index = s_period_index;
      s_period.tick = s_tick;
      s_period.mode = mode;
      s_period.offset = s_offset;
      s_period.table_crc = (mode == PP_MODE_ONCE) ? s_once_crc : s_play_crc;
    }
    if (mode == PP_MODE_ONCE) {
      target = pp_tables[s_once_sel][s_idx];
      if (++s_idx >= s_once_len) {
        s_idx = 0;
        if (s_chain_next_pending) {      // seamless: the follower's sample 0 is the next sample
          s_once_sel = (uint8_t)(1 - s_once_sel);
          s_once_len = s_chain_next_len;
          s_once_crc = s_chain_next_crc;
          s_chain_open = s_chain_next_open;
          s_chain_next_pending = 0;
          s_chain_cont = 1;
          ++s_chain_started;
          s_events |= PP_EV_CHAIN_NEXT;
        } else {
          s_once_active = 0;
          s_once_tail = 1;
          s_mode = PP_MODE_STOP;         // after the last sample the output is 0: nothing stale plays
          if (s_chain_open) {            // the host was late: underrun, the pump stops
            s_chain_open = 0;
            s_chain_underrun_tick = s_tick;
            s_events |= PP_EV_CHAIN_UNDERRUN;
          } else {
            s_events |= PP_EV_ONCE_DONE;
          }
        }
      }
    } else {
      target = sat_add(pp_tables[s_play_sel][s_idx], s_offset);
      if (++s_idx >= s_play_len) s_idx = 0;
    }
  } else if (mode == PP_MODE_STREAM) {
    target = s_stream_target;
  } else if (s_once_tail) {
    s_once_tail = 0;                     // the last sample plays now; 0 from the next period on
    OCR1A = 0;
  } else {
    pwm_connect(false);
    OCR1A = 0;
    s_applied = 0;
    uint16_t t = TCNT1;
    if (t > s_isr_max) s_isr_max = t;
    return;
  }

  apply_target(target);
  uint16_t t = TCNT1;
  if (t > s_isr_max) s_isr_max = t;
}
