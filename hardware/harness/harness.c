/* smajoint-avr-harness: runs the compiled UNO firmware in libsimavr for firmware-in-the-loop.
 *
 * UART0 is connected to a pseudo-terminal of our own (the "board's USB port"); the host
 * program (hardware/emulator.py) drives the chip over a line protocol on stdin/stdout:
 *
 *   adc <ch> <mV>          set analog input ch (0..7) in millivolts          -> ok
 *   step <ms> [<rx_total>] run <ms> of emulated time (lockstep). With rx_total the harness
 *                          first waits until it has read that many bytes in total from
 *                          the pty, and never reads past it: runs are reproducible.
 *                          -> ev lines (output changes, 1 ms resolution), then the state
 *   state                  -> the state line
 *   reset                  avr_reset (like the UNO's DTR reset); ADC values re-applied -> ok
 *   quit                   -> "bye <t_us> <pwm9> <pwm10> <fan> <led>" (the outputs it leaves), exit 0
 *
 * State line: "ok <t_us> <pwm9> <pwm10> <fan> <led> <tx_total> <rx_total> <cpu> <cycles>"
 *   pwm9/pwm10 are the effective 0..255 duties of D9 (OC1A) and D10 (OC1B), fan = D7,
 *   led = D13, tx_total = firmware bytes written to the pty so far, rx_total = host bytes
 *   read from the pty so far, cpu = simavr state (running/crashed/done), cycles = emulated
 *   CPU cycles since start (across resets).
 * Time: millisecond k ends at cycle k * 16000 exactly (an absolute schedule): avr_run stops
 * after the instruction that crosses the boundary, and that overshoot is taken off the next
 * millisecond instead of adding up.
 * Event line: "ev <t_us> <pwm9> <pwm10> <fan> <led>" whenever an output changed.
 *
 * The first stdout line is "pty <path>". simavr's log goes to stderr (stdout is the control
 * channel). With --realtime the chip runs free, throttled to the wall clock, and stdin
 * is polled between milliseconds (for manual runs against `smajoint hil --port <pty>`).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>
#include <sim_io.h>
#include <sim_cycle_timers.h>
#include <avr_uart.h>
#include <avr_adc.h>

#define F_CPU 16000000UL
#define CYCLES_PER_MS (F_CPU / 1000)
/* ATmega328P data-space addresses of the registers the outputs depend on. */
#define R_PINB 0x23
#define R_DDRB 0x24
#define R_PORTB 0x25
#define R_DDRD 0x2A
#define R_PORTD 0x2B
#define R_TCCR1A 0x80
#define R_OCR1AL 0x88
#define R_OCR1BL 0x8A
#define COM1A1 7
#define COM1B1 5

static avr_t *avr;
static elf_firmware_t fw;
static int master_fd = -1, slave_fd = -1;
static uint32_t adc_mv[8];
static avr_irq_t *uart_in_irq;
static avr_irq_t *host_irqs;   /* our own IRQs: [0] = byte to the UART */

/* host -> firmware bytes waiting for room in the UART's receive FIFO */
#define QSIZE (1 << 16)
static uint8_t rxq[QSIZE];
static size_t rxq_head, rxq_tail;
static int xon = 1;
/* firmware -> host bytes the pty could not take yet */
#define TXQ_SIZE (1 << 20)
static uint8_t txq[TXQ_SIZE];
static size_t txq_len;
static unsigned long long tx_total, rx_total, tx_dropped;

static unsigned long long t_base;  /* emulated cycles before the last reset: time runs on across resets */
static unsigned long long next_ms_cycle;  /* absolute cycle at which the running millisecond ends */
static int out_last[4] = {-1, -1, -1, -1};
static char events[1 << 16];
static size_t events_len;

/* simavr's log goes to stderr (stdout is the control channel). A message it repeats on every
 * analogWrite (simavr 1.6 does not model the phase-correct PWM mode) is printed once. */
static void log_to_stderr(avr_t *a, const int level, const char *fmt, va_list ap) {
  static const char *seen[64];
  static int nseen;
  (void)a;
  if (level > LOG_WARNING) return;
  for (int i = 0; i < nseen; i++)
    if (seen[i] == fmt) return;
  if (nseen < 64) seen[nseen++] = fmt;
  vfprintf(stderr, fmt, ap);
  fflush(stderr);
}

static void flush_tx(void) {
  while (txq_len > 0) {
    ssize_t n = write(master_fd, txq, txq_len);
    if (n <= 0) return;  /* EAGAIN: the reader is behind; keep the bytes */
    memmove(txq, txq + n, txq_len - (size_t)n);
    txq_len -= (size_t)n;
    tx_total += (unsigned long long)n;
  }
}

