/*
 * harness.c - a simulated Arduino Nano (ATmega328P at 16 MHz, simavr) running gflow's
 * firmware, with its UART0 on a pty, its analog inputs fed from a value source and its PWM
 * pins recorded.
 *
 * stdout carries machine-readable lines only (simavr's own chatter is sent to stderr):
 *   PTY /dev/pts/N                  first line: the serial port to open
 *   BAUD <nominal> <actual>         whenever the firmware (re)configures UART0
 *   RESET watchdog sim_s=...        the watchdog reset the chip (it runs on from its reset)
 *   TICKS n=... min=... mean=... max=... entry_max=...   before EXIT, when the firmware
 *                                   marked ticks (gflow_deployed: GPIOR0 = 1 as a tick
 *                                   begins, 2 at its end, 0 for no tick); cycles from the
 *                                   Timer2 compare match that made the tick due to its end
 *   WRITES n=... min=... mean=... max=...   after TICKS, when the firmware marked its duties'
 *                                   write in a tick (GPIOR0 = 3): cycles from the due time
 *   EXIT <reason> sim_s=... wall_s=... max_lag_ms=... reanchors=...   last line
 * stdin accepts commands, one a line:
 *   adc <channel> <volts>           set a constant voltage on A<channel>
 *   quit                            stop (as SIGTERM or SIGINT do)
 *
 * Run `harness --help` for the flags. Built by `make -C firmware sim`.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "parts/uart_pty.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_interrupts.h"
#include "sim_time.h"

#define F_CPU_HZ 16000000UL
#define NUM_ADC 8
#define TICK_US_DEFAULT 100
#define LAG_REANCHOR_S 0.020

/* ATmega328P data-space addresses (avr/iom328p.h: _SFR_IO8(x) is x + 0x20). */
#define REG_PINB 0x23
#define REG_DDRB 0x24
#define REG_PORTB 0x25
#define REG_DDRD 0x2A
#define REG_PORTD 0x2B
#define REG_TCCR0A 0x44
#define REG_OCR0A 0x47
#define REG_OCR0B 0x48
#define REG_TCCR1A 0x80
#define REG_TCCR1B 0x81
#define REG_OCR1AL 0x88
#define REG_OCR1BL 0x8A
#define REG_TCCR2A 0xB0
#define REG_OCR2A 0xB3
#define REG_OCR2B 0xB4
#define REG_UCSR0A 0xC0
#define REG_UCSR0B 0xC1
#define REG_UBRR0L 0xC4
#define REG_UBRR0H 0xC5
#define REG_GPIOR0 0x3E
#define REG_MCUSR 0x54
#define BIT_WDRF 3
#define TIMER2_COMPA_VECTOR 7 /* TIMER2_COMPA_vect_num */
#define BIT_U2X0 1
#define BIT_RXEN0 4
#define BIT_TXEN0 3
#define BIT_COMA1 7 /* COMnA1 in TCCRnA: output compare A drives its pin */
#define BIT_COMB1 5 /* COMnB1 in TCCRnA: output compare B drives its pin */
#define USART_RX_VECTOR 18 /* USART_RX_vect_num */

/* The six PWM pins of the Nano and the registers behind each (Arduino's analogWrite turns
 * the compare output on for duties 1..254 and drives the pin as a plain output for 0, 255). */
typedef struct {
  int arduino_pin;
  char port;        /* 'B' or 'D' */
  int bit;          /* bit in the port */
  uint16_t tccra;   /* timer control register A */
  int com_bit;      /* COMnx1 bit in it */
  uint16_t ocr;     /* output compare register (low byte) */
} pwm_pin_t;

static const pwm_pin_t PWM_PINS[] = {
    {3, 'D', 3, REG_TCCR2A, BIT_COMB1, REG_OCR2B},
    {5, 'D', 5, REG_TCCR0A, BIT_COMB1, REG_OCR0B},
    {6, 'D', 6, REG_TCCR0A, BIT_COMA1, REG_OCR0A},
    {9, 'B', 1, REG_TCCR1A, BIT_COMA1, REG_OCR1AL},
    {10, 'B', 2, REG_TCCR1A, BIT_COMB1, REG_OCR1BL},
    {11, 'B', 3, REG_TCCR2A, BIT_COMA1, REG_OCR2A},
};
#define NUM_PWM ((int)(sizeof(PWM_PINS) / sizeof(PWM_PINS[0])))

/* The seed paper's beam: Y(s)/V(s) = 337.5 / (s^2 + 8.1 s + 5994), y in mm, V coil volts;
 * the Hall sensor's calibration table maps displacement (mm) to volts. */
static const double BEAM_NUM = 337.5, BEAM_A1 = 8.1, BEAM_A0 = 5994.0;
static const double CAL_MM[] = {0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5,
                                1.75, 2.0, 2.25, 2.5, 2.75, 3.0};
static const double CAL_V[] = {0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38,
                               2.43, 2.45, 2.46, 2.48, 2.49, 2.51};
#define CAL_N ((int)(sizeof(CAL_MM) / sizeof(CAL_MM[0])))
/* The operating point the linear model is taken about: 1 mm keeps the whole +-12 V swing
 * (+-0.68 mm at the DC gain 337.5/5994 mm/V) inside the table (as gflow's virtual Nano). */
#define BEAM_OFFSET_MM_DEFAULT 1.0

typedef enum { SRC_CONSTANT, SRC_FILE, SRC_BEAM } source_kind_t;

typedef struct {
  source_kind_t kind;
  double volts;          /* SRC_CONSTANT */
  double* t;             /* SRC_FILE: times (s), ascending */
  double* v;             /* SRC_FILE: volts */
  size_t n;
} adc_source_t;

