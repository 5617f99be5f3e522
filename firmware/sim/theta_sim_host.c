/*
 * theta_sim_host: runs the theta_hand firmware in simavr as an Arduino Mega 2560 (ATmega2560, 16 MHz).
 *
 *   theta_sim_host [-w] [-f] [-l LINK] FIRMWARE.elf [PULSES_FILE]
 *
 * - UART0 (the Mega's USB serial) is bridged to a pty by this host (pty_bridge below, not simavr's uart_pty part,
 *   which in Debian's simavr 1.6 stops reading after its input fifo once overflows). The host prints one line
 *   "PTY /dev/pts/N" on stdout and flushes it; open that path at 115200 baud (any baud works: it is a pty), or the
 *   symlink LINK (default /tmp/simavr-uart0, removed at exit). Everything printed after that line goes to stderr.
 *   Bytes reach the simulated UART no faster than its baud rate allows, as on the wire. The host keeps the pty
 *   open, so what the firmware says while no client has it open (BOOT, say) waits there, up to ~8 KiB, for the
 *   next client: flush the input on opening to skip it.
 * - With -w the simulation starts only once a line arrives on stdin.
 * - The simulation is paced to real time unless -f is given, when it runs as fast as the CPU allows: simulated
 *   time never runs ahead of wall time, and when the CPU cannot keep up it stays behind by at most ~20 ms instead
 *   of racing to catch up, so simulated intervals (the watchdog, say) last about as long in wall time.
 * - The 15 servo pins are the firmware's own SERVO_PINS, and THUMB_ROTATION_PIN (this file includes hand_config.h),
 *   watched through their port pin IRQs; each high pulse is timed in simulated cycles. Every 100 ms of simulated
 *   time these lines are appended to PULSES_FILE (if given) and flushed:
 *       PULSES <us0> <us1> ... <us14> T <sim_ms>
 *       EXTREMES <min0> <max0> <min1> <max1> ... <min14> <max14> T <sim_ms>
 *   us_i is the median width in microseconds of servo i's pulses that ended in those 100 ms, min_i / max_i the
 *   shortest and longest of them (0.0 if none), in SERVO_NAMES order; sim_ms is the simulated time of the lines.
 *   A third line times the thumb rotation servo on THUMB_ROTATION_PIN, which the firmware holds still:
 *       HELD <median> <min> <max> T <sim_ms>
 * - At exit it prints on stderr how many pulses it timed and how many left their servo's SERVO_LIMITS (with
 *   the worst excess in microseconds), and the firmware's servo_pulses_max_latency_ticks (servo_pulses.h).
 * - SIGTERM or SIGINT ends it cleanly (exit status 0). A crash of the simulated CPU exits with status 2.
 */
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "hand_config.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "sim_time.h"

#define MCU "atmega2560"
#define F_CPU 16000000UL
#define LOG_PERIOD_US 100000
#define MAX_PULSES_PER_PERIOD 16
#define PACE_CHECK_CYCLES 16000 /* compare simulated and wall time every simulated millisecond */
#define PACE_SLACK_US 1000      /* sleep once simulated time is this far ahead of wall time */
#define PACE_MAX_LAG_US 20000   /* further behind than this, the lag is forgiven instead of made up at full speed */
#define PTY_POLL_CYCLES 1000    /* 62.5 us: more often than a byte at 115200 baud (86.8 us) */
#define BRIDGE_BUFFER 4096

/* Arduino Mega digital pin -> ATmega2560 port and bit, from the Arduino AVR core's variants/mega/pins_arduino.h
   (digital_pin_to_port_PGM and digital_pin_to_bit_mask_PGM; Debian package arduino-core-avr). */
