// smajoint firmware for the Arduino UNO (ATmega328P, 16 MHz): the SMA joint's I/O board.
//
// Reads the encoder on A0 every 10 ms (100 Hz, the control period), drives the left and
// right SMA MOSFETs with PWM on D9/D10, switches the fan on D7, and talks the framed
// binary protocol of hardware/PROTOCOL.md at 115200 baud (COBS frames, CRC-16/CCITT).
//
// Safety lives here, not only on the PC:
//  * outputs are zero from reset until a valid HELLO, and again after BYE;
//  * a command watchdog zeroes both duties when no valid frame arrived for watchdog_ms;
//  * each side's duty is clamped to max_duty and a full-power budget (ms spent at or
//    above fp_threshold, leaking back while below) trips the side off for a cool-down;
//  * the AVR hardware watchdog resets the chip if the main loop ever hangs.
//
// Built as plain C++ (Makefile: -include Arduino.h), so functions are defined before use.
#include <avr/wdt.h>
#include <avr/interrupt.h>
#include <string.h>
#include "onboard_params.h"  // generated from hardware/onboard.py: PARAM indices, bounds, masks

// ---- pins and timing -----------------------------------------------------------------
static const uint8_t PIN_LEFT = 9;     // OC1A: left SMA MOSFET gate
static const uint8_t PIN_RIGHT = 10;   // OC1B: right SMA MOSFET gate
static const uint8_t PIN_FAN = 7;      // fan driver (logic level)
static const uint8_t PIN_LED = 13;     // on while a host session is open
static const uint8_t PIN_ENCODER = A0; // BRT38 0-5 V analog output
static const uint16_t SAMPLE_PERIOD_MS = 10;

// ---- protocol constants (mirror hardware/protocol.py) -----------------------------------
static const uint8_t PROTO_VERSION = 3;
static const uint8_t FW_VERSION = 3;
enum : uint8_t {
  T_HELLO = 0x01, T_SET = 0x02, T_CONFIG = 0x03, T_PI_CONFIG = 0x04,
  T_SETPOINT = 0x05, T_MODE = 0x06, T_STATUS_REQ = 0x07, T_BYE = 0x08, T_PARAM = 0x09,
  T_HELLO_ACK = 0x81, T_SAMPLE = 0x82, T_ACK = 0x83, T_CONFIG_ACK = 0x84,
  T_STATUS = 0x85, T_ERROR = 0x8F,
};
enum : uint8_t {
  E_BAD_CRC = 1, E_BAD_COBS = 2, E_OVERSIZE = 3, E_TOO_SHORT = 4, E_UNKNOWN_TYPE = 5,
  E_BAD_LENGTH = 6, E_NOT_CONNECTED = 7, E_BAD_SESSION = 8, E_BAD_VERSION = 9,
  E_WRONG_MODE = 10, E_BAD_VALUE = 11, E_BAD_SEQ = 12,
};
enum : uint8_t {
  F_CONNECTED = 1 << 0, F_WATCHDOG = 1 << 1, F_TRIP_LEFT = 1 << 2, F_TRIP_RIGHT = 1 << 3,
  F_ONBOARD = 1 << 4, F_FAN = 1 << 5, F_OVERRUN = 1 << 6, F_CLAMPED = 1 << 7,
};
static const uint8_t HEADER = 4;        // type, session, seq (u16 LE)
static const uint8_t MAX_FRAME = 32;    // decoded bytes, CRC included
// COBS adds exactly one byte to a block this short: a longer block on the line is OVERSIZE.
static const uint8_t MAX_ENCODED = MAX_FRAME + 1;
static const uint16_t NO_SEQ = 0xFFFF;  // reserved, as is 0: host frames carry 1..0xFFFE
static const uint8_t PWM_LEVELS = 255;   // analogWrite full scale
static const uint8_t ADC_BITS = 10;      // analogRead resolution

// Hard limits the host cannot configure past.
static const uint16_t WATCHDOG_MIN_MS = 20, WATCHDOG_MAX_MS = 1000;
static const uint16_t FULL_MAX_MS = 3000, COOLDOWN_MIN_MS = 500;
static const uint8_t FP_THRESHOLD_MIN = 128;
// The on-board law's budget: a control computation longer than this is a tick overrun
// (half the sample period: the host's target for the worst tick).
static const uint16_t CTRL_BUDGET_US = 5000;
// An on-board law's duties act this many ms after their sample, every tick alike, whatever
// the computation took: the latency the PC's duties have (control.actuation_delay_s, measured
// in emulation), so the twin models both and the two modes differ only by where the law runs.
static const uint8_t ACTUATION_DELAY_MS = 6;

// ---- state ---------------------------------------------------------------------------
struct Config {
  uint16_t watchdog_ms;
  uint8_t max_duty[2];
  uint8_t fp_threshold;   // duty at or above which the full-power budget fills
  uint16_t max_full_ms;   // budget size: continuous full power trips after this long
  uint16_t cooldown_ms;   // a tripped side stays off at least this long
};
static const Config DEFAULT_CONFIG = {250, {255, 255}, 242, 1000, 2000};

struct Counters {
  uint16_t rx_frames, crc_errors, cobs_errors, oversize, too_short, bad_session;
  uint16_t wdt_trips, fp_trips, tick_overruns, errors_sent;
  uint16_t ctrl_us_max;   // the longest on-board control computation, us (micros(): 4 us steps)
  uint16_t ctrl_us_mean;  // their mean, us
};
static uint32_t ctrl_us_sum = 0, ctrl_count = 0;