static void feed_uart(void) {
  while (xon && rxq_head != rxq_tail) {
    uint8_t b = rxq[rxq_tail];
    rxq_tail = (rxq_tail + 1) % QSIZE;
    avr_raise_irq(host_irqs, b);
  }
}

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (txq_len < TXQ_SIZE) txq[txq_len++] = (uint8_t)value;
  else tx_dropped++;
}
static void xon_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)value; (void)param;
  xon = 1;
  feed_uart();
}
static void xoff_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)value; (void)param;
  xon = 0;
}

/* Reads from the pty into rxq, at most up to `limit` bytes in total (0 = no limit). */
static int read_pty(unsigned long long limit, int timeout_ms) {
  struct pollfd p = {master_fd, POLLIN, 0};
  for (;;) {
    size_t room = (rxq_tail + QSIZE - rxq_head - 1) % QSIZE;
    if (room == 0) return 0;
    size_t want = room < 4096 ? room : 4096;
    if (limit) {
      if (rx_total >= limit) return 0;
      if (limit - rx_total < want) want = (size_t)(limit - rx_total);
    }
    uint8_t buf[4096];
    ssize_t n = read(master_fd, buf, want);
    if (n > 0) {
      for (ssize_t i = 0; i < n; i++) { rxq[rxq_head] = buf[i]; rxq_head = (rxq_head + 1) % QSIZE; }
      rx_total += (unsigned long long)n;
      continue;
    }
    if (!limit || timeout_ms <= 0) return 0;
    if (poll(&p, 1, timeout_ms) <= 0) return -1;  /* the host said it wrote bytes we never got */
  }
}

static void outputs(int o[4]) {
  const uint8_t *d = avr->data;
  int pb1 = (d[R_DDRB] & 0x02) && (d[R_PORTB] & 0x02);
  int pb2 = (d[R_DDRB] & 0x04) && (d[R_PORTB] & 0x04);
  o[0] = (d[R_TCCR1A] & (1 << COM1A1)) ? d[R_OCR1AL] : (pb1 ? 255 : 0);
  o[1] = (d[R_TCCR1A] & (1 << COM1B1)) ? d[R_OCR1BL] : (pb2 ? 255 : 0);
  o[2] = (d[R_DDRD] & 0x80) && (d[R_PORTD] & 0x80);
  o[3] = (d[R_DDRB] & 0x20) && (d[R_PORTB] & 0x20);
}

static unsigned long long now_cycles(void) { return t_base + avr->cycle; }
static unsigned long long now_us(void) { return now_cycles() / (F_CPU / 1000000UL); }

static avr_cycle_count_t ms_timer(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a; (void)param;
  int o[4];
  outputs(o);
  if (memcmp(o, out_last, sizeof o) != 0) {
    memcpy(out_last, o, sizeof o);
    if (events_len + 80 < sizeof events)
      events_len += (size_t)snprintf(events + events_len, sizeof events - events_len,
                                     "ev %llu %d %d %d %d\n", now_us(), o[0], o[1], o[2], o[3]);
  }
  return when + CYCLES_PER_MS;
}

static void apply_adc(void) {
  for (int ch = 0; ch < 8; ch++)
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), adc_mv[ch]);
}

static const char *cpu_state(void) {
  switch (avr->state) {
    case cpu_Crashed: return "crashed";
    case cpu_Done: return "done";
    default: return "running";
  }
}

static void print_state(void) {
  int o[4];
  outputs(o);
  fwrite(events, 1, events_len, stdout);
  events_len = 0;
  printf("ok %llu %d %d %d %d %llu %llu %s %llu\n", now_us(), o[0], o[1], o[2], o[3], tx_total, rx_total,
         cpu_state(), now_cycles());
  fflush(stdout);
}

/* Runs `ms` milliseconds of emulated time, each ending on the absolute 1 ms schedule. */
static void run_ms(unsigned ms) {
  for (unsigned i = 0; i < ms; i++) {
    next_ms_cycle += CYCLES_PER_MS;
    while (now_cycles() < next_ms_cycle) {
      int st = avr_run(avr);
      if (st == cpu_Done || st == cpu_Crashed) return;
    }
    feed_uart();
    flush_tx();
  }
}

static void start_timers(void) {
  avr_cycle_timer_register(avr, CYCLES_PER_MS, ms_timer, NULL);
}