static const struct {
  char port;
  uint8_t bit;
} mega_pins[] = {
    {'E', 0}, {'E', 1}, {'E', 4}, {'E', 5}, {'G', 5}, {'E', 3}, {'H', 3}, {'H', 4},   /* D0-D7 */
    {'H', 5}, {'H', 6}, {'B', 4}, {'B', 5}, {'B', 6}, {'B', 7}, {'J', 1}, {'J', 0},   /* D8-D15 */
    {'H', 1}, {'H', 0}, {'D', 3}, {'D', 2}, {'D', 1}, {'D', 0}, {'A', 0}, {'A', 1},   /* D16-D23 */
    {'A', 2}, {'A', 3}, {'A', 4}, {'A', 5}, {'A', 6}, {'A', 7}, {'C', 7}, {'C', 6},   /* D24-D31 */
    {'C', 5}, {'C', 4}, {'C', 3}, {'C', 2}, {'C', 1}, {'C', 0}, {'D', 7}, {'G', 2},   /* D32-D39 */
    {'G', 1}, {'G', 0}, {'L', 7}, {'L', 6}, {'L', 5}, {'L', 4}, {'L', 3}, {'L', 2},   /* D40-D47 */
    {'L', 1}, {'L', 0}, {'B', 3}, {'B', 2}, {'B', 1}, {'B', 0},                       /* D48-D53 */
    {'F', 0}, {'F', 1}, {'F', 2}, {'F', 3}, {'F', 4}, {'F', 5}, {'F', 6}, {'F', 7},   /* A0-A7 (D54-D61) */
    {'K', 0}, {'K', 1}, {'K', 2}, {'K', 3}, {'K', 4}, {'K', 5}, {'K', 6}, {'K', 7},   /* A8-A15 (D62-D69) */
};
#define MEGA_PIN_COUNT (sizeof mega_pins / sizeof mega_pins[0])

struct pin_monitor {
  int high;
  avr_cycle_count_t rise;                             /* cycle of the last rising edge */
  avr_cycle_count_t widths[MAX_PULSES_PER_PERIOD];    /* pulses that ended in the current period, in cycles */
  int count;
  double limit_min_us, limit_max_us;                  /* SERVO_LIMITS in microseconds */
};

static avr_t *avr;
static struct pin_monitor monitors[NUM_PULSES];  /* the 15 servos, then the held one */
static FILE *pulses_file;
static volatile sig_atomic_t stop_requested;
static unsigned long long pulses_timed, pulses_outside;
static double worst_excess_us;

static void on_signal(int sig) {
  (void)sig;
  stop_requested = 1;
}

/* ---- servo pulses ------------------------------------------------------------------------------------------- */

static double cycles_to_us(avr_cycle_count_t cycles) { return (double)cycles * 1e6 / (double)avr->frequency; }

static double target_to_us(uint16_t tenths) {
  return PULSE_MIN_US + (double)tenths / ANGLE_MAX_TENTHS * (PULSE_MAX_US - PULSE_MIN_US);
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  struct pin_monitor *m = &monitors[(intptr_t)param];
  int high = value & 1;
  if (high && !m->high) {
    m->rise = avr->cycle;
  } else if (!high && m->high) {
    avr_cycle_count_t width = avr->cycle - m->rise;
    double us = cycles_to_us(width);
    double excess = us > m->limit_max_us ? us - m->limit_max_us : us < m->limit_min_us ? m->limit_min_us - us : 0.0;
    pulses_timed++;
    if (excess > 0.0) pulses_outside++;
    if (excess > worst_excess_us) worst_excess_us = excess;
    if (m->count < MAX_PULSES_PER_PERIOD) m->widths[m->count++] = width;
  }
  m->high = high;
}

static int compare_cycles(const void *a, const void *b) {
  avr_cycle_count_t x = *(const avr_cycle_count_t *)a, y = *(const avr_cycle_count_t *)b;
  return (x > y) - (x < y);
}

/* Every 100 ms of simulated time: each servo's median, shortest and longest pulse in that period. */
static avr_cycle_count_t log_pulses(struct avr_t *a, avr_cycle_count_t when, void *param) {
  (void)param;
  unsigned long long sim_ms = (unsigned long long)(when * 1000 / a->frequency);
  if (pulses_file) {
    for (int i = 0; i < NUM_SERVOS; i++) {
      struct pin_monitor *m = &monitors[i];
      if (m->count > 0) qsort(m->widths, m->count, sizeof m->widths[0], compare_cycles);
    }
    fputs("PULSES", pulses_file);
    for (int i = 0; i < NUM_SERVOS; i++) {
      struct pin_monitor *m = &monitors[i];
      fprintf(pulses_file, " %.1f", m->count ? cycles_to_us(m->widths[m->count / 2]) : 0.0);
    }
    fprintf(pulses_file, " T %llu\nEXTREMES", sim_ms);
    for (int i = 0; i < NUM_SERVOS; i++) {
      struct pin_monitor *m = &monitors[i];
      fprintf(pulses_file, " %.3f %.3f", m->count ? cycles_to_us(m->widths[0]) : 0.0,
              m->count ? cycles_to_us(m->widths[m->count - 1]) : 0.0);
    }
    fprintf(pulses_file, " T %llu\n", sim_ms);
    struct pin_monitor *held = &monitors[NUM_SERVOS];
    if (held->count > 0) qsort(held->widths, held->count, sizeof held->widths[0], compare_cycles);
    fprintf(pulses_file, "HELD %.1f %.3f %.3f T %llu\n", held->count ? cycles_to_us(held->widths[held->count / 2]) : 0.0,
            held->count ? cycles_to_us(held->widths[0]) : 0.0,
            held->count ? cycles_to_us(held->widths[held->count - 1]) : 0.0, sim_ms);
    fflush(pulses_file);
  }
  for (int i = 0; i < NUM_PULSES; i++) monitors[i].count = 0;
  return when + avr_usec_to_cycles(a, LOG_PERIOD_US);
}