static Config cfg;
static Counters cnt;
static bool connected = false;
static uint8_t law = 0;  // MODE: 0 PC control, 1 pi, 2 signed-pi, 3 safe-bias-pi
static uint8_t session = 0;
static uint16_t sample_seq = 0;
static uint16_t ack_seq = NO_SEQ;
static uint32_t t_ms = 0;               // ms since HELLO
static uint32_t last_cmd_ms = 0;
static bool wdt_tripped = false;
static uint8_t commanded[2] = {0, 0};
static uint8_t applied[2] = {0xFF, 0xFF}; // forces the first write
static bool fan_on = false;
static uint16_t fp_budget[2] = {0, 0};
static bool tripped[2] = {false, false};
static uint32_t trip_until[2] = {0, 0};
static bool clamped = false;
static bool overrun = false;

// On-board PI (same law as controllers/pi.py; error in degrees, integral in seconds).
static float kp = 0, ki = 0, kc = 0, offset_counts = 512.0f, counts_per_deg = 1024.0f / 360.0f;
static int8_t direction = 1;
static float integ[2] = {0, 0};
static float s_integ = 0, prev_ref = 0, prev_ref_pre = 0;  // the signed PI's integral; last references
static uint8_t pending[2] = {0, 0};  // an on-board law's duties, until ACTUATION_DELAY_MS after their sample
static bool pending_valid = false;
static float ref_deg = 0;  // the on-board set-point (SETPOINT), degrees

// Pending error report (rate-limited to one ERROR frame per sample period).
static bool err_pending = false;
static uint8_t err_code = 0, err_session = 0;
static uint16_t err_seq = NO_SEQ, err_dropped = 0;

static volatile uint32_t isr_ticks = 0;
static uint32_t done_ticks = 0;

// The AVR watchdog stays enabled (at 16 ms) after a watchdog reset: switch it off before
// the C runtime's init can take longer than that.
void wdt_off_early(void) __attribute__((naked, used, section(".init3")));
void wdt_off_early(void) { MCUSR = 0; wdt_disable(); }

ISR(TIMER2_COMPA_vect) { isr_ticks++; }

// ---- CRC and COBS ----------------------------------------------------------------------
static uint16_t crc16(const uint8_t *p, uint8_t n) {  // CRC-16/CCITT-FALSE
  uint16_t c = 0xFFFF;
  while (n--) {
    c ^= (uint16_t)(*p++) << 8;
    for (uint8_t i = 0; i < 8; i++) c = (c & 0x8000) ? (c << 1) ^ 0x1021 : (c << 1);
  }
  return c;
}

// Decodes in place; returns the decoded length or -1 on a malformed block.
static int cobs_decode(uint8_t *buf, uint8_t n) {
  uint8_t r = 0, w = 0;
  while (r < n) {
    uint8_t code = buf[r++];
    if (code == 0 || r + code - 1 > n) return -1;
    for (uint8_t i = 1; i < code; i++) buf[w++] = buf[r++];
    if (code < 0xFF && r < n) buf[w++] = 0;
  }
  return w;
}

static void send_frame(uint8_t type, uint8_t sess, uint16_t seq, const uint8_t *payload, uint8_t n) {
  uint8_t raw[MAX_FRAME];
  raw[0] = type; raw[1] = sess; raw[2] = seq & 0xFF; raw[3] = seq >> 8;
  memcpy(raw + HEADER, payload, n);
  uint8_t len = HEADER + n;
  uint16_t c = crc16(raw, len);
  raw[len++] = c & 0xFF; raw[len++] = c >> 8;
  uint8_t out[MAX_ENCODED + 1];
  uint8_t w = 1, code_at = 0, code = 1;
  for (uint8_t i = 0; i < len; i++) {
    if (raw[i] == 0) { out[code_at] = code; code_at = w++; code = 1; }
    else { out[w++] = raw[i]; code++; }
  }
  out[code_at] = code;
  out[w++] = 0;
  Serial.write(out, w);
}

static void put16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put32(uint8_t *p, uint32_t v) { for (uint8_t i = 0; i < 4; i++) p[i] = v >> (8 * i); }
static uint16_t get16(const uint8_t *p) { return p[0] | ((uint16_t)p[1] << 8); }
static float getf(const uint8_t *p) { float f; memcpy(&f, p, 4); return f; }

static void report_error(uint8_t code, uint8_t sess, uint16_t seq) {
  if (err_pending) { if (err_dropped < 0xFFFF) err_dropped++; return; }
  err_pending = true; err_code = code; err_session = sess; err_seq = seq;
}

static void flush_error() {
  if (!err_pending) return;
  uint8_t p[3] = {err_code, (uint8_t)(err_dropped & 0xFF), (uint8_t)(err_dropped >> 8)};
  send_frame(T_ERROR, err_session, err_seq, p, 3);
  cnt.errors_sent++;
  err_pending = false; err_dropped = 0;
}

// ---- outputs ---------------------------------------------------------------------------
static void zero_outputs() {
  commanded[0] = commanded[1] = 0;
  integ[0] = integ[1] = 0;
  s_integ = 0;
  pending_valid = false;
  fan_on = false;
}

static void write_outputs() {
  uint8_t want[2];
  clamped = false;
  for (uint8_t s = 0; s < 2; s++) {
    uint8_t d = connected && !wdt_tripped && !tripped[s] ? commanded[s] : 0;
    if (d > cfg.max_duty[s]) { d = cfg.max_duty[s]; clamped = true; }
    want[s] = d;
  }
  if (want[0] != applied[0]) { analogWrite(PIN_LEFT, want[0]); applied[0] = want[0]; }
  if (want[1] != applied[1]) { analogWrite(PIN_RIGHT, want[1]); applied[1] = want[1]; }
  digitalWrite(PIN_FAN, connected && fan_on ? HIGH : LOW);
  digitalWrite(PIN_LED, connected ? HIGH : LOW);
}