typedef struct {
  /* options */
  const char* elf_path;
  const char* pwm_csv_path;
  const char* uart_log_path;
  const char* tick_csv_path;
  double speed;          /* 1 real time, 0 unthrottled, else a factor */
  double duration_s;     /* 0: until stopped */
  double vcc;
  double tick_us;
  double record_period_s;
  double supply_v;
  double beam_offset_mm;
  int beam_pin_a, beam_pin_b;
  int beam_enabled;
  adc_source_t adc[NUM_ADC];

  /* state */
  avr_t* avr;
  uart_pty_t pty;
  FILE* ctl;             /* the real stdout: machine-readable lines */
  FILE* pwm_csv;
  FILE* uart_log;
  avr_cycle_count_t tick_cycles;
  int duty[NUM_PWM];
  int duty_valid;
  double last_record_s;
  double beam_y, beam_v;  /* displacement (mm) and its rate (mm/s) */
  avr_cycle_count_t beam_cycle;  /* the cycle the beam's state is at */
  int pwm_wave;          /* --pwm-wave: D9/D10's coil voltage is Timer1's waveform, not the duty */
  double coil_v;
  uint16_t ubrr;
  int uart_on;
  int u2x;
  struct timespec wall_start;
  double anchor_s;       /* wall time at which simulated time 0 is due (moves on re-anchoring) */
  double max_lag_s;
  unsigned reanchors;
  unsigned ticks;
  /* ticks the firmware marked (GPIOR0) */
  FILE* tick_csv;
  avr_cycle_count_t tick_due, tick_entry;
  unsigned long marked, wdt_resets;
  int wdrf_seen;
  avr_cycle_count_t marked_min, marked_max, entry_max;
  double marked_sum;
  /* GPIOR0 = 3 within a marked tick: its duties written (cycles from the tick's due time) */
  unsigned long written;
  avr_cycle_count_t written_min, written_max;
  double written_sum;
} harness_t;

static harness_t H;
/* 0 running; STOP_SIGNAL from a signal or 'quit'; STOP_DURATION at --duration. */
enum { STOP_SIGNAL = 1, STOP_DURATION = 2 };
static volatile sig_atomic_t stop_requested = 0;

static void on_signal(int sig) {
  (void)sig;
  stop_requested = STOP_SIGNAL;
}

static void die(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  fprintf(stderr, "harness: error: ");
  vfprintf(stderr, fmt, ap);
  fprintf(stderr, "\n");
  va_end(ap);
  exit(2);
}

static double wall_now_s(void) {
  struct timespec now;
  clock_gettime(CLOCK_MONOTONIC, &now);
  return (double)(now.tv_sec - H.wall_start.tv_sec) +
         1e-9 * (double)(now.tv_nsec - H.wall_start.tv_nsec);
}

static double sim_now_s(void) { return (double)H.avr->cycle / (double)H.avr->frequency; }

/* ---- Value sources ------------------------------------------------------------------- */

static double interp(const double* x, const double* y, size_t n, double at) {
  if (at <= x[0]) return y[0];
  if (at >= x[n - 1]) return y[n - 1];
  size_t i = 1;
  while (x[i] < at) ++i;
  double f = (at - x[i - 1]) / (x[i] - x[i - 1]);
  return y[i - 1] + f * (y[i] - y[i - 1]);
}

static double hall_volts(double displacement_mm) {
  return interp(CAL_MM, CAL_V, CAL_N, displacement_mm);
}

static double source_volts(int channel, double t) {
  const adc_source_t* s = &H.adc[channel];
  switch (s->kind) {
    case SRC_CONSTANT: return s->volts;
    case SRC_FILE: return interp(s->t, s->v, s->n, t);
    case SRC_BEAM: return hall_volts(H.beam_offset_mm + H.beam_y);
  }
  return 0.0;
}

static void load_volts_file(adc_source_t* s, const char* path) {
  FILE* f = fopen(path, "r");
  if (!f) die("cannot open ADC file %s: %s", path, strerror(errno));
  size_t cap = 64;
  s->t = malloc(cap * sizeof(double));
  s->v = malloc(cap * sizeof(double));
  s->n = 0;
  char line[256];
  int lineno = 0;
  while (fgets(line, sizeof line, f)) {
    ++lineno;
    char* p = line;
    while (*p == ' ' || *p == '\t') ++p;
    if (*p == '#' || *p == '\n' || *p == '\r' || *p == '\0') continue;
    double t, v;
    if (sscanf(p, "%lf , %lf", &t, &v) != 2) {
      if (s->n == 0 && lineno == 1) continue; /* a header line */
      die("%s:%d: expected 'time_s,volts'", path, lineno);
    }
    if (s->n > 0 && t < s->t[s->n - 1]) die("%s:%d: times must not decrease", path, lineno);
    if (s->n == cap) {
      cap *= 2;
      s->t = realloc(s->t, cap * sizeof(double));
      s->v = realloc(s->v, cap * sizeof(double));
    }
    s->t[s->n] = t;
    s->v[s->n] = v;
    ++s->n;
  }
  fclose(f);
  if (s->n == 0) die("%s: no 'time_s,volts' rows", path);
  s->kind = SRC_FILE;
}

static void set_adc_input(int channel, double volts) {
  if (volts < 0) volts = 0;
  if (volts > H.vcc) volts = H.vcc;
  avr_raise_irq(avr_io_getirq(H.avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel),
                (uint32_t)lround(volts * 1000.0)); /* simavr takes millivolts */
}

static void beam_advance_to(avr_cycle_count_t cycle);

/* A conversion starts: every channel's volts at this cycle (the beam moved to it), as the ADC's
 * sample-and-hold takes them; simavr converts what it was given when the result is read. */
