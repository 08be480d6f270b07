/*
 * pp_harness: runs the real pulsatile_pump ELF in simavr (ATmega2560, 16 MHz), bridges UART0
 * to a pseudo-terminal of its own and logs the PWM output with simulated timestamps.
 *
 * Why our own bridge: simavr's uart_pty part stalls once ~512 bytes wait unanswered. Here the
 * pty master is non-blocking and a byte is fed to the UART only while the AVR's input FIFO
 * has room (UART_IRQ_OUT_XON/XOFF), so nothing is lost and nothing blocks.
 *
 * Log lines (one event each, time in CPU cycles since the harness started, 16 cycles = 1 us):
 *   START <cycle> <elf>                         harness started the MCU
 *   RESET <cycle> <cause>                       watchdog | external (SIGUSR1)
 *   CRASH <cycle> <state>                       simavr stopped the core; it is reset
 *   JUMP0 <cycle> from=<pc>                     execution reached address 0 without a reset
 *   OUT <cycle> <ocr> <top> <connected> <level> effective duty: ocr/top while connected,
 *                                               else the pin level (0/1); OCR1A changes take
 *                                               effect at the timer's BOTTOM (TOV1), as on the chip
 *   OCRW <cycle> <ocr>                          OCR1A written (seen within 16 instructions)
 *   PIN <cycle> <name> <level>                  SYNC (PB7, pin 13), DIR (PB6, pin 12)
 *   RX <cycle>                                  a frame delimiter was handed to the UART
 *   TX <cycle>                                  the firmware sent a frame delimiter
 *   T <cycle>                                   simulated time marker, every ~4 ms
 *   STOP <cycle> <reason>
 *
 * Twin stream (--pwm-stream FILE, for the digital twin in pulsatile_pump.twin): one line per
 * event, time in the same cycles, flushed at each line so a reader follows the simulated time:
 *   W <start> <cycles> <high> <dir>             one PWM period of the SSR pin (pin 11) that began
 *                                               at <start> and lasted <cycles>: <high> cycles of it
 *                                               the pin was high (the pin's actual duty, whatever
 *                                               happened inside the period), DIR (pin 12) at its end
 *   S <cycle> <level>                           the sync pin (13) changed
 *   I <cycle>                                   no PWM period ended for 1 ms (timer stopped, reset):
 *                                               the pin was low up to <cycle>
 *   R <cycle>                                   the MCU was reset
 *
 * Usage: pp_harness --elf FILE --pty-link PATH [--log FILE] [--eeprom FILE] [--speed X]
 *                   [--max-seconds S] [--pwm-stream FILE]
 *   --speed 1 (default) keeps simulated time at most as fast as the wall clock, so a host
 *   heartbeat behaves as on the bench; 0 runs as fast as possible.
 * Signals: SIGTERM/SIGINT stop (EEPROM saved), SIGUSR1 resets the MCU (like DTR on USB open),
 * SIGUSR2 writes a DUMP line with the UART bridge's state.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <pty.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_eeprom.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_interrupts.h"
#include "sim_irq.h"
#include "sim_io.h"

#define F_CPU 16000000UL
#define EE_SIZE 4096
#define REG_DDRB 0x24
#define REG_PORTB 0x25
#define REG_TCCR1A 0x80
#define REG_ICR1L 0x86
#define REG_OCR1AL 0x88
#define REG_UCSR0A 0xC0
#define REG_UBRR0L 0xC4
#define TIMER1_OVF_VECTOR 20
#define BIT_PWM 5
#define BIT_DIR 6
#define BIT_SYNC 7

static avr_t *avr;
static FILE *logf;
static volatile sig_atomic_t stop_requested, reset_requested, dump_requested;
static int pty_master = -1, pty_slave = -1;
static int xon = 1;
static uint64_t next_feed_cycle, xoff_since;
static avr_irq_t *uart_in;
static uint64_t cycle_base, last_raw_cycle;

static uint8_t rx_buf[65536];
static size_t rx_head, rx_tail;
static uint8_t tx_buf[1 << 20];
static size_t tx_len;
static uint64_t tx_dropped;

static uint16_t eff_ocr, eff_top;
static int eff_conn = -1, eff_level = -1;
static uint16_t logged_ocr, logged_top;
static int logged_conn = -2, logged_level = -2;
static uint8_t last_portb = 0xFF;
static uint16_t last_ocr_written;

// Twin stream: the SSR pin's high time per PWM period. A segment is a stretch of one pin state
// (PWM connected with the period's OCR, or a fixed level); its high cycles are added up.
static FILE *streamf;
static uint64_t period_start_cycle, segment_start_cycle, stream_last_cycle;
static uint64_t period_high_cycles;
static int segment_conn, segment_level;
static uint16_t segment_ocr, segment_top;

static uint8_t ee_snapshot[EE_SIZE];
static const char *ee_path;

static uint64_t now_cycle(void) {
  uint64_t raw = avr->cycle;
  if (raw < last_raw_cycle) cycle_base += last_raw_cycle;  // the core restarted its counter
  last_raw_cycle = raw;
  return cycle_base + raw;
}

static uint16_t reg16(uint16_t lo) { return (uint16_t)(avr->data[lo] | (avr->data[lo + 1] << 8)); }

static void log_out(void) {
  if (eff_ocr == logged_ocr && eff_top == logged_top && eff_conn == logged_conn && eff_level == logged_level) return;
  fprintf(logf, "OUT %llu %u %u %d %d\n", (unsigned long long)now_cycle(), eff_ocr, eff_top, eff_conn, eff_level);
  logged_ocr = eff_ocr;
  logged_top = eff_top;
  logged_conn = eff_conn;
  logged_level = eff_level;
}

// High cycles of the current segment up to `end`: while connected, fast PWM holds the pin high
// from BOTTOM for OCR + 1 counts (all of it at OCR >= TOP); otherwise the pin's level.
static void close_segment(uint64_t end) {
  if (end <= segment_start_cycle) return;
  if (segment_conn == 1) {
    uint64_t on = segment_ocr >= segment_top ? (uint64_t)segment_top + 1 : (uint64_t)segment_ocr + 1;
    uint64_t on_end = period_start_cycle + on;
    uint64_t hi_end = on_end < end ? on_end : end;
    if (hi_end > segment_start_cycle) period_high_cycles += hi_end - segment_start_cycle;
  } else if (segment_level == 1) {
    period_high_cycles += end - segment_start_cycle;
  }
  segment_start_cycle = end;
}

static void stream_period_end(uint64_t now) {
  if (!streamf) return;
  close_segment(now);
  if (now > period_start_cycle) {
    int dir = (avr->data[REG_PORTB] >> BIT_DIR) & 1;
    fprintf(streamf, "W %llu %llu %llu %d\n", (unsigned long long)period_start_cycle,
            (unsigned long long)(now - period_start_cycle), (unsigned long long)period_high_cycles, dir);
    fflush(streamf);
  }
  period_start_cycle = segment_start_cycle = stream_last_cycle = now;
  period_high_cycles = 0;
}

static void stream_segment_state(void) {
  segment_conn = eff_conn;
  segment_level = eff_level;
  segment_ocr = eff_ocr;
  segment_top = eff_top;
}

static void sample_pin_state(void) {
  uint8_t ddrb = avr->data[REG_DDRB], portb = avr->data[REG_PORTB];
  int driven = (ddrb >> BIT_PWM) & 1;
  eff_conn = driven && (avr->data[REG_TCCR1A] & 0x80) ? 1 : 0;
  eff_level = driven ? (portb >> BIT_PWM) & 1 : 0;  // undriven: the pull-down holds it low
}

// TOV1: the timer reached BOTTOM; the buffered OCR1A and ICR1 take effect for this period.
static void on_tov1(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (!value) return;
  uint64_t now = now_cycle();
  if (streamf) stream_period_end(now);
  eff_ocr = reg16(REG_OCR1AL);
  eff_top = reg16(REG_ICR1L);
  sample_pin_state();
  stream_segment_state();
  log_out();
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (tx_len < sizeof(tx_buf)) tx_buf[tx_len++] = (uint8_t)value;
  else ++tx_dropped;
  if ((uint8_t)value == 0) fprintf(logf, "TX %llu\n", (unsigned long long)now_cycle());
}

static int debug_uart;

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (debug_uart) fprintf(logf, "XON %llu %u\n", (unsigned long long)now_cycle(), value);
  xon = 1;
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (debug_uart) fprintf(logf, "XOFF %llu %u\n", (unsigned long long)now_cycle(), value);
  xon = 0;
  xoff_since = now_cycle();
}

// Cycles one byte takes on the wire at the firmware's baud rate (simavr counts 11 bits).
static uint64_t cycles_per_byte(void) {
  uint16_t ubrr = (uint16_t)(avr->data[REG_UBRR0L] | ((avr->data[REG_UBRR0L + 1] & 0x0F) << 8));
  uint64_t per_bit = (avr->data[REG_UCSR0A] & 0x02) ? 8u * (ubrr + 1u) : 16u * (ubrr + 1u);
  return per_bit * 11u;
}

// Host -> AVR at the wire rate, and only while the UART's input FIFO has room (XON). An XOFF
// older than 1 ms of simulated time is probed again, so a missed XON never stalls the link.
static void feed_uart(void) {
  if (rx_head == rx_tail) return;
  uint64_t now = now_cycle();
  if (now < next_feed_cycle) return;
  if (!xon) {
    if (now - xoff_since < F_CPU / 1000) return;
    if (debug_uart) fprintf(logf, "XPROBE %llu\n", (unsigned long long)now);
    xon = 1;
  }
  uint8_t b = rx_buf[rx_head++];
  avr_raise_irq(uart_in, b);
  next_feed_cycle = now + cycles_per_byte();
  if (b == 0) fprintf(logf, "RX %llu\n", (unsigned long long)now);
}

// System calls on the pty, batched: a read when the input buffer is empty, a write when the
// firmware has sent something.
static void pump_pty(void) {
  if (tx_len) {
    ssize_t w = write(pty_master, tx_buf, tx_len);
    if (w > 0) {
      memmove(tx_buf, tx_buf + w, tx_len - (size_t)w);
      tx_len -= (size_t)w;
    }
  }
  if (rx_head == rx_tail) {
    rx_head = rx_tail = 0;
    ssize_t r = read(pty_master, rx_buf, sizeof(rx_buf));
    if (r > 0) rx_tail = (size_t)r;
  }
}

static void ee_load(void) {
  uint8_t buf[EE_SIZE];
  memset(buf, 0xFF, sizeof(buf));  // an erased chip
  if (ee_path) {
    FILE *f = fopen(ee_path, "rb");
    if (f) {
      size_t n = fread(buf, 1, sizeof(buf), f);
      (void)n;
      fclose(f);
    }
  }
  avr_eeprom_desc_t d = {.ee = buf, .offset = 0, .size = EE_SIZE};
  avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
  memcpy(ee_snapshot, buf, EE_SIZE);
}

static void ee_save_if_changed(void) {
  if (!ee_path) return;
  avr_eeprom_desc_t d = {.ee = NULL, .offset = 0, .size = EE_SIZE};
  avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);
  if (!d.ee || memcmp(d.ee, ee_snapshot, EE_SIZE) == 0) return;
  memcpy(ee_snapshot, d.ee, EE_SIZE);
  char tmp[4096];
  snprintf(tmp, sizeof(tmp), "%s.tmp", ee_path);
  FILE *f = fopen(tmp, "wb");
  if (!f) return;
  fwrite(ee_snapshot, 1, EE_SIZE, f);
  fclose(f);
  rename(tmp, ee_path);
}

static void on_signal(int sig) {
  if (sig == SIGUSR1) reset_requested = 1;
  else if (sig == SIGUSR2) dump_requested = 1;
  else stop_requested = 1;
}

static uint64_t wall_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

// Every reset of the MCU (watchdog, external request, crash) passes through the core's reset
// hook: log it and keep the timeline monotonic.
static void (*core_reset)(avr_t *);
static int running, external_reset;

static void on_reset(avr_t *a) {
  if (running) {
    uint64_t cyc = now_cycle();
    fprintf(logf, "RESET %llu %s\n", (unsigned long long)cyc, external_reset ? "external" : "watchdog");
    if (streamf) {
      stream_period_end(cyc);
      fprintf(streamf, "R %llu\n", (unsigned long long)cyc);
      fflush(streamf);
    }
    external_reset = 0;
  }
  if (core_reset) core_reset(a);
}

static void usage(void) {
  fprintf(stderr, "usage: pp_harness --elf FILE --pty-link PATH [--log FILE] [--eeprom FILE] "
                  "[--speed X] [--max-seconds S]\n");
  exit(2);
}

int main(int argc, char **argv) {
  const char *elf = NULL, *link_path = NULL, *log_path = NULL, *stream_path = NULL;
  double speed = 1.0, max_seconds = 0.0;
  static struct option opts[] = {{"elf", 1, 0, 'e'},   {"pty-link", 1, 0, 'p'},    {"log", 1, 0, 'l'},
                                 {"eeprom", 1, 0, 'E'}, {"speed", 1, 0, 's'},      {"max-seconds", 1, 0, 'm'},
                                 {"pwm-stream", 1, 0, 'w'}, {0, 0, 0, 0}};
  int c;
  while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
    switch (c) {
      case 'e': elf = optarg; break;
      case 'p': link_path = optarg; break;
      case 'l': log_path = optarg; break;
      case 'E': ee_path = optarg; break;
      case 's': speed = atof(optarg); break;
      case 'm': max_seconds = atof(optarg); break;
      case 'w': stream_path = optarg; break;
      default: usage();
    }
  }
  if (!elf || !link_path || speed < 0) usage();
  debug_uart = getenv("PP_HARNESS_DEBUG_UART") != NULL;

  logf = log_path ? fopen(log_path, "w") : stdout;
  if (!logf) {
    perror("log");
    return 1;
  }
  if (stream_path) {
    streamf = fopen(stream_path, "w");
    if (!streamf) {
      perror("pwm-stream");
      return 1;
    }
  }

  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(elf, &fw) != 0) {
    fprintf(stderr, "pp_harness: cannot read ELF %s\n", elf);
    return 1;
  }
  strcpy(fw.mmcu, "atmega2560");
  fw.frequency = F_CPU;
  avr = avr_make_mcu_by_name(fw.mmcu);
  if (!avr) {
    fprintf(stderr, "pp_harness: simavr has no atmega2560\n");
    return 1;
  }
  core_reset = avr->reset;
  avr->reset = on_reset;
  avr_init(avr);
  avr->log = 0;
  avr_load_firmware(avr, &fw);
  ee_load();

  struct termios tio;
  char name[256];
  if (openpty(&pty_master, &pty_slave, name, NULL, NULL) != 0) {
    perror("openpty");
    return 1;
  }
  // Raw, both ends: no echo, no CR/LF translation of binary frames. The slave stays open here
  // so the settings persist and the master never reads EIO while no host is attached.
  tcgetattr(pty_slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(pty_slave, TCSANOW, &tio);
  fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
  unlink(link_path);
  if (symlink(name, link_path) != 0) {
    perror("symlink");
    return 1;
  }

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
  avr_irq_t *tov = avr_get_interrupt_irq(avr, TIMER1_OVF_VECTOR);
  avr_irq_register_notify(tov + AVR_INT_IRQ_PENDING, on_tov1, NULL);

  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);
  signal(SIGUSR1, on_signal);
  signal(SIGUSR2, on_signal);
  signal(SIGPIPE, SIG_IGN);

  fprintf(logf, "START 0 %s\n", elf);
  fflush(logf);
  printf("PTY %s %s\n", name, link_path);
  fflush(stdout);

  running = 1;
  uint64_t t0 = wall_ns();
  uint64_t max_cycles = max_seconds > 0 ? (uint64_t)(max_seconds * F_CPU) : 0;
  uint32_t n = 0;
  const char *why = "signal";
  avr_flashaddr_t prev_pc = 0;
  for (;;) {
    prev_pc = avr->pc;
    int state = avr_run(avr);
    if (avr->pc == 0 && prev_pc != 0) {
      // A jump to the reset vector without a reset: a crashed firmware restarting itself.
      fprintf(logf, "JUMP0 %llu from=0x%x\n", (unsigned long long)now_cycle(), (unsigned)prev_pc);
    }
    uint8_t portb = avr->data[REG_PORTB];
    if (portb != last_portb || (n & 15) == 0) {
      uint8_t changed = portb ^ last_portb;
      uint64_t cyc = now_cycle();
      if (changed & (1 << BIT_SYNC)) {
        fprintf(logf, "PIN %llu SYNC %d\n", (unsigned long long)cyc, (portb >> BIT_SYNC) & 1);
        if (streamf) {
          fprintf(streamf, "S %llu %d\n", (unsigned long long)cyc, (portb >> BIT_SYNC) & 1);
          fflush(streamf);
        }
      }
      if (changed & (1 << BIT_DIR)) fprintf(logf, "PIN %llu DIR %d\n", (unsigned long long)cyc, (portb >> BIT_DIR) & 1);
      last_portb = portb;
      uint16_t ocr = reg16(REG_OCR1AL);
      if (ocr != last_ocr_written) {  // the firmware wrote OCR1A (effective at the next BOTTOM)
        fprintf(logf, "OCRW %llu %u\n", (unsigned long long)cyc, ocr);
        last_ocr_written = ocr;
      }
      int conn = eff_conn, level = eff_level;
      sample_pin_state();
      if (conn != eff_conn || level != eff_level) {  // disconnect / pin level: at once
        if (streamf) {
          close_segment(cyc);
          stream_segment_state();
        }
        log_out();
      }
    }
    if (state == cpu_Done || state == cpu_Crashed) {
      fprintf(logf, "CRASH %llu state=%d\n", (unsigned long long)now_cycle(), state);
      avr_reset(avr);
    }
    if ((++n & 15) == 0) feed_uart();
    if ((n & 511) == 0) pump_pty();
    if ((n & 4095) == 0) {
      uint64_t cyc = now_cycle();
      if (reset_requested) {
        reset_requested = 0;
        external_reset = 1;
        avr_reset(avr);
      }
      if (stop_requested) break;
      if (dump_requested) {  // SIGUSR2: the bridge's state, for debugging a stalled link
        dump_requested = 0;
        fprintf(logf, "DUMP %llu rx_pending=%zu tx_pending=%zu xon=%d next_feed=%llu pc=0x%x\n",
                (unsigned long long)cyc, rx_tail - rx_head, tx_len, xon, (unsigned long long)next_feed_cycle,
                (unsigned)avr->pc);
      }
      if (streamf && cyc - stream_last_cycle >= F_CPU / 1000) {  // no PWM period: timer stopped
        close_segment(cyc);
        if (period_high_cycles == 0 && cyc - period_start_cycle >= F_CPU / 1000) {
          fprintf(streamf, "I %llu\n", (unsigned long long)cyc);
          fflush(streamf);
          period_start_cycle = segment_start_cycle = cyc;
        }
        stream_last_cycle = cyc;
      }
      if (max_cycles && cyc >= max_cycles) {
        why = "max-seconds";
        break;
      }
      if ((n & 65535) == 0) {
        fprintf(logf, "T %llu\n", (unsigned long long)cyc);  // sim time advances even when idle
        fflush(logf);
      }
      if ((n & ((1u << 20) - 1)) == 0) ee_save_if_changed();
      if (speed > 0) {
        uint64_t sim_ns = cyc * 1000ull / 16ull;
        uint64_t wall = (uint64_t)((double)(wall_ns() - t0) * speed);
        if (sim_ns > wall + 2000000ull) {
          struct timespec ts = {0, (long)((sim_ns - wall) / speed)};
          if (ts.tv_nsec > 50000000L) ts.tv_nsec = 50000000L;
          nanosleep(&ts, NULL);
        }
      }
    }
  }
  ee_save_if_changed();
  fprintf(logf, "STOP %llu %s dropped_tx=%llu\n", (unsigned long long)now_cycle(), why,
          (unsigned long long)tx_dropped);
  fflush(logf);
  unlink(link_path);
  return 0;
}