// ---- on-board control ------------------------------------------------------------------
// The laws of hardware/onboard.py, float32 copies of the host's controllers (the same equations
// in the same order): MODE 1 the paper's PI per side (controllers/pi.py), 2 the signed PI,
// 3 safe-bias-pi (controllers/cascade.py: the wire-model observer of smajoint_mj/core/sma.py,
// the heat-law inverse, the safe bias and the window bound over the signed PI); under each, once
// its values were sent, the thermal guard (controllers/guard.py). Values: PARAM frames, SI units.
static const float ZERO_C_K = 273.15f, TINY = 1e-12f, DT = SAMPLE_PERIOD_MS * 0.001f;
static const float RAD_PER_DEG = 3.14159265f / 180.0f;
// The root of the implicit kinetics step (solve_branch): float32 cannot resolve the host's 1e-12;
// it stops once a Newton step moves xi by less than ROOT_TOL, which leaves an error of the order
// of its square (Newton converges quadratically); the iteration cap bounds the worst tick.
static const uint8_t ROOT_MAX_ITER = 12;
static const float ROOT_TOL = 1e-5f;
static const int8_t HEATING = 1, IDLE = 0, COOLING = -1;
static const float WINDOW_FLOOR_KPS = 20.0f;  // controllers/cascade.py WINDOW_FLOOR_KPS

static float prm[N_PARAMS];
static uint32_t prm_set = 0;
static bool guard_on = false;
static bool have_prev = false, have_prev_pre = false;
static uint8_t lag_allowed = 1;  // ms the main loop may fall behind (a control computation's length)

struct Wire {  // one wire's state in smajoint_mj/core/sma.py (STATE_FIELDS)
  float temp, xi, stress, strain, xi_m, one_minus_xi_a, red_a, red_m;
  int8_t mode;
};
static Wire wire[2];
static float guard_temp[2];

static float clampf(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }

// Reciprocals and products of the constants, computed once at MODE (control_reset): on the AVR
// (no FPU) a float multiplication costs ~155 cycles, a division ~500 (measured in simavr).
static struct { float c_a, c_m, heat_cap, full_power, a_window, m_window; } inv;
static struct {
  float h0s[2][2], h2s[2][2];  // h0 S and h2 S, [the guard's (x its margin) or the law's][fan off, on]
  float dt_cap;                // DT / (m c_p)
  float bias0, bias_per_deg;   // the bias at |ref| = 0 and its rise per degree (safe_bias_pi)
  float d_e;                   // E_M - E_A
  float inv_cpd;               // 1 / counts_per_deg
} cst;

// h(T) S in W/K (Eq. 9: h = h0 + h2 T^2, T in degrees C), fan on or off; the guard's or the law's
static float conductance(float temp, bool fan, bool guard) {
  float tc = temp - ZERO_C_K;
  return cst.h0s[guard][fan] + cst.h2s[guard][fan] * tc * tc;
}

static float power_at(float duty) {  // W in one wire (power.duty_fraction, Eq. 19)
  float d = clampf(duty, 0, 1);
  return prm[P_FULL_POWER] * (prm[P_PWM_POWER] > 0.5f ? d : d * d);
}

// 1 - exp(-dt h S / m c_p): the share of the way to equilibrium one period goes. The step is
// short against the wire's time constant (Table 2: ~5 s against 10 ms), where the series is
// exact to float32 and ~4x cheaper than expf; 1 - decay is also free of the cancellation.
static float one_minus_decay(float hs) {
  float x = hs * cst.dt_cap;
  if (x < 0.01f) return x * (1 - x * (0.5f - x * (1.0f / 6)));  // next term x^3 / 24: < 4e-8 of it
  if (x < 0.1f) return x * (1 - x * (0.5f - x * (1.0f / 6 - x * (1.0f / 24 - x * (1.0f / 120)))));
  return 1 - expf(-x);
}

// sma.heat_step (h frozen at the start), with hs = h(T) S and omd = one_minus_decay(hs)
static float heat_step(float temp, float duty, float hs, float omd) {
  float p = power_at(duty);
  if (hs <= TINY) return temp + p * cst.dt_cap;
  float t_inf = p > 0 ? prm[P_T_AMB] + p / hs : prm[P_T_AMB];  // (no division for a wire at rest)
  return temp + (t_inf - temp) * omd;
}

// HeatLaw.duty_to_reach: the duty that takes a wire from temp to target in one period
static float duty_to_reach(float temp, float target, float hs, float omd) {
  float t_inf = temp + (target - temp) / omd;
  float x = clampf(hs * (t_inf - prm[P_T_AMB]) * inv.full_power, 0, 1);
  return prm[P_PWM_POWER] > 0.5f ? x : sqrtf(x);
}

static float austenite_curve(float tr) {  // f_A, Eq. 8
  float x = (tr - prm[P_AS]) * inv.a_window;
  return x <= 0 ? 1 : (x >= 1 ? 0 : 0.5f * (1 + cosf(3.14159265f * x)));
}

static float martensite_curve(float tr) {  // g_M, Eq. 7
  float x = (tr - prm[P_MF]) * inv.m_window;
  return x <= 0 ? 0 : (x >= 1 ? 1 : 0.5f * (1 - cosf(3.14159265f * x)));
}

// One step's transformation branch, its residual folded into a few products: with s = x - xi,
// Eq. 4's stress is b0 + s (b1 + s b2) (E at the mean xi is linear in s), and pi times the
// curve's coordinate, pi (T - sigma / C - T_start) / (T_end - T_start), is k0 - sigma k1.
struct Branch { float xi, half_anchor, b0, b1, b2, k0, k1; bool heating; };