static void on_adc_trigger(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  beam_advance_to(H.avr->cycle);
  double t = sim_now_s();
  for (int ch = 0; ch < NUM_ADC; ++ch) set_adc_input(ch, source_volts(ch, t));
}

/* ---- PWM observation ----------------------------------------------------------------- */

/* The analogWrite() value a pin shows: the compare register while the timer drives the
 * pin, else 255 or 0 by the pin's output level. */
static int pin_duty(const pwm_pin_t* p) {
  const uint8_t* d = H.avr->data;
  if (d[p->tccra] & (1u << p->com_bit)) return d[p->ocr];
  uint16_t ddr = p->port == 'B' ? REG_DDRB : REG_DDRD;
  uint16_t port = p->port == 'B' ? REG_PORTB : REG_PORTD;
  int is_output = (d[ddr] >> p->bit) & 1;
  int high = (d[port] >> p->bit) & 1;
  return is_output && high ? 255 : 0;
}

static int pwm_index(int arduino_pin) {
  for (int i = 0; i < NUM_PWM; ++i)
    if (PWM_PINS[i].arduino_pin == arduino_pin) return i;
  return -1;
}

static void write_csv_header(void) {
  if (!H.pwm_csv) return;
  fprintf(H.pwm_csv, "t_s");
  for (int i = 0; i < NUM_PWM; ++i) fprintf(H.pwm_csv, ",d%d", PWM_PINS[i].arduino_pin);
  if (H.beam_enabled) fprintf(H.pwm_csv, ",coil_v,y_mm,hall_v");
  fprintf(H.pwm_csv, "\n");
  fflush(H.pwm_csv);
}

static void write_csv_row(double t) {
  if (!H.pwm_csv) return;
  fprintf(H.pwm_csv, "%.6f", t);
  for (int i = 0; i < NUM_PWM; ++i) fprintf(H.pwm_csv, ",%d", H.duty[i]);
  if (H.beam_enabled)
    fprintf(H.pwm_csv, ",%.4f,%.6f,%.4f", H.coil_v, H.beam_y,
            hall_volts(H.beam_offset_mm + H.beam_y));
  fprintf(H.pwm_csv, "\n");
  fflush(H.pwm_csv);
  H.last_record_s = t;
}

static void observe_pwm(double t) {
  int changed = !H.duty_valid;
  for (int i = 0; i < NUM_PWM; ++i) {
    int d = pin_duty(&PWM_PINS[i]);
    if (d != H.duty[i]) changed = 1;
    H.duty[i] = d;
  }
  H.duty_valid = 1;
  if (changed || (H.record_period_s > 0 && t - H.last_record_s >= H.record_period_s))
    write_csv_row(t);
}

/* ---- Beam plant ---------------------------------------------------------------------- */

static void beam_derivative(double y, double v, double u, double* dy, double* dv) {
  *dy = v;
  *dv = BEAM_NUM * u - BEAM_A1 * v - BEAM_A0 * y;
}

/* One RK4 step of the beam with the coil voltage held over the step. */
static int coil_duty(int i);

static void beam_step(double dt) {
  int ia = pwm_index(H.beam_pin_a), ib = pwm_index(H.beam_pin_b);
  double u = H.supply_v * (double)(coil_duty(ia) - coil_duty(ib)) / 255.0;
  H.coil_v = u;
  double y = H.beam_y, v = H.beam_v;
  double k1y, k1v, k2y, k2v, k3y, k3v, k4y, k4v;
  beam_derivative(y, v, u, &k1y, &k1v);
  beam_derivative(y + 0.5 * dt * k1y, v + 0.5 * dt * k1v, u, &k2y, &k2v);
  beam_derivative(y + 0.5 * dt * k2y, v + 0.5 * dt * k2v, u, &k3y, &k3v);
  beam_derivative(y + dt * k3y, v + dt * k3v, u, &k4y, &k4v);
  H.beam_y = y + dt / 6.0 * (k1y + 2 * k2y + 2 * k3y + k4y);
  H.beam_v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v);
}

/* The beam to the given cycle with the coil voltage it has had since its last event, in RK4 steps
 * of at most the observation tick: the coil's voltage changes when the firmware writes a PWM
 * register, and the ADC samples the Hall sensor when a conversion starts, at those cycles (not
 * on the observation tick's grid). */
static void beam_advance_to(avr_cycle_count_t cycle) {
  if (!H.beam_enabled || cycle <= H.beam_cycle) return;
  double left = (double)(cycle - H.beam_cycle) / (double)H.avr->frequency, most = H.tick_us * 1e-6;
  while (left > 0) {
    double h = left < most ? left : most;
    beam_step(h);
    left -= h;
  }
  H.beam_cycle = cycle;
}

/* ---- Timer1's waveform (--pwm-wave) ----------------------------------------------------
 * By default the coil sees a pin's duty as a voltage from the cycle it is written (the PWM's
 * average, at once). With --pwm-wave, D9 and D10 (OC1A, OC1B) in Timer1's 8-bit phase-correct
 * mode (WGM13:0 = 1, the Arduino core's and gflow_deployed's) drive the coil with the
 * waveform a real ATmega328P makes: the timer counts 0..255 and back (510 counts a period at
 * the prescaler's rate, tracked here from TCCR1B's writes), a compare output is high while the
 * count is below its compare value (cleared at the match counting up, set at it counting
 * down), and a compare value written takes effect at TOP (the double buffer of the PWM modes).
 * The beam moves to each edge and each TOP; other modes and pins keep the duty. */
#define T1_PERIOD 510
static const unsigned T1_PRESCALER[8] = {0, 1, 8, 64, 256, 1024, 0, 0}; /* CS12:0 (6, 7: external: none) */

