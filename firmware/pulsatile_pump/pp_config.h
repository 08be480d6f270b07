// Compile-time settings of the pulsatile_pump firmware (Arduino Mega 2560, 16 MHz).
// Override any of them with -D on the command line (make FOUR_QUADRANT=1) or by editing here
// before building in the Arduino IDE.
#pragma once
#include <stdint.h>

#define PP_PROTOCOL_VERSION 1
#define PP_FW_VERSION_MAJOR 1
#define PP_FW_VERSION_MINOR 1  // 1.1: chained play-once (PP_CAP_CHAIN)

// Four-quadrant option: a direction pin for an H-bridge. 0 = one quadrant (SSR, duty 0..1).
#ifndef PP_FOUR_QUADRANT
#define PP_FOUR_QUADRANT 0
#endif

// Samples per table buffer. Two buffers (playing + next) of int16: 2 * 1024 * 2 = 4096 bytes of
// the 8192-byte RAM. A longer table is refused with NACK TABLE_TOO_BIG (detail = capacity).
#ifndef PP_TABLE_CAPACITY
#define PP_TABLE_CAPACITY 1024
#endif

// Hard duty ceiling compiled into the firmware (q15: 32767 = full supply). Limits set by the
// host can only be tighter, so a compromised or buggy host cannot drive the pump harder than
// this. Set it to what the phantom can take, e.g. -DPP_DUTY_CEILING_Q15=24576 for 75 %.
#ifndef PP_DUTY_CEILING_Q15
#define PP_DUTY_CEILING_Q15 32767
#endif

// Pins (Arduino Mega numbering). PWM must be OC1A (pin 11): the PWM timer is the sample clock.
#define PP_PIN_PWM 11   // PB5 / OC1A -> SSR input (add a 10 k pull-down: pins float at reset)
#define PP_PIN_DIR 12   // PB6 -> H-bridge direction (four-quadrant build only)
#define PP_PIN_SYNC 13  // PB7 -> sync pulse at every period start (DAQ, camera, PIV trigger)

#define PP_BAUD 1000000UL

// Table rate = PWM frequency (one PWM period per sample, Timer1 fast PWM, TOP = ICR1,
// prescaler 1): TOP + 1 = F_CPU / rate. 250 Hz -> 64000 counts, 1 kHz -> 16000 counts
// (14 bits), 4 kHz -> 4000 counts (12 bits).
// The floor comes from the 16-bit ICR1: TOP = 16 MHz / rate - 1 <= 65535 needs rate >= 245 Hz
// (16e6 / 250 - 1 = 63999 fits; 16e6 / 4000 - 1 = 3999). Only rates dividing 16 MHz exactly are
// allowed, so the period is exact. pp_rate_ok() is that check for the SD-card file; SET_RATE
// (pp_link.cpp) makes the same one inline, and an EEPROM image only holds a rate it accepted.
#define PP_F_CPU_HZ 16000000UL
#define PP_DEFAULT_RATE_HZ 1000
#define PP_MIN_RATE_HZ 250
#define PP_MAX_RATE_HZ 4000
static_assert(PP_F_CPU_HZ / PP_MIN_RATE_HZ - 1 <= 65535UL, "PP_MIN_RATE_HZ: Timer1 TOP must fit 16 bits");
static_assert(PP_F_CPU_HZ / PP_MAX_RATE_HZ - 1 >= 255UL, "PP_MAX_RATE_HZ: keep at least 8 bits of duty");
static_assert(PP_F_CPU_HZ % PP_DEFAULT_RATE_HZ == 0, "PP_DEFAULT_RATE_HZ must divide 16 MHz");
#if defined(F_CPU)
static_assert(F_CPU == PP_F_CPU_HZ, "the rate arithmetic assumes the Mega's 16 MHz crystal");
#endif
static inline bool pp_rate_ok(uint32_t rate_hz) {
  return rate_hz >= PP_MIN_RATE_HZ && rate_hz <= PP_MAX_RATE_HZ && PP_F_CPU_HZ % rate_hz == 0 &&
         PP_F_CPU_HZ / rate_hz - 1 <= 65535UL;
}

#define PP_DEFAULT_HEARTBEAT_MS 500
#define PP_MIN_HEARTBEAT_MS 20
#define PP_SYNC_PULSE_SAMPLES 5  // sync pulse width in samples (5 ms at 1 kHz)

// Optional SD-card source: only where the IDE provides the SD library (not in Debian).
#if defined(__has_include)
#if __has_include(<SD.h>) && defined(PP_ENABLE_SD)
#define PP_HAVE_SD 1
#endif
#endif
#ifndef PP_HAVE_SD
#define PP_HAVE_SD 0
#endif
// SD card on the Mega's hardware SPI (50 MISO, 51 MOSI, 52 SCK); chip select configurable.
#ifndef PP_SD_CS_PIN
#define PP_SD_CS_PIN 53
#endif