// e_xi: E(xi) (Eq. 2) at the step's start
static Branch make_branch(bool heating, float xi, float e_xi, float anchor, float temp, float stress, float d_eps) {
  float d_e = cst.d_e;
  float inv_c = heating ? inv.c_a : inv.c_m, inv_w = heating ? inv.a_window : inv.m_window;
  float start = heating ? prm[P_AS] : prm[P_MF], pi = 3.14159265f;
  return {xi, 0.5f * anchor, stress + e_xi * d_eps, 0.5f * d_e * d_eps - e_xi * prm[P_EPS_L],
          -0.5f * d_e * prm[P_EPS_L], pi * (temp - start) * inv_w, pi * inv_c * inv_w, heating};
}

static float branch_stress(const Branch &b, float x) {  // sma._stress_after (Eq. 4) at xi_new = x
  float s = x - b.xi;
  return b.b0 + s * (b.b1 + s * b.b2);
}

// sma._heating_residual / _cooling_residual: r = x - xi_M f_A(T_A) and x - (1 - (1 - xi_A) g_M(T_M)).
static struct { float s, sig, c; bool inside; } at;  // the last residual's point, for its slope

static float residual(const Branch &b, float x) {
  float s = x - b.xi;
  float sig = b.b0 + s * (b.b1 + s * b.b2);
  float v = b.k0 - (sig > 0 ? sig : 0) * b.k1;
  float c = 1;  // outside the window the curve is flat: no cosine
  if (v >= 3.14159265f) c = -1;
  else if (v > 0) c = cosf(v);
  at = {s, sig, c, v > 0 && v < 3.14159265f && sig > 0};
  if (b.heating) return x - b.half_anchor * (1 + c);
  return x - 1 + b.half_anchor * (1 - c);
}

// dr/dx at the last residual's point: 1 - (anchor / 2) sin(v) k1 dsigma/dx, >= 1 (more transformation
// releases stress, which moves the wire further into its window); sin from cos (v in [0, pi]);
// 1 where the curve is flat.
static float residual_slope(const Branch &b) {
  if (!at.inside) return 1;
  float sin_v = 1 - at.c * at.c > 0 ? sqrtf(1 - at.c * at.c) : 0;
  return 1 - b.half_anchor * sin_v * b.k1 * (b.b1 + 2 * at.s * b.b2);
}

// sma._solve_heating / _solve_cooling: the same unique root in the same bracket ([0, xi] heating,
// [xi, 1] cooling; r <= 0 at 0 and >= 0 at 1 by construction), found by Newton's method from xi,
// kept in the bracket by false position. The host's Illinois false position needs five to ten
// residuals over the whole bracket; Newton from the last xi needs two or three (each costs a
// cosine, ~1,900 cycles of soft float). It stops once a step moves xi by less than ROOT_TOL.
static float solve_branch(const Branch &b) {
  float x = b.xi;
  float f = residual(b, x);
  if (b.heating ? f <= 0 : f >= 0) return b.xi;  // no transformation in this step
  float slope = residual_slope(b);
  // the bracket; the residual at its far end is evaluated only if a Newton step leaves it
  float lo = b.heating ? 0 : b.xi, hi = b.heating ? b.xi : 1, f_lo = f, f_hi = f;
  bool far_known = false;
  for (uint8_t i = 0; i < ROOT_MAX_ITER; i++) {
    if (f > 0) { hi = x; f_hi = f; } else if (f < 0) { lo = x; f_lo = f; } else return x;
    float next = x - f / slope;
    if (!(next > lo && next < hi)) {  // outside: false position on the bracket
      if (!far_known) {
        if (b.heating) f_lo = residual(b, lo); else f_hi = residual(b, hi);
        far_known = true;
        if (b.heating ? f_lo >= 0 : f_hi <= 0) return b.heating ? lo : hi;  // past the window at its end
      }
      next = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
    }
    if (fabsf(next - x) < ROOT_TOL) return next;
    x = next;
    f = residual(b, x);
    slope = residual_slope(b);
  }
  return x;
}

// sma._step for one wire; hs, omd: its heat law at w.temp with the fan as it is
static void wire_step(Wire &w, float strain_new, float duty, float hs, float omd) {
  float temp_new = heat_step(w.temp, duty, hs, omd);
  float d_eps = strain_new - w.strain;
  float e_xi = prm[P_E_A] + w.xi * cst.d_e;
  float stress_new = w.stress + e_xi * d_eps;  // the trial: no transformation (Eq. 4)
  float sigma = stress_new > 0 ? stress_new : 0;
  float xi_new = w.xi;
  if (temp_new - sigma * inv.c_a > w.red_a) {  // heating: xi may only fall
    if (w.mode != HEATING) {
      float f = austenite_curve(w.red_a);
      w.xi_m = w.xi / (f > TINY ? f : TINY);
      w.mode = HEATING;
    }
    Branch b = make_branch(true, w.xi, e_xi, w.xi_m, temp_new, w.stress, d_eps);
    xi_new = solve_branch(b);
    stress_new = branch_stress(b, xi_new);
  } else if (temp_new - sigma * inv.c_m < w.red_m) {  // cooling: xi may only rise
    if (w.mode != COOLING) {
      float g = martensite_curve(w.red_m);
      w.one_minus_xi_a = (1 - w.xi) / (g > TINY ? g : TINY);
      w.mode = COOLING;
    }
    Branch b = make_branch(false, w.xi, e_xi, w.one_minus_xi_a, temp_new, w.stress, d_eps);
    xi_new = solve_branch(b);
    stress_new = branch_stress(b, xi_new);
  }
  w.stress = stress_new;
  sigma = w.stress > 0 ? w.stress : 0;
  w.red_a = temp_new - sigma * inv.c_a;
  w.red_m = temp_new - sigma * inv.c_m;
  w.temp = temp_new; w.xi = xi_new; w.strain = strain_new;
}