static struct {
  avr_cycle_count_t ref;   /* the cycle `phase` holds at */
  uint64_t phase;          /* cycles into the period at ref */
  unsigned prescaler;      /* 0: stopped */
  int ocr[2];              /* the compare values in force (taken at TOP): OC1A, OC1B */
  int armed;               /* an event timer is registered */
} T1;

static int t1_pwm_mode(void) {
  const uint8_t* d = H.avr->data;
  return (d[REG_TCCR1A] & 3) == 1 && (d[REG_TCCR1B] & 0x18) == 0; /* WGM13:0 = 0001 */
}

static uint64_t t1_phase(avr_cycle_count_t now) {
  if (T1.prescaler == 0) return T1.phase;
  return (T1.phase + (now - T1.ref)) % ((uint64_t)T1_PERIOD * T1.prescaler);
}

/* The compare output's level at count n of the period (0..509) for compare value c. */
static int t1_high(unsigned n, int c) { return (int)n < c || (int)n >= T1_PERIOD - c; }

static int t1_level(int which, avr_cycle_count_t now) {
  if (T1.prescaler == 0) return T1.ocr[which] >= 255;
  return t1_high((unsigned)(t1_phase(now) / T1.prescaler), T1.ocr[which]);
}

/* What the coil sees of PWM pin i: its duty, or (--pwm-wave, D9/D10 driven by Timer1's
 * phase-correct PWM) 255 or 0 by the waveform's level now. */
static int coil_duty(int i) {
  const pwm_pin_t* p = &PWM_PINS[i];
  if (!H.pwm_wave || p->tccra != REG_TCCR1A || !t1_pwm_mode() ||
      !(H.avr->data[p->tccra] & (1u << p->com_bit)))
    return H.duty[i];
  return t1_level(p->ocr == REG_OCR1AL ? 0 : 1, H.beam_cycle) ? 255 : 0;  /* the level since the last event */
}

/* The next count at which a level changes or TOP comes, after count n. */
static unsigned t1_next_count(unsigned n) {
  unsigned best = T1_PERIOD + 255; /* the next period's TOP */
  unsigned cand[5] = {255, (unsigned)T1.ocr[0], (unsigned)(T1_PERIOD - T1.ocr[0]), (unsigned)T1.ocr[1],
                      (unsigned)(T1_PERIOD - T1.ocr[1])};
  for (int k = 0; k < 5; ++k) {
    unsigned c = cand[k] % T1_PERIOD;
    unsigned at = c > n ? c : c + T1_PERIOD;
    if (at < best) best = at;
  }
  return best;
}

static avr_cycle_count_t on_t1_event(struct avr_t* avr, avr_cycle_count_t when, void* param);

static void t1_schedule(avr_cycle_count_t now) {
  if (T1.armed) avr_cycle_timer_cancel(H.avr, on_t1_event, NULL);
  T1.armed = 0;
  if (!H.pwm_wave || T1.prescaler == 0 || !t1_pwm_mode()) return;
  uint64_t ph = t1_phase(now);
  unsigned n = (unsigned)(ph / T1.prescaler);
  uint64_t at = (uint64_t)t1_next_count(n) * T1.prescaler;
  avr_cycle_timer_register(H.avr, (avr_cycle_count_t)(at - ph), on_t1_event, NULL);
  T1.armed = 1;
}

/* An edge or TOP: the beam moves to it under the levels before it; at TOP the buffered compare
 * values take effect. */
static avr_cycle_count_t on_t1_event(struct avr_t* avr, avr_cycle_count_t when, void* param) {
  (void)param;
  beam_advance_to(when);
  unsigned n = (unsigned)(t1_phase(when) / T1.prescaler);
  if (n == 255) {
    T1.ocr[0] = avr->data[REG_OCR1AL];
    T1.ocr[1] = avr->data[REG_OCR1BL];
  }
  uint64_t ph = t1_phase(when);
  return when + (avr_cycle_count_t)((uint64_t)t1_next_count((unsigned)(ph / T1.prescaler)) * T1.prescaler - ph);
}

/* TCCR1B written: the count goes on from where it is at the new prescaler's rate. */
static void t1_retime(avr_cycle_count_t now) {
  unsigned ps = T1_PRESCALER[H.avr->data[REG_TCCR1B] & 7];
  if (ps == T1.prescaler) return;
  uint64_t ph = t1_phase(now);
  T1.phase = T1.prescaler ? (ph / T1.prescaler) * ps + (ph % T1.prescaler) * ps / T1.prescaler : 0;
  T1.prescaler = ps;
  T1.ref = now;
}

/* A write to a register a PWM pin's level depends on (compare register, timer control, port,
 * direction): the beam moves to this cycle under the old duty, then the new one is read. */
static void on_pwm_register(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  beam_advance_to(H.avr->cycle);
  observe_pwm(sim_now_s());
  if (H.pwm_wave) {
    t1_retime(H.avr->cycle);
    if (!t1_pwm_mode()) {  /* outside the PWM modes a compare value acts at once */
      T1.ocr[0] = H.avr->data[REG_OCR1AL];
      T1.ocr[1] = H.avr->data[REG_OCR1BL];
    }
    t1_schedule(H.avr->cycle);
  }
}

static void watch_pwm_registers(void) {
  uint16_t addrs[5 + 2 * NUM_PWM];
  int n = 0;
  addrs[n++] = REG_DDRB;
  addrs[n++] = REG_PORTB;
  addrs[n++] = REG_DDRD;
  addrs[n++] = REG_PORTD;
  addrs[n++] = REG_TCCR1B;
  for (int i = 0; i < NUM_PWM; ++i) {
    addrs[n++] = PWM_PINS[i].tccra;
    addrs[n++] = PWM_PINS[i].ocr;
  }
  for (int i = 0; i < n; ++i) {
    int seen = 0;
    for (int j = 0; j < i; ++j) seen |= addrs[j] == addrs[i];
    if (!seen)
      avr_irq_register_notify(avr_iomem_getirq(H.avr, addrs[i], NULL, AVR_IOMEM_IRQ_ALL), on_pwm_register, NULL);
  }
}

