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

// ---- pins and timing -----------------------------------------------------------------
static const uint8_t PIN_LEFT = 9;     // OC1A: left SMA MOSFET gate
static const uint8_t PIN_RIGHT = 10;   // OC1B: right SMA MOSFET gate
static const uint8_t PIN_FAN = 7;      // fan driver (logic level)
static const uint8_t PIN_LED = 13;     // on while a host session is open
static const uint8_t PIN_ENCODER = A0; // BRT38 0-5 V analog output
static const uint16_t SAMPLE_PERIOD_MS = 10;

// ---- protocol constants (mirror hardware/protocol.py) -----------------------------------
static const uint8_t PROTO_VERSION = 2;
static const uint8_t FW_VERSION = 2;
enum : uint8_t {
  T_HELLO = 0x01, T_SET = 0x02, T_CONFIG = 0x03, T_PI_CONFIG = 0x04,
  T_SETPOINT = 0x05, T_MODE = 0x06, T_STATUS_REQ = 0x07, T_BYE = 0x08,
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
};

static Config cfg;
static Counters cnt;
static bool connected = false;
static bool onboard = false;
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
static int16_t ref_cdeg = 0;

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

// ---- on-board PI -----------------------------------------------------------------------
static uint8_t pi_side(uint8_t s, float e, float dt) {
  float u = kp * e + integ[s];
  float us = u < 0 ? 0 : (u > 1 ? 1 : u);
  integ[s] += dt * (ki * e + kc * (us - u));  // back-calculation anti-windup
  return (uint8_t)(us * 255.0f + 0.5f);
}

static void pi_step(uint16_t counts) {
  float theta_deg = direction * (((float)counts + 0.5f) - offset_counts) / counts_per_deg;
  float e = ref_cdeg * 0.01f - theta_deg;
  const float dt = SAMPLE_PERIOD_MS * 0.001f;
  commanded[0] = pi_side(0, e, dt);
  commanded[1] = pi_side(1, -e, dt);
}

// ---- the 1 ms tick -----------------------------------------------------------------------
static void safety_tick() {
  if (!wdt_tripped && t_ms - last_cmd_ms > cfg.watchdog_ms) {
    wdt_tripped = true;
    cnt.wdt_trips++;
    commanded[0] = commanded[1] = 0;
    integ[0] = integ[1] = 0;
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

static void sample_tick() {
  uint16_t counts = analogRead(PIN_ENCODER);
  if (onboard && !wdt_tripped) pi_step(counts);
  write_outputs();
  uint8_t flags = F_CONNECTED;
  if (wdt_tripped) flags |= F_WATCHDOG;
  if (tripped[0]) flags |= F_TRIP_LEFT;
  if (tripped[1]) flags |= F_TRIP_RIGHT;
  if (onboard) flags |= F_ONBOARD;
  if (fan_on) flags |= F_FAN;
  if (overrun) flags |= F_OVERRUN;
  if (clamped) flags |= F_CLAMPED;
  overrun = false;
  uint8_t p[13];
  put32(p, t_ms);
  put16(p + 4, counts);
  p[6] = applied[0]; p[7] = applied[1]; p[8] = flags;
  put16(p + 9, ack_seq);
  put16(p + 11, (uint16_t)ref_cdeg);
  send_frame(T_SAMPLE, session, sample_seq++, p, 13);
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
  connected = true; session = sess; onboard = false;
  cfg = DEFAULT_CONFIG;
  memset(&cnt, 0, sizeof cnt);
  zero_outputs();
  wdt_tripped = false; tripped[0] = tripped[1] = false; fp_budget[0] = fp_budget[1] = 0;
  sample_seq = 0; t_ms = 0; last_cmd_ms = 0; ack_seq = seq; ref_cdeg = 0;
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

  static const uint8_t expect[] = {0, 1, 3, 9, 21, 3, 1, 0, 0};  // payload length by type
  if (type < T_SET || type > T_BYE) { report_error(E_UNKNOWN_TYPE, sess, seq); return; }
  if (plen != expect[type]) { report_error(E_BAD_LENGTH, sess, seq); return; }

  // A valid frame of this session: it feeds the command watchdog.
  last_cmd_ms = t_ms;
  wdt_tripped = false;
  ack_seq = seq;
  switch (type) {
    case T_SET:
      if (onboard) { report_error(E_WRONG_MODE, sess, seq); return; }
      commanded[0] = p[0]; commanded[1] = p[1]; fan_on = p[2] & 1;
      break;
    case T_SETPOINT:
      if (!onboard) { report_error(E_WRONG_MODE, sess, seq); return; }
      ref_cdeg = (int16_t)get16(p); fan_on = p[2] & 1;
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
      if (!finite || !(cpd > 0) || (dir != 1 && dir != -1)) { report_error(E_BAD_VALUE, sess, seq); return; }
      kp = getf(p); ki = getf(p + 4); kc = getf(p + 8); offset_counts = getf(p + 12);
      counts_per_deg = cpd; direction = dir;
      integ[0] = integ[1] = 0;
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      break;
    }
    case T_MODE: {
      if (p[0] > 1) { report_error(E_BAD_VALUE, sess, seq); return; }
      onboard = p[0] == 1;
      zero_outputs();  // a mode change never carries a duty over
      ref_cdeg = 0;
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      break;
    }
    case T_STATUS_REQ: {
      uint8_t q[20];
      const uint16_t *v = (const uint16_t *)&cnt;
      for (uint8_t i = 0; i < 10; i++) put16(q + 2 * i, v[i]);
      send_frame(T_STATUS, session, seq, q, 20);
      break;
    }
    case T_BYE: {
      uint8_t a = type;
      send_frame(T_ACK, session, seq, &a, 1);
      zero_outputs();
      connected = false; onboard = false; session = 0;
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
  if (now - done_ticks > 1) { overrun = true; cnt.tick_overruns++; }
  while (done_ticks != now) { done_ticks++; tick(); }
}