static void control_reset() {  // integrators zero, observers at ambient (WireState.initial)
  inv.c_a = 1 / prm[P_C_A]; inv.c_m = 1 / prm[P_C_M]; inv.heat_cap = 1 / prm[P_HEAT_CAP];
  inv.full_power = 1 / prm[P_FULL_POWER];
  inv.a_window = 1 / (prm[P_AF] - prm[P_AS]); inv.m_window = 1 / (prm[P_MS] - prm[P_MF]);
  for (uint8_t g = 0; g < 2; g++) {
    float scale = (g ? prm[P_GUARD_CONV_MARGIN] : 1) * prm[P_SURFACE];
    cst.h0s[g][0] = scale * prm[P_H0_NATURAL]; cst.h2s[g][0] = scale * prm[P_H2_NATURAL];
    cst.h0s[g][1] = scale * prm[P_H0_FORCED]; cst.h2s[g][1] = scale * prm[P_H2_FORCED];
  }
  cst.dt_cap = DT * inv.heat_cap;
  cst.bias0 = prm[P_AS] - prm[P_MARGIN_K] + prm[P_PRESTRESS] * inv.c_a;  // static_model at 0, Eq. 5
  cst.bias_per_deg = prm[P_E_M] * prm[P_STRAIN_PER_RAD] * RAD_PER_DEG * inv.c_a;
  cst.d_e = prm[P_E_M] - prm[P_E_A];
  cst.inv_cpd = 1 / counts_per_deg;
  integ[0] = integ[1] = 0;
  s_integ = 0;
  have_prev = have_prev_pre = false;
  for (uint8_t s = 0; s < 2; s++) {
    float amb = prm[P_T_AMB], pre = prm[P_PRESTRESS];
    wire[s] = {amb, 1, pre, prm[P_STRAIN0], 1, 0, amb - pre * inv.c_a, amb - pre * inv.c_m, IDLE};
    guard_temp[s] = amb;
  }
}

static uint8_t pi_side(uint8_t s, float e, float dt) {  // the paper's PI (Eq. 16-19)
  float u = kp * e + integ[s];
  float us = u < 0 ? 0 : (u > 1 ? 1 : u);
  integ[s] += dt * (ki * e + kc * (us - u));  // back-calculation anti-windup
  return (uint8_t)(us * 255.0f + 0.5f);
}

static float signed_pi(float e, float ref) {  // DifferentialPI: the signed output, -1..1
  float rate = have_prev ? (ref - prev_ref) * (1 / DT) : 0;
  prev_ref = ref; have_prev = true;
  float u = kp * e + s_integ + prm[P_KFF] * rate;
  float us = clampf(u, -1, 1);
  s_integ += DT * (ki * e + kc * (us - u));
  return us;
}

// SafeBiasPI._duties; hs, omd: each wire's heat law (fan on, as the host's) at its estimate
static void safe_bias_pi(float e, float ref, const float hs[2], const float omd[2], float out[2]) {
  // A_s shifted by the stress the static model expects at the reference (ThermalCascade.static_model:
  // prestress + E_M a, a = strain_per_rad |theta|), minus the margin: linear in |ref|
  float bias = cst.bias0 + cst.bias_per_deg * fabsf(ref);
  float us = signed_pi(e, ref);
  float pi[2] = {us > 0 ? us : 0, us < 0 ? -us : 0};
  float full = bias < prm[P_T_MAX_K] ? bias : prm[P_T_MAX_K];
  // safe_bias: the design's hold power at `full` still holds a plant with conv_margin x the
  // convection below it (the fixed point of its heat balance, 6 iterations as on the host)
  float amb = prm[P_T_AMB];
  float p_safe = prm[P_CONV_MARGIN] * conductance(full, true, false) * (full - amb);
  // The fixed point t = amb + p_safe / (h(t) S) converges linearly by ~20x per iteration (h2 T^2
  // is ~10 % of h): two iterations, Aitken's extrapolation and one more iteration reach what the
  // host's six do (to ~1e-5 K) for half the divisions.
  float t1 = amb + p_safe / conductance(full, true, false), t2 = amb + p_safe / conductance(t1, true, false);
  float den = t2 - 2 * t1 + full;
  float t = fabsf(den) > 1e-6f ? t2 - (t2 - t1) * (t2 - t1) / den : t2;
  t = amb + p_safe / conductance(t, true, false);
  float target[2];
  target[0] = target[1] = t < full ? t : full;
  float step = have_prev_pre ? ref - prev_ref_pre : 0;
  prev_ref_pre = ref; have_prev_pre = true;
  float band = prm[P_PREHEAT_DEG];
  if (band > 0) {  // the wire the reference heads for gets the full bias near the crossing
    if (step > 0 && ref > -band) target[0] = full;
    if (step < 0 && ref < band) target[1] = full;
  }
  float rate = prm[P_WINDOW_GAIN] * fabsf(e);
  if (rate < WINDOW_FLOOR_KPS) rate = WINDOW_FLOOR_KPS;
  if (rate > prm[P_WINDOW_RATE_KPS]) rate = prm[P_WINDOW_RATE_KPS];
  for (uint8_t s = 0; s < 2; s++) {
    float temp = wire[s].temp;
    float hold = duty_to_reach(temp, target[s], hs[s], omd[s]);
    float d = pi[s];
    // within 2 K of its stress-shifted A_s a wire heats at most `rate` (only a PI duty above
    // the hold can be capped: max(min(pi, cap), hold) is the hold otherwise)
    if (prm[P_WINDOW_RATE_KPS] > 0 && d > hold) {
      float sig = wire[s].stress > 0 ? wire[s].stress : 0;
      float edge = prm[P_AS] + sig * inv.c_a - 2;
      float cap = duty_to_reach(temp, (temp > edge ? temp : edge) + rate * DT, hs[s], omd[s]);
      if (d > cap) d = cap;
    }
    out[s] = d > hold ? d : hold;
  }
}