/* ---- UART observation ---------------------------------------------------------------- */

static const uint32_t STANDARD_BAUDS[] = {300, 600, 1200, 2400, 4800, 9600, 14400,
                                          19200, 28800, 31250, 38400, 57600, 115200,
                                          250000, 500000, 1000000};

static void observe_baud(void) {
  const uint8_t* d = H.avr->data;
  uint16_t ubrr = (uint16_t)(d[REG_UBRR0L] | ((d[REG_UBRR0H] & 0x0F) << 8));
  int on = ((d[REG_UCSR0B] >> BIT_RXEN0) & 1) && ((d[REG_UCSR0B] >> BIT_TXEN0) & 1);
  int u2x = (d[REG_UCSR0A] >> BIT_U2X0) & 1;
  if (on == H.uart_on && (!on || (ubrr == H.ubrr && u2x == H.u2x))) return;
  H.uart_on = on;
  H.ubrr = ubrr;
  H.u2x = u2x;
  if (!on) return;
  double actual = (double)F_CPU_HZ / ((u2x ? 8.0 : 16.0) * (ubrr + 1));
  uint32_t nominal = STANDARD_BAUDS[0];
  for (size_t i = 0; i < sizeof STANDARD_BAUDS / sizeof STANDARD_BAUDS[0]; ++i)
    if (fabs(STANDARD_BAUDS[i] - actual) < fabs(nominal - actual)) nominal = STANDARD_BAUDS[i];
  fprintf(H.ctl, "BAUD %u %.0f\n", nominal, actual);
  fflush(H.ctl);
}

/* UART log rows: 'in' when a byte enters the UART's receive FIFO from the pty, 'rxc' when
 * the UART has received it (its RX interrupt becomes pending), 'out' when the firmware writes
 * it to UDR0. */
static void on_uart_byte(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  fprintf(H.uart_log, "%llu,%s,%02X\n", (unsigned long long)H.avr->cycle,
          (const char*)param, value & 0xFF);
}

static void on_rx_pending(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  if (value) fprintf(H.uart_log, "%llu,rxc,\n", (unsigned long long)H.avr->cycle);
}

/* ---- Tick marks ------------------------------------------------------------------------ */

/* The Timer2 compare match that makes a tick due: its interrupt becomes pending. */
static void on_tick_due(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  if (value) H.tick_due = H.avr->cycle;
}

/* GPIOR0 writes: 1 a tick (or a base period of a divided rate) begins, 2 a tick ended, 0 it was
 * no tick. A tick runs with interrupts enabled, so marks nest: each 1 keeps the compare match
 * that made it due, each 0 or 2 takes back the latest. */
#define MARK_DEPTH 8
static avr_cycle_count_t mark_due[MARK_DEPTH], mark_entry[MARK_DEPTH];
static int mark_depth = 0;

static void on_gpior0(struct avr_t* avr, avr_io_addr_t addr, uint8_t v, void* param) {
  (void)param;
  avr->data[addr] = v;
  if (v == 3) { /* the duties written: the tick goes on */
    if (mark_depth == 0 || mark_depth > MARK_DEPTH) return;
    avr_cycle_count_t w = avr->cycle - mark_due[mark_depth - 1];
    if (H.written == 0 || w < H.written_min) H.written_min = w;
    if (w > H.written_max) H.written_max = w;
    H.written_sum += (double)w;
    ++H.written;
    return;
  }
  if (v == 1) {
    if (mark_depth < MARK_DEPTH) {
      mark_due[mark_depth] = H.tick_due;
      mark_entry[mark_depth] = avr->cycle;
    }
    ++mark_depth;
    return;
  }
  if (mark_depth == 0) return;
  --mark_depth;
  if (v != 2 || mark_depth >= MARK_DEPTH) return;
  avr_cycle_count_t due = mark_due[mark_depth];
  avr_cycle_count_t cycles = avr->cycle - due, entry = mark_entry[mark_depth] - due;
  if (H.marked == 0 || cycles < H.marked_min) H.marked_min = cycles;
  if (cycles > H.marked_max) H.marked_max = cycles;
  if (entry > H.entry_max) H.entry_max = entry;
  H.marked_sum += (double)cycles;
  ++H.marked;
  if (H.tick_csv)
    fprintf(H.tick_csv, "%llu,%llu,%llu\n", (unsigned long long)due, (unsigned long long)entry,
            (unsigned long long)cycles);
}

/* ---- Control --------------------------------------------------------------------------- */

static void poll_stdin(void) {
  static char buffer[256];
  static size_t used = 0;
  struct pollfd pfd = {.fd = STDIN_FILENO, .events = POLLIN};
  while (poll(&pfd, 1, 0) > 0 && (pfd.revents & POLLIN)) {
    ssize_t r = read(STDIN_FILENO, buffer + used, sizeof buffer - 1 - used);
    if (r <= 0) return; /* EOF or error: keep running, stdin is optional */
    used += (size_t)r;
    buffer[used] = '\0';
    char* line;
    char* newline;
    while ((newline = strchr(buffer, '\n')) != NULL) {
      *newline = '\0';
      line = buffer;
      int ch;
      double volts;
      if (sscanf(line, "adc %d %lf", &ch, &volts) == 2 && ch >= 0 && ch < NUM_ADC) {
        H.adc[ch].kind = SRC_CONSTANT;
        H.adc[ch].volts = volts;
        set_adc_input(ch, volts);
      } else if (strncmp(line, "quit", 4) == 0) {
        stop_requested = STOP_SIGNAL;
      } else if (line[0] != '\0') {
        fprintf(stderr, "harness: unknown command '%s'\n", line);
      }
      size_t consumed = (size_t)(newline - buffer) + 1;
      memmove(buffer, newline + 1, used - consumed + 1);
      used -= consumed;
    }
    if (used == sizeof buffer - 1) used = 0; /* an overlong line: drop it */
  }
}