static void do_reset(void) {
  unsigned long long t = t_base + avr->cycle;
  avr_reset(avr);
  t_base = t - avr->cycle;  /* drops every cycle timer: register ours again */
  avr->vcc = avr->avcc = avr->aref = 5000;
  uint32_t f = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &f);
  f &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &f);
  start_timers();
  apply_adc();
  xon = 1;
  memset(out_last, 0xff, sizeof out_last);
}

static int open_pty(char *name, size_t len) {
  struct termios tio;
  if (openpty(&master_fd, &slave_fd, name, NULL, NULL) < 0) return -1;
  /* The slave stays open in this process: no EIO on the master while no client is attached. */
  tcgetattr(slave_fd, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave_fd, TCSANOW, &tio);
  fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
  (void)len;
  return 0;
}

static void handle_line(char *line, int *quit) {
  char cmd[16];
  unsigned a = 0;
  unsigned long long b = 0;
  int n = sscanf(line, "%15s %u %llu", cmd, &a, &b);
  if (n < 1) { printf("err empty command\n"); fflush(stdout); return; }
  if (!strcmp(cmd, "adc") && n == 3 && a < 8) {
    adc_mv[a] = (uint32_t)b;
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + a), adc_mv[a]);
    printf("ok\n");
  } else if (!strcmp(cmd, "step") && n >= 2) {
    if (n == 3) {
      if (read_pty(b, 500) < 0) { printf("err host bytes missing (%llu of %llu)\n", rx_total, b); fflush(stdout); return; }
    } else {
      read_pty(0, 0);
    }
    feed_uart();
    run_ms(a);
    print_state();
    return;
  } else if (!strcmp(cmd, "state")) {
    print_state();
    return;
  } else if (!strcmp(cmd, "reset")) {
    do_reset();
    printf("ok\n");
  } else if (!strcmp(cmd, "quit")) {
    int o[4];
    outputs(o);
    printf("bye %llu %d %d %d %d\n", now_us(), o[0], o[1], o[2], o[3]);
    *quit = 1;
  } else {
    printf("err unknown command: %s", line);
    if (!strchr(line, '\n')) printf("\n");
  }
  fflush(stdout);
}

static unsigned long long wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (unsigned long long)ts.tv_sec * 1000000ULL + (unsigned long long)ts.tv_nsec / 1000ULL;
}

int main(int argc, char **argv) {
  const char *elf = NULL;
  int realtime = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--realtime")) realtime = 1;
    else elf = argv[i];
  }
  if (!elf) { fprintf(stderr, "usage: %s [--realtime] firmware.elf\n", argv[0]); return 2; }
  avr_global_logger_set(log_to_stderr);
  if (elf_read_firmware(elf, &fw) != 0) { fprintf(stderr, "harness: cannot read %s\n", elf); return 1; }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) { fprintf(stderr, "harness: atmega328p not supported by this simavr\n"); return 1; }
  avr_init(avr);
  avr_load_firmware(avr, &fw);
  avr->frequency = F_CPU;

  static const char *names[] = {"smajoint.host_to_uart"};
  host_irqs = avr_alloc_irq(&avr->irq_pool, 0, 1, names);
  uart_in_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_connect_irq(host_irqs, uart_in_irq);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), xon_hook, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), xoff_hook, NULL);

  char name[256];
  if (open_pty(name, sizeof name) < 0) { fprintf(stderr, "harness: openpty: %s\n", strerror(errno)); return 1; }
  do_reset();
  printf("pty %s\n", name);
  fflush(stdout);

  char line[256];
  size_t line_len = 0;
  int quit = 0;
  unsigned long long wall0 = wall_us(), emu0 = now_us();
  while (!quit) {
    int timeout = -1;
    if (realtime) {
      long long ahead = (long long)(now_us() - emu0) - (long long)(wall_us() - wall0);
      timeout = ahead > 0 ? (int)(ahead / 1000) : 0;
    }
    struct pollfd p = {STDIN_FILENO, POLLIN, 0};
    int r = poll(&p, 1, timeout);
    if (r > 0) {
      char c;
      ssize_t n = read(STDIN_FILENO, &c, 1);
      if (n <= 0) break;  /* the host went away: stop */
      if (line_len < sizeof line - 1) line[line_len++] = c;
      if (c == '\n') { line[line_len] = 0; handle_line(line, &quit); line_len = 0; }
      continue;
    }
    if (realtime) {
      read_pty(0, 0);
      feed_uart();
      run_ms(1);
    }
  }
  close(master_fd);
  close(slave_fd);
  return 0;
}