// ThermalGuard: the largest level that keeps the pessimistic estimate at or below the limit by
// the next tick (0 for a wire already above it); its estimate advances on what is sent.
static uint8_t guard_cap(uint8_t s, uint8_t asked) {
  float t = guard_temp[s], lim = prm[P_GUARD_LIMIT_K];
  float hs = conductance(t, fan_on, true), omd = one_minus_decay(hs);
  uint8_t sent = 0;
  if (asked > 0 && t < lim) {  // (a wire asked for 0 gets 0 whatever its cap)
    uint8_t cap = (uint8_t)floorf(duty_to_reach(t, lim, hs, omd) * PWM_LEVELS + 1e-4f);
    sent = asked < cap ? asked : cap;
  }
  guard_temp[s] = heat_step(t, sent / (float)PWM_LEVELS, hs, omd);
  return sent;
}

static void control_step(uint16_t counts) {
  uint32_t t0 = micros();
  float theta_deg = direction * (((float)counts + 0.5f) - offset_counts) * cst.inv_cpd;
  float ref = ref_deg;
  float e = ref - theta_deg;
  uint8_t d[2] = {0, 0};
  float hs_on[2], omd_on[2];  // each wire's heat law at its estimate, fan on: the law's and the observer's
  if (law == 3) {
    for (uint8_t s = 0; s < 2; s++) {
      hs_on[s] = conductance(wire[s].temp, true, false);
      omd_on[s] = one_minus_decay(hs_on[s]);
    }
  }
  if (!wdt_tripped) {  // a tripped watchdog holds 0; the observers still follow the wires
    if (law == 1) {
      d[0] = pi_side(0, e, DT);
      d[1] = pi_side(1, -e, DT);
    } else {
      float u[2];
      if (law == 2) {
        float us = signed_pi(e, ref);
        u[0] = us > 0 ? us : 0; u[1] = us < 0 ? -us : 0;
      } else {
        safe_bias_pi(e, ref, hs_on, omd_on, u);
      }
      for (uint8_t s = 0; s < 2; s++) d[s] = (uint8_t)(clampf(u[s], 0, 1) * PWM_LEVELS + 0.5f);
    }
  }
  if (law == 3) {  // the observer advances on the duties the law sent and the measured angle
    float dstrain = prm[P_STRAIN_PER_RAD] * theta_deg * RAD_PER_DEG;
    for (uint8_t s = 0; s < 2; s++) {
      float hs = hs_on[s], omd = omd_on[s];
      if (!fan_on) { hs = conductance(wire[s].temp, false, false); omd = one_minus_decay(hs); }
      wire_step(wire[s], prm[P_STRAIN0] + (s == 0 ? -dstrain : dstrain), d[s] / (float)PWM_LEVELS, hs, omd);
    }
  }
  if (guard_on) {
    d[0] = guard_cap(0, d[0]);
    d[1] = guard_cap(1, d[1]);
  }
  pending[0] = d[0]; pending[1] = d[1];  // they act at ACTUATION_DELAY_MS (safety_tick)
  pending_valid = true;
  uint32_t us = micros() - t0;
  if (us > cnt.ctrl_us_max) cnt.ctrl_us_max = us > 0xFFFF ? 0xFFFF : (uint16_t)us;
  ctrl_us_sum += us; ctrl_count++;
  cnt.ctrl_us_mean = ctrl_us_sum / ctrl_count;
  if (us > CTRL_BUDGET_US) { overrun = true; cnt.tick_overruns++; }
  // the ticks that came in meanwhile are caught up by loop(): within the budget, not an overrun
  lag_allowed = 1 + (us > CTRL_BUDGET_US ? 0 : (us + 999) / 1000);
}

// ---- the 1 ms tick -----------------------------------------------------------------------
static void safety_tick() {
  if (!wdt_tripped && t_ms - last_cmd_ms > cfg.watchdog_ms) {
    wdt_tripped = true;
    cnt.wdt_trips++;
    commanded[0] = commanded[1] = 0;
    integ[0] = integ[1] = 0;
    s_integ = 0;
    pending_valid = false;
  }
  if (pending_valid && t_ms % SAMPLE_PERIOD_MS == ACTUATION_DELAY_MS) {
    pending_valid = false;
    if (law) { commanded[0] = pending[0]; commanded[1] = pending[1]; }
  }
  for (uint8_t s = 0; s < 2; s++) {
    if (tripped[s]) {
      // Re-arm only after the cool-down and once the host asks for less than full power.
      if ((int32_t)(t_ms - trip_until[s]) >= 0 && commanded[s] < cfg.fp_threshold) tripped[s] = false;
      continue;
    }
    if (applied[s] >= cfg.fp_threshold) {
      if (++fp_budget[s] > cfg.max_full_ms) {
        tripped[s] = true;
        trip_until[s] = t_ms + cfg.cooldown_ms;
        fp_budget[s] = 0;
        cnt.fp_trips++;
      }
    } else if (fp_budget[s] > 0) {
      fp_budget[s]--;  // the wire cools while below full power
    }
  }
}