/* Keeps simulated time on the wall clock (scaled by --speed). When the host falls behind by
 * more than LAG_REANCHOR_S (a busy machine), the schedule restarts from now instead of running
 * flat out to catch up, which would squeeze the firmware's timeouts. */
static void throttle(double sim_s) {
  if (H.speed <= 0) return;
  double ahead = H.anchor_s + sim_s / H.speed - wall_now_s();
  if (ahead > 200e-6) {
    struct timespec ts = {.tv_sec = (time_t)ahead,
                          .tv_nsec = (long)((ahead - (double)(time_t)ahead) * 1e9)};
    nanosleep(&ts, NULL);
  } else if (-ahead > LAG_REANCHOR_S) {
    if (-ahead > H.max_lag_s) H.max_lag_s = -ahead;
    H.anchor_s += -ahead;
    ++H.reanchors;
  }
}

static avr_cycle_count_t on_tick(struct avr_t* avr, avr_cycle_count_t when, void* param) {
  (void)param;
  double t = (double)when / (double)avr->frequency;
  beam_advance_to(when);
  observe_pwm(t);
  observe_baud();
  if (H.duration_s > 0 && t >= H.duration_s) stop_requested = STOP_DURATION;
  throttle(t);
  if (++H.ticks % 64 == 0) poll_stdin();
  return when + H.tick_cycles;
}

/* MCUSR writes: the firmware clears the reset flags early; a watchdog reset's flag is noted. */
static void on_mcusr(struct avr_t* avr, avr_io_addr_t addr, uint8_t v, void* param) {
  (void)param;
  if ((avr->data[addr] >> BIT_WDRF) & 1) H.wdrf_seen = 1;
  avr->data[addr] = v;
}

/* A reset of the chip (the watchdog's) clears simavr's cycle timers: the observation tick is
 * registered again, and the reset is reported. */
static void on_chip_reset(void) {
  ++H.wdt_resets;
  int watchdog = H.wdrf_seen || ((H.avr->data[REG_MCUSR] >> BIT_WDRF) & 1);
  fprintf(H.ctl, "RESET %s sim_s=%.6f\n", watchdog ? "watchdog" : "other", sim_now_s());
  H.wdrf_seen = 0;
  fflush(H.ctl);
  H.uart_on = 0;
  mark_depth = 0;
  if (H.beam_cycle > H.avr->cycle) H.beam_cycle = H.avr->cycle;
  avr_cycle_timer_register(H.avr, H.tick_cycles, on_tick, NULL);
  T1.prescaler = 0;  /* the registers are back at their reset values: Timer1 stopped */
  T1.phase = 0;
  T1.ocr[0] = T1.ocr[1] = 0;
  T1.armed = 0;      /* the reset cleared the cycle timers */
}

/* ---- Set-up ---------------------------------------------------------------------------- */

static void usage(FILE* out) {
  fprintf(out,
          "usage: harness --elf FILE [options]\n"
          "  --elf FILE             firmware to run (build/gflow_linx.elf)\n"
          "  --adc CH=VOLTS         constant voltage on A<CH> (0..7); default 0 V\n"
          "  --adc-file CH=PATH     A<CH> from a file of 'time_s,volts' rows (linear, held\n"
          "                         at the ends)\n"
          "  --beam                 A<CH> (--beam-channel, default 0) from the seed paper's\n"
          "                         beam driven by the PWM pins: coil volts = supply *\n"
          "                         (duty A - duty B) / 255, 337.5/(s^2+8.1s+5994), Hall\n"
          "                         calibration table\n"
          "  --beam-channel CH      analog channel of the Hall sensor (0)\n"
          "  --beam-offset-mm MM    operating point added to the plant output (1.0)\n"
          "  --beam-pins A,B        MDD3A inputs A (forward) and B (backward) (9,10)\n"
          "  --supply-v V           MDD3A supply (12)\n"
          "  --pwm-csv PATH         record PWM duties (analogWrite value per pin) over time\n"
          "  --record-period S      also write a CSV row every S simulated seconds (0: on\n"
          "                         change only)\n"
          "  --uart-log PATH        log UART0 traffic in CPU cycles: cycle,dir,byte with dir\n"
          "                         in (byte reaches the UART), rxc (UART has received a\n"
          "                         byte), out (firmware writes a byte)\n"
          "  --tick-csv PATH        the firmware's marked ticks: due_cycle,entry_cycles,cycles\n"
          "  --speed X              1 real time (default), 0 as fast as possible, else a\n"
          "                         factor of real time\n"
          "  --duration S           stop after S simulated seconds (default: run until\n"
          "                         'quit', SIGTERM or SIGINT)\n"
          "  --vcc V                AVcc, the ADC reference (5.0)\n"
          "  --tick-us US           observation and plant step (100)\n"
          "  --pwm-wave             the coil sees D9/D10 as Timer1's phase-correct waveform (edges\n"
          "                         at the compare matches, a compare value taken at TOP), not\n"
          "                         the duty's average from its write\n");
}

static int parse_channel_arg(const char* arg, const char* flag, const char** rest) {
  char* end;
  long ch = strtol(arg, &end, 10);
  if (end == arg || *end != '=' || ch < 0 || ch >= NUM_ADC)
    die("%s expects CH=VALUE with CH in 0..7, got '%s'", flag, arg);
  *rest = end + 1;
  return (int)ch;
}