static int watch_servo_pins(void) {
  for (int i = 0; i < NUM_PULSES; i++) {
    const int pin = i < NUM_SERVOS ? SERVO_PINS[i] : THUMB_ROTATION_PIN;
    if (pin >= (int)MEGA_PIN_COUNT) {
      fprintf(stderr, "theta_sim_host: servo %d: pin %d is not a Mega digital pin\n", i, pin);
      return -1;
    }
    char port = mega_pins[pin].port;
    uint8_t bit = mega_pins[pin].bit;
    avr_irq_t *irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit);
    if (!irq) {
      fprintf(stderr, "theta_sim_host: no IRQ for port %c pin %d\n", port, bit);
      return -1;
    }
    const uint16_t min_tenths = i < NUM_SERVOS ? SERVO_LIMITS[i].min_tenths : THUMB_ROTATION_HOLD_TENTHS;
    const uint16_t max_tenths = i < NUM_SERVOS ? SERVO_LIMITS[i].max_tenths : THUMB_ROTATION_HOLD_TENTHS;
    /* The held pulse has no span: the firmware makes it the middle of its one-angle limits, within an edge's
       error, so it is checked against 1 us either side. */
    monitors[i].limit_min_us = target_to_us(min_tenths) - (i < NUM_SERVOS ? 0.0 : 1.0);
    monitors[i].limit_max_us = target_to_us(max_tenths) + (i < NUM_SERVOS ? 0.0 : 1.0);
    avr_irq_register_notify(irq, on_pin, (void *)(intptr_t)i);
  }
  return 0;
}

/* ---- UART0 <-> pty ------------------------------------------------------------------------------------------ */

/* A byte ring; the pty side is non-blocking, so neither direction can stall the simulation. */
struct ring {
  uint8_t data[BRIDGE_BUFFER];
  size_t head, count;
};

static struct {
  int master, slave; /* the slave stays open here too, so a client may close and reopen the pty */
  char slave_name[128];
  const char *link;
  avr_irq_t *uart_input;
  int uart_ready;          /* XON seen since the last XOFF: simavr's UART fifo has room */
  struct ring to_avr, to_pty;
  unsigned long long dropped; /* bytes for the pty that nobody read in time */
} bridge;

static void ring_put(struct ring *r, uint8_t byte) {
  if (r->count == BRIDGE_BUFFER) return;
  r->data[(r->head + r->count) % BRIDGE_BUFFER] = byte;
  r->count++;
}

static uint8_t ring_take(struct ring *r) {
  uint8_t byte = r->data[r->head];
  r->head = (r->head + 1) % BRIDGE_BUFFER;
  r->count--;
  return byte;
}

static void on_uart_output(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq, (void)param;
  if (bridge.to_pty.count == BRIDGE_BUFFER) {
    bridge.dropped++;
    return;
  }
  ring_put(&bridge.to_pty, (uint8_t)value);
}

static void on_uart_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq, (void)param;
  if (value) bridge.uart_ready = 1;
}

static void on_uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq, (void)param;
  if (value) bridge.uart_ready = 0;
}

/* Moves bytes both ways: the pty's input into simavr's UART fifo while it has room (simavr then hands them to
   the firmware one per byte time), and the firmware's output to the pty as far as the pty takes it. */