// The SAMPLE goes out first, with the duties applied at its instant: an on-board law's
// computation (milliseconds of soft float) then never delays what the host sees.
static void sample_tick() {
  uint16_t counts = analogRead(PIN_ENCODER);
  write_outputs();
  uint8_t flags = F_CONNECTED;
  if (wdt_tripped) flags |= F_WATCHDOG;
  if (tripped[0]) flags |= F_TRIP_LEFT;
  if (tripped[1]) flags |= F_TRIP_RIGHT;
  if (law) flags |= F_ONBOARD;
  if (fan_on) flags |= F_FAN;
  if (overrun) flags |= F_OVERRUN;
  if (clamped) flags |= F_CLAMPED;
  overrun = false;
  uint8_t p[13];
  put32(p, t_ms);
  put16(p + 4, counts);
  p[6] = applied[0]; p[7] = applied[1]; p[8] = flags;
  put16(p + 9, ack_seq);
  put16(p + 11, (uint16_t)(int16_t)lroundf(clampf(ref_deg * 100, -32768, 32767)));  // echoed in 0.01 deg
  send_frame(T_SAMPLE, session, sample_seq++, p, 13);
  if (law) control_step(counts);
}

static void tick() {
  if (!connected) { write_outputs(); return; }
  t_ms++;
  safety_tick();
  if (t_ms % SAMPLE_PERIOD_MS == 0) {
    sample_tick();
    flush_error();
  } else {
    write_outputs();
  }
}

// ---- commands --------------------------------------------------------------------------
static void send_config_ack(uint16_t seq) {
  uint8_t p[9];
  put16(p, cfg.watchdog_ms); p[2] = cfg.max_duty[0]; p[3] = cfg.max_duty[1];
  p[4] = cfg.fp_threshold; put16(p + 5, cfg.max_full_ms); put16(p + 7, cfg.cooldown_ms);
  send_frame(T_CONFIG_ACK, session, seq, p, 9);
}

static void start_session(uint8_t sess, uint16_t seq) {
  connected = true; session = sess; law = 0; guard_on = false;
  prm_set = 0;  // a new session sends its on-board values again
  cfg = DEFAULT_CONFIG;
  memset(&cnt, 0, sizeof cnt);
  ctrl_us_sum = ctrl_count = 0;
  zero_outputs();
  wdt_tripped = false; tripped[0] = tripped[1] = false; fp_budget[0] = fp_budget[1] = 0;
  sample_seq = 0; t_ms = 0; last_cmd_ms = 0; ack_seq = seq; ref_deg = 0;
  err_pending = false; err_dropped = 0;
  uint8_t p[9];
  p[0] = PROTO_VERSION; p[1] = FW_VERSION; put16(p + 2, SAMPLE_PERIOD_MS);
  put16(p + 4, cfg.watchdog_ms); p[6] = SERIAL_RX_BUFFER_SIZE; p[7] = PWM_LEVELS; p[8] = ADC_BITS;
  send_frame(T_HELLO_ACK, session, seq, p, 9);
  write_outputs();
}