static double parse_double(const char* arg, const char* flag) {
  char* end;
  double v = strtod(arg, &end);
  if (end == arg || *end != '\0') die("%s expects a number, got '%s'", flag, arg);
  return v;
}

static void parse_args(int argc, char** argv) {
  enum {
    OPT_ELF = 1000, OPT_ADC, OPT_ADC_FILE, OPT_BEAM, OPT_BEAM_CHANNEL, OPT_BEAM_OFFSET,
    OPT_BEAM_PINS, OPT_SUPPLY, OPT_PWM_CSV, OPT_RECORD_PERIOD, OPT_UART_LOG, OPT_SPEED,
    OPT_DURATION, OPT_VCC, OPT_TICK, OPT_TICK_CSV, OPT_PWM_WAVE, OPT_HELP
  };
  static const struct option options[] = {
      {"elf", required_argument, 0, OPT_ELF},
      {"adc", required_argument, 0, OPT_ADC},
      {"adc-file", required_argument, 0, OPT_ADC_FILE},
      {"beam", no_argument, 0, OPT_BEAM},
      {"beam-channel", required_argument, 0, OPT_BEAM_CHANNEL},
      {"beam-offset-mm", required_argument, 0, OPT_BEAM_OFFSET},
      {"beam-pins", required_argument, 0, OPT_BEAM_PINS},
      {"supply-v", required_argument, 0, OPT_SUPPLY},
      {"pwm-csv", required_argument, 0, OPT_PWM_CSV},
      {"record-period", required_argument, 0, OPT_RECORD_PERIOD},
      {"uart-log", required_argument, 0, OPT_UART_LOG},
      {"speed", required_argument, 0, OPT_SPEED},
      {"duration", required_argument, 0, OPT_DURATION},
      {"vcc", required_argument, 0, OPT_VCC},
      {"tick-us", required_argument, 0, OPT_TICK},
      {"tick-csv", required_argument, 0, OPT_TICK_CSV},
      {"pwm-wave", no_argument, 0, OPT_PWM_WAVE},
      {"help", no_argument, 0, OPT_HELP},
      {0, 0, 0, 0}};
  int beam_channel = 0;
  int opt;
  const char* rest;
  while ((opt = getopt_long(argc, argv, "", options, NULL)) != -1) {
    switch (opt) {
      case OPT_ELF: H.elf_path = optarg; break;
      case OPT_ADC: {
        int ch = parse_channel_arg(optarg, "--adc", &rest);
        H.adc[ch].kind = SRC_CONSTANT;
        H.adc[ch].volts = parse_double(rest, "--adc");
        break;
      }
      case OPT_ADC_FILE: {
        int ch = parse_channel_arg(optarg, "--adc-file", &rest);
        load_volts_file(&H.adc[ch], rest);
        break;
      }
      case OPT_BEAM: H.beam_enabled = 1; break;
      case OPT_BEAM_CHANNEL:
        beam_channel = (int)parse_double(optarg, "--beam-channel");
        if (beam_channel < 0 || beam_channel >= NUM_ADC) die("--beam-channel must be 0..7");
        break;
      case OPT_BEAM_OFFSET: H.beam_offset_mm = parse_double(optarg, "--beam-offset-mm"); break;
      case OPT_BEAM_PINS:
        if (sscanf(optarg, "%d,%d", &H.beam_pin_a, &H.beam_pin_b) != 2 ||
            pwm_index(H.beam_pin_a) < 0 || pwm_index(H.beam_pin_b) < 0)
          die("--beam-pins expects two PWM pins (3,5,6,9,10,11) as A,B, got '%s'", optarg);
        break;
      case OPT_SUPPLY: H.supply_v = parse_double(optarg, "--supply-v"); break;
      case OPT_PWM_CSV: H.pwm_csv_path = optarg; break;
      case OPT_RECORD_PERIOD: H.record_period_s = parse_double(optarg, "--record-period"); break;
      case OPT_UART_LOG: H.uart_log_path = optarg; break;
      case OPT_SPEED: H.speed = parse_double(optarg, "--speed"); break;
      case OPT_DURATION: H.duration_s = parse_double(optarg, "--duration"); break;
      case OPT_VCC: H.vcc = parse_double(optarg, "--vcc"); break;
      case OPT_TICK:
        H.tick_us = parse_double(optarg, "--tick-us");
        if (H.tick_us < 1 || H.tick_us > 10000) die("--tick-us must be 1..10000");
        break;
      case OPT_TICK_CSV: H.tick_csv_path = optarg; break;
      case OPT_PWM_WAVE: H.pwm_wave = 1; break;
      case OPT_HELP: usage(stdout); exit(0);
      default: usage(stderr); exit(2);
    }
  }
  if (optind < argc) die("unexpected argument '%s' (see --help)", argv[optind]);
  if (!H.elf_path) die("--elf FILE is required (see --help)");
  if (H.beam_enabled) H.adc[beam_channel].kind = SRC_BEAM;
}