static avr_cycle_count_t pty_poll(struct avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a, (void)param;
  uint8_t chunk[256];
  size_t room = BRIDGE_BUFFER - bridge.to_avr.count;
  if (room > 0) {
    ssize_t n = read(bridge.master, chunk, room < sizeof chunk ? room : sizeof chunk);
    for (ssize_t i = 0; i < n; i++) ring_put(&bridge.to_avr, chunk[i]);
  }
  while (bridge.uart_ready && bridge.to_avr.count > 0) {
    avr_raise_irq(bridge.uart_input, ring_take(&bridge.to_avr)); /* may raise XOFF: the fifo is full */
  }
  while (bridge.to_pty.count > 0) {
    size_t n = 0;
    while (n < sizeof chunk && n < bridge.to_pty.count) {
      chunk[n] = bridge.to_pty.data[(bridge.to_pty.head + n) % BRIDGE_BUFFER];
      n++;
    }
    ssize_t written = write(bridge.master, chunk, n);
    if (written <= 0) break; /* the pty is full (nobody reads): the bytes wait; once the ring fills, new ones drop */
    for (ssize_t i = 0; i < written; i++) ring_take(&bridge.to_pty);
  }
  return when + PTY_POLL_CYCLES;
}

static int pty_bridge_start(const char *link) {
  struct termios raw;
  memset(&raw, 0, sizeof raw);
  cfmakeraw(&raw);
  if (openpty(&bridge.master, &bridge.slave, bridge.slave_name, &raw, NULL) != 0) {
    fprintf(stderr, "theta_sim_host: cannot open a pty: %s\n", strerror(errno));
    return -1;
  }
  fcntl(bridge.master, F_SETFL, fcntl(bridge.master, F_GETFL) | O_NONBLOCK);
  bridge.link = link;
  if (link) {
    unlink(link);
    if (symlink(bridge.slave_name, link) != 0) {
      fprintf(stderr, "theta_sim_host: cannot link %s to %s: %s\n", link, bridge.slave_name, strerror(errno));
      bridge.link = NULL;
    }
  }
  uint32_t ioctl = AVR_IOCTL_UART_GETIRQ('0');
  bridge.uart_input = avr_io_getirq(avr, ioctl, UART_IRQ_INPUT);
  avr_irq_t *output = avr_io_getirq(avr, ioctl, UART_IRQ_OUTPUT);
  avr_irq_t *xon = avr_io_getirq(avr, ioctl, UART_IRQ_OUT_XON);
  avr_irq_t *xoff = avr_io_getirq(avr, ioctl, UART_IRQ_OUT_XOFF);
  if (!bridge.uart_input || !output || !xon || !xoff) {
    fprintf(stderr, "theta_sim_host: no UART0 IRQs\n");
    return -1;
  }
  avr_irq_register_notify(output, on_uart_output, NULL);
  avr_irq_register_notify(xon, on_uart_xon, NULL);
  avr_irq_register_notify(xoff, on_uart_xoff, NULL);
  /* simavr's UART echoes nothing to the console unless asked; keep it quiet. */
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_cycle_timer_register(avr, PTY_POLL_CYCLES, pty_poll, NULL);
  return 0;
}

static void pty_bridge_stop(void) {
  if (bridge.link) unlink(bridge.link);
  if (bridge.dropped) {
    fprintf(stderr, "theta_sim_host: %llu bytes for the pty dropped (nobody read them)\n", bridge.dropped);
  }
}

/* The firmware's servo_pulses_max_latency_ticks (servo_pulses.h), read from simulated RAM; -1 if absent. */
static long servo_interrupt_latency_ticks(const elf_firmware_t *firmware) {
  for (uint32_t i = 0; i < firmware->symbolcount; i++) {
    const avr_symbol_t *symbol = firmware->symbol[i];
    if (strcmp(symbol->symbol, "servo_pulses_max_latency_ticks") == 0) {
      uint32_t addr = symbol->addr & 0xFFFF; /* data symbols sit at 0x800000 + their RAM address in the ELF */
      return avr->data[addr] | (avr->data[addr + 1] << 8);
    }
  }
  return -1;
}

/* ---- main --------------------------------------------------------------------------------------------------- */

static uint64_t wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static void usage(void) {
  fprintf(stderr, "usage: theta_sim_host [-w] [-f] [-l LINK] FIRMWARE.elf [PULSES_FILE]\n"
                  "  -w       start the simulation once a line arrives on stdin\n"
                  "  -f       run as fast as possible instead of paced to real time\n"
                  "  -l LINK  symlink to the pty (default /tmp/simavr-uart0; -l '' for none)\n");
}