static void handle_frame(uint8_t *buf, uint8_t n) {
  int len = cobs_decode(buf, n);
  if (len > MAX_FRAME) { cnt.oversize++; report_error(E_OVERSIZE, session, NO_SEQ); return; }  // defence: n <= MAX_ENCODED
  if (len < 0) { cnt.cobs_errors++; report_error(E_BAD_COBS, session, NO_SEQ); return; }
  if (len < HEADER + 2) { cnt.too_short++; report_error(E_TOO_SHORT, session, NO_SEQ); return; }
  uint16_t c = crc16(buf, len - 2);
  if (c != get16(buf + len - 2)) { cnt.crc_errors++; report_error(E_BAD_CRC, session, NO_SEQ); return; }
  uint8_t type = buf[0], sess = buf[1];
  uint16_t seq = get16(buf + 2);
  const uint8_t *p = buf + HEADER;
  uint8_t plen = len - HEADER - 2;
  cnt.rx_frames++;
  // 0 and 0xFFFF are reserved (0xFFFF means "no sequence" in error replies): a frame
  // carrying one is not from a host that follows the protocol.
  if (seq == 0 || seq == NO_SEQ) { report_error(E_BAD_SEQ, sess, seq); return; }

  if (type == T_HELLO) {
    if (plen != 1) { report_error(E_BAD_LENGTH, sess, seq); return; }
    if (p[0] != PROTO_VERSION || sess == 0) { report_error(E_BAD_VERSION, sess, seq); return; }
    start_session(sess, seq);
    return;
  }
  if (!connected) { report_error(E_NOT_CONNECTED, sess, seq); return; }
  if (sess != session) { cnt.bad_session++; report_error(E_BAD_SESSION, sess, seq); return; }

  static const uint8_t expect[] = {0, 1, 3, 9, 21, 5, 1, 0, 0, 5};  // payload length by type
  if (type < T_SET || type > T_PARAM) { report_error(E_UNKNOWN_TYPE, sess, seq); return; }
  if (plen != expect[type]) { report_error(E_BAD_LENGTH, sess, seq); return; }

  // A valid frame of this session: it feeds the command watchdog.
  last_cmd_ms = t_ms;
  wdt_tripped = false;
  ack_seq = seq;
  switch (type) {
    case T_SET:
      if (law) { report_error(E_WRONG_MODE, sess, seq); return; }
      commanded[0] = p[0]; commanded[1] = p[1]; fan_on = p[2] & 1;
      break;
    case T_SETPOINT:
      if (!law) { report_error(E_WRONG_MODE, sess, seq); return; }
      if (!isfinite(getf(p))) { report_error(E_BAD_VALUE, sess, seq); return; }
      ref_deg = getf(p); fan_on = p[4] & 1;
      break;
    case T_CONFIG: {
      uint16_t w = get16(p), full = get16(p + 5), cool = get16(p + 7);
      cfg.watchdog_ms = w < WATCHDOG_MIN_MS ? WATCHDOG_MIN_MS : (w > WATCHDOG_MAX_MS ? WATCHDOG_MAX_MS : w);
      cfg.max_duty[0] = p[2]; cfg.max_duty[1] = p[3];
      cfg.fp_threshold = p[4] < FP_THRESHOLD_MIN ? FP_THRESHOLD_MIN : p[4];
      cfg.max_full_ms = full > FULL_MAX_MS ? FULL_MAX_MS : full;
      cfg.cooldown_ms = cool < COOLDOWN_MIN_MS ? COOLDOWN_MIN_MS : cool;
      send_config_ack(seq);
      break;
    }
    case T_PI_CONFIG: {
      float cpd = getf(p + 16);
      int8_t dir = (int8_t)p[20];
      // NaN or infinite gains would drive the PI's output (and the wires) to nonsense.
      bool finite = true;
      for (uint8_t i = 0; i < 5; i++) finite = finite && isfinite(getf(p + 4 * i));
      // the gains within the registry's bounds (onboard_params.h); a NaN fails every comparison
      bool in_range = getf(p) >= 0 && getf(p) <= KP_MAX && getf(p + 4) >= 0 && getf(p + 4) <= KI_MAX &&
                      getf(p + 8) >= 0 && getf(p + 8) <= KC_MAX;
      if (!finite || !in_range || !(cpd > 0) || (dir != 1 && dir != -1)) {
        report_error(E_BAD_VALUE, sess, seq); return;
      }
      kp = getf(p); ki = getf(p + 4); kc = getf(p + 8); offset_counts = getf(p + 12);
      counts_per_deg = cpd; direction = dir;
      cst.inv_cpd = 1 / cpd;
      integ[0] = integ[1] = 0;
      s_integ = 0;
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      break;
    }
    case T_PARAM: {
      // one value of an on-board law, checked against its bounds; only while the PC controls
      if (law) { report_error(E_WRONG_MODE, sess, seq); return; }
      uint8_t i = p[0];
      float v = getf(p + 1);
      if (i >= N_PARAMS || !isfinite(v) || v < pgm_read_float(&PARAM_BOUNDS[i][0]) ||
          v > pgm_read_float(&PARAM_BOUNDS[i][1])) {
        report_error(E_BAD_VALUE, sess, seq); return;
      }
      prm[i] = v;
      prm_set |= 1UL << i;
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      break;
    }
    case T_MODE: {
      // a law runs only once every value it needs was sent in this session
      if (p[0] > 3 || (prm_set & REQUIRED_MASK[p[0]]) != REQUIRED_MASK[p[0]]) {
        report_error(E_BAD_VALUE, sess, seq); return;
      }
      law = p[0];
      guard_on = law != 0 && (prm_set & GUARD_MASK) == GUARD_MASK;
      zero_outputs();  // a mode change never carries a duty over
      control_reset();
      ref_deg = 0;
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      break;
    }
    case T_STATUS_REQ: {
      uint8_t q[24];
      const uint16_t *v = (const uint16_t *)&cnt;
      for (uint8_t i = 0; i < 12; i++) put16(q + 2 * i, v[i]);
      send_frame(T_STATUS, session, seq, q, 24);
      break;
    }
    case T_BYE: {
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      zero_outputs();
      connected = false; law = 0; guard_on = false; session = 0;
      break;
    }
  }
  write_outputs();
}

static uint8_t rx_buf[MAX_ENCODED];
static uint8_t rx_len = 0;
static bool rx_overflow = false;

static void poll_serial() {
  int b;
  while ((b = Serial.read()) >= 0) {
    if (b == 0) {  // frame delimiter
      if (rx_overflow) { cnt.oversize++; report_error(E_OVERSIZE, session, NO_SEQ); }
      else if (rx_len > 0) handle_frame(rx_buf, rx_len);
      rx_len = 0; rx_overflow = false;
    } else if (rx_len < MAX_ENCODED) {
      rx_buf[rx_len++] = (uint8_t)b;
    } else {
      rx_overflow = true;
    }
  }
  // Outside a session errors are not tied to a sample tick: report them now.
  if (!connected) flush_error();
}

// ---- Arduino entry points ----------------------------------------------------------------
void setup() {
  // Outputs driven low first: the gates have pull-downs, this keeps them off from here on.
  pinMode(PIN_LEFT, OUTPUT); digitalWrite(PIN_LEFT, LOW);
  pinMode(PIN_RIGHT, OUTPUT); digitalWrite(PIN_RIGHT, LOW);
  pinMode(PIN_FAN, OUTPUT); digitalWrite(PIN_FAN, LOW);
  pinMode(PIN_LED, OUTPUT); digitalWrite(PIN_LED, LOW);
  cfg = DEFAULT_CONFIG;
  Serial.begin(115200);
  // Timer2 in CTC mode at exactly 1 kHz (16 MHz / 64 / 250): the sample clock.
  // (millis() steps 1.024 ms with 2 ms catch-ups; PWM pins 3 and 11 are unused.)
  cli();
  TCCR2A = _BV(WGM21);
  TCCR2B = _BV(CS22);  // prescaler 64
  OCR2A = 249;
  TIMSK2 = _BV(OCIE2A);
  sei();
  wdt_enable(WDTO_120MS);
}

void loop() {
  wdt_reset();
  poll_serial();
  uint32_t now;
  cli(); now = isr_ticks; sei();
  if (now - done_ticks > lag_allowed) { overrun = true; cnt.tick_overruns++; }
  lag_allowed = 1;
  while (done_ticks != now) { done_ticks++; tick(); }
}