int main(int argc, char** argv) {
  H.speed = 1.0;
  H.vcc = 5.0;
  H.tick_us = TICK_US_DEFAULT;
  H.supply_v = 12.0;
  H.beam_pin_a = 9;
  H.beam_pin_b = 10;
  H.beam_offset_mm = BEAM_OFFSET_MM_DEFAULT;
  H.duty_valid = 0;
  parse_args(argc, argv);

  /* Keep our machine-readable lines on the real stdout; everything simavr prints goes to
   * stderr. */
  int ctl_fd = dup(STDOUT_FILENO);
  if (ctl_fd < 0 || dup2(STDERR_FILENO, STDOUT_FILENO) < 0) die("cannot redirect stdout");
  H.ctl = fdopen(ctl_fd, "w");
  if (!H.ctl) die("fdopen: %s", strerror(errno));
  setvbuf(stdout, NULL, _IOLBF, 0);

  /* Die with the process that started us, so a crashed test leaves no simulator behind. */
  prctl(PR_SET_PDEATHSIG, SIGTERM);
  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGINT, &sa, NULL);
  signal(SIGPIPE, SIG_IGN);

  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof firmware);
  if (elf_read_firmware(H.elf_path, &firmware) != 0) die("cannot read ELF %s", H.elf_path);
  H.avr = avr_make_mcu_by_name("atmega328p");
  if (!H.avr) die("simavr has no atmega328p");
  avr_init(H.avr);
  firmware.frequency = F_CPU_HZ;
  avr_load_firmware(H.avr, &firmware);
  H.avr->frequency = F_CPU_HZ;
  H.avr->vcc = H.avr->avcc = H.avr->aref = (uint32_t)lround(H.vcc * 1000.0);
  H.avr->log = LOG_WARNING;

  /* The pty bridge; the UART's own console dump and its poll-sleep stay off. */
  uart_pty_init(H.avr, &H.pty);
  uart_pty_connect(&H.pty, '0');
  uint32_t uart_flags = 0;
  avr_ioctl(H.avr, AVR_IOCTL_UART_SET_FLAGS('0'), &uart_flags);

  if (H.pwm_csv_path) {
    H.pwm_csv = fopen(H.pwm_csv_path, "w");
    if (!H.pwm_csv) die("cannot write %s: %s", H.pwm_csv_path, strerror(errno));
    write_csv_header();
  }
  if (H.uart_log_path) {
    H.uart_log = fopen(H.uart_log_path, "w");
    if (!H.uart_log) die("cannot write %s: %s", H.uart_log_path, strerror(errno));
    fprintf(H.uart_log, "cycle,dir,byte\n");
    avr_irq_register_notify(avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                            on_uart_byte, "in");
    avr_irq_register_notify(avr_io_getirq(H.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_byte, "out");
    avr_irq_t* rx_vector = avr_get_interrupt_irq(H.avr, USART_RX_VECTOR);
    if (rx_vector) avr_irq_register_notify(rx_vector + AVR_INT_IRQ_PENDING, on_rx_pending, NULL);
  }

  avr_irq_register_notify(avr_io_getirq(H.avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                          on_adc_trigger, NULL);
  watch_pwm_registers();
  if (H.tick_csv_path) {
    H.tick_csv = fopen(H.tick_csv_path, "w");
    if (!H.tick_csv) die("cannot write %s: %s", H.tick_csv_path, strerror(errno));
    fprintf(H.tick_csv, "due_cycle,entry_cycles,cycles\n");
  }
  avr_irq_t* tick_vector = avr_get_interrupt_irq(H.avr, TIMER2_COMPA_VECTOR);
  if (tick_vector) avr_irq_register_notify(tick_vector + AVR_INT_IRQ_PENDING, on_tick_due, NULL);
  avr_register_io_write(H.avr, REG_GPIOR0, on_gpior0, NULL);
  avr_register_io_write(H.avr, REG_MCUSR, on_mcusr, NULL);
  for (int ch = 0; ch < NUM_ADC; ++ch) set_adc_input(ch, source_volts(ch, 0.0));

  H.tick_cycles = avr_usec_to_cycles(H.avr, (uint32_t)H.tick_us);
  avr_cycle_timer_register(H.avr, H.tick_cycles, on_tick, NULL);

  fprintf(H.ctl, "PTY %s\n", H.pty.port[0].slavename);
  fflush(H.ctl);

  clock_gettime(CLOCK_MONOTONIC, &H.wall_start);
  const char* reason = "stopped";
  int status = 0;
  unsigned long steps = 0;
  for (;;) {
    int state = avr_run(H.avr);
    if ((++steps & 0xFFF) == 0 && !avr_cycle_timer_status(H.avr, on_tick, NULL)) on_chip_reset();
    if (state == cpu_Done) { reason = "done"; break; }
    if (state == cpu_Crashed) { reason = "crashed"; status = 1; break; }
    if (stop_requested) {
      reason = stop_requested == STOP_DURATION ? "duration" : "stopped";
      break;
    }
  }

  double sim_s = sim_now_s();
  if (H.pwm_csv) {
    write_csv_row(sim_s);
    fclose(H.pwm_csv);
  }
  if (H.uart_log) fclose(H.uart_log);
  if (H.tick_csv) fclose(H.tick_csv);
  if (H.marked > 0)
    fprintf(H.ctl, "TICKS n=%lu min=%llu mean=%.1f max=%llu entry_max=%llu\n", H.marked,
            (unsigned long long)H.marked_min, H.marked_sum / (double)H.marked,
            (unsigned long long)H.marked_max, (unsigned long long)H.entry_max);
  if (H.written > 0)
    fprintf(H.ctl, "WRITES n=%lu min=%llu mean=%.1f max=%llu\n", H.written,
            (unsigned long long)H.written_min, H.written_sum / (double)H.written,
            (unsigned long long)H.written_max);
  fprintf(H.ctl, "EXIT %s sim_s=%.6f wall_s=%.6f max_lag_ms=%.3f reanchors=%u\n", reason, sim_s,
          wall_now_s(), H.max_lag_s * 1e3, H.reanchors);
  fflush(H.ctl);
  /* Not uart_pty_stop(): simavr 1.6's pty thread can miss the signal it sends and then
   * never joins. Exiting closes the pty and ends that thread. */
  fflush(stdout);
  return status;
}