int main(int argc, char **argv) {
  int wait_for_stdin = 0, free_running = 0, opt;
  const char *link = "/tmp/simavr-uart0";
  while ((opt = getopt(argc, argv, "wfl:h")) != -1) {
    switch (opt) {
      case 'w': wait_for_stdin = 1; break;
      case 'f': free_running = 1; break;
      case 'l': link = optarg[0] ? optarg : NULL; break;
      default: usage(); return 1;
    }
  }
  if (optind >= argc || argc - optind > 2) {
    usage();
    return 1;
  }
  const char *elf_path = argv[optind];
  const char *pulses_path = argc - optind == 2 ? argv[optind + 1] : NULL;

  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGINT, &sa, NULL);

  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof firmware);
  if (elf_read_firmware(elf_path, &firmware) != 0) {
    fprintf(stderr, "theta_sim_host: cannot read firmware %s\n", elf_path);
    return 1;
  }
  strncpy(firmware.mmcu, MCU, sizeof firmware.mmcu - 1);
  firmware.frequency = F_CPU;

  avr = avr_make_mcu_by_name(MCU);
  if (!avr) {
    fprintf(stderr, "theta_sim_host: simavr does not know the %s\n", MCU);
    return 1;
  }
  avr_init(avr);
  avr_load_firmware(avr, &firmware);
  avr->frequency = F_CPU;

  if (pulses_path) {
    pulses_file = fopen(pulses_path, "a");
    if (!pulses_file) {
      fprintf(stderr, "theta_sim_host: cannot open %s: %s\n", pulses_path, strerror(errno));
      return 1;
    }
  }
  if (watch_servo_pins() != 0) return 1;
  avr_cycle_timer_register_usec(avr, LOG_PERIOD_US, log_pulses, NULL);
  if (pty_bridge_start(link) != 0) return 1;

  /* The line a client waits for; everything later goes to stderr so that a client that stops reading stdout can
     never block the simulation. */
  printf("PTY %s\n", bridge.slave_name);
  fflush(stdout);
  dup2(STDERR_FILENO, STDOUT_FILENO);

  if (wait_for_stdin) {
    char line[64];
    if (!fgets(line, sizeof line, stdin) && !stop_requested) {
      /* stdin closed: start anyway */
    }
  }

  int state = cpu_Running;
  const uint64_t run_start_us = wall_us();
  uint64_t start_us = run_start_us; /* wall time at which simulated time was zero, for pacing */
  avr_cycle_count_t next_pace = avr->cycle + PACE_CHECK_CYCLES;
  while (!stop_requested) {
    state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) break;
    if (!free_running && avr->cycle >= next_pace) {
      next_pace = avr->cycle + PACE_CHECK_CYCLES;
      uint64_t sim_us = avr->cycle * 1000000u / avr->frequency;
      uint64_t now_us = wall_us();
      uint64_t elapsed_us = now_us - start_us;
      if (sim_us > elapsed_us + PACE_SLACK_US) {
        usleep((useconds_t)(sim_us - elapsed_us));
      } else if (elapsed_us > sim_us + PACE_MAX_LAG_US) {
        start_us = now_us - sim_us; /* fell behind (CPU busy): carry on from here rather than race to catch up */
      }
    }
  }

  uint64_t sim_ms = avr->cycle * 1000u / avr->frequency;
  uint64_t elapsed_ms = (wall_us() - run_start_us) / 1000u;
  fprintf(stderr, "theta_sim_host: stopped after %llu ms simulated in %llu ms wall time\n",
          (unsigned long long)sim_ms, (unsigned long long)elapsed_ms);
  fprintf(stderr, "theta_sim_host: %llu pulses timed, %llu outside their servo's limits (worst by %.3f us)\n",
          pulses_timed, pulses_outside, worst_excess_us);
  long latency = servo_interrupt_latency_ticks(&firmware);
  if (latency >= 0) {
    fprintf(stderr, "theta_sim_host: servo interrupt latency at most %.1f us\n", latency / 2.0);
  }
  pty_bridge_stop();
  if (pulses_file) fclose(pulses_file);
  if (state == cpu_Crashed) {
    fprintf(stderr, "theta_sim_host: the simulated CPU crashed\n");
    return 2;
  }
  return 0;
}
