// host_test.cpp - the LINX listener (gflow_linx/linx_core.cpp) compiled for the host and
// driven through a fake board and a fake clock: the shared frame vectors, every command,
// and hostile input (garbage, truncated, oversize and corrupted frames, random streams).
//
// Usage: host_test VECTORS_FILE      (make -C firmware host-test)
// Exit status 0 when every check passes; each failure is printed with its line.

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <deque>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "linx_core.h"

namespace {

typedef std::vector<uint8_t> Bytes;

int g_checks = 0;
int g_failures = 0;
std::string g_context;

#define CHECK(cond) check((cond), #cond, __FILE__, __LINE__)
#define CHECK_BYTES(actual, expected) checkBytes((actual), (expected), __FILE__, __LINE__)

void check(bool ok, const char* what, const char* file, int line) {
  ++g_checks;
  if (!ok) {
    ++g_failures;
    fprintf(stderr, "%s:%d: FAILED [%s] %s\n", file, line, g_context.c_str(), what);
  }
}

std::string hex(const Bytes& bytes) {
  std::string out;
  char buf[4];
  for (size_t i = 0; i < bytes.size(); ++i) {
    snprintf(buf, sizeof buf, i ? " %02X" : "%02X", bytes[i]);
    out += buf;
  }
  return out;
}

void checkBytes(const Bytes& actual, const Bytes& expected, const char* file, int line) {
  ++g_checks;
  if (actual != expected) {
    ++g_failures;
    fprintf(stderr, "%s:%d: FAILED [%s]\n  expected: %s\n  actual:   %s\n", file, line,
            g_context.c_str(), hex(expected).c_str(), hex(actual).c_str());
  }
}

Bytes parseHex(const std::string& text) {
  Bytes out;
  std::istringstream in(text);
  std::string token;
  while (in >> token) out.push_back((uint8_t)strtoul(token.c_str(), NULL, 16));
  return out;
}

// ---- Fake board ------------------------------------------------------------------------

const int kPins = LINX_NUM_DIO;

class FakeBoard : public linx::Board {
 public:
  enum Mode { UNSET, INPUT, OUTPUT };

  FakeBoard() : nowMs(0), baud(0) {
    for (int i = 0; i < kPins; ++i) {
      mode[i] = UNSET;
      level[i] = -1;
      inputLevel[i] = 0;
      duty[i] = -1;
    }
    for (int i = 0; i < LINX_NUM_AI; ++i) adc[i] = 0;
  }
  virtual ~FakeBoard() {}

  // Serial link.
  int available() override { return (int)rx.size(); }
  int read() override {
    if (rx.empty()) return -1;
    uint8_t b = rx.front();
    rx.pop_front();
    return b;
  }
  // Consecutive bytes make one "write" event, so event lists show what ran between them.
  void write(uint8_t byte) override {
    tx.push_back(byte);
    if (events.empty() || events.back() != "write") events.push_back("write");
  }
  void setBaud(uint32_t b) override {
    baud = b;
    rx.clear();
    events.push_back("baud " + std::to_string(b));
  }

  // Time.
  uint32_t millis() override { return nowMs; }
  void delayMs(uint16_t ms) override {
    nowMs += ms;
    events.push_back("delay " + std::to_string(ms));
  }

  // Pins.
  void pinModeOutput(uint8_t pin) override { mode[checkPin(pin)] = OUTPUT; }
  void pinModeInput(uint8_t pin) override { mode[checkPin(pin)] = INPUT; }
  void digitalWrite(uint8_t pin, uint8_t value) override {
    level[checkPin(pin)] = value;
    events.push_back("dw " + std::to_string(pin));
  }
  uint8_t digitalRead(uint8_t pin) override { return inputLevel[checkPin(pin)]; }
  uint16_t analogRead(uint8_t channel) override {
    if (channel >= LINX_NUM_AI) {
      fprintf(stderr, "analogRead(%d): channel reached the board unchecked\n", channel);
      abort();
    }
    events.push_back("ar " + std::to_string(channel));
    return adc[channel];
  }
  void analogWrite(uint8_t pin, uint8_t value) override {
    mode[checkPin(pin)] = OUTPUT;  // as Arduino's analogWrite does
    duty[pin] = value;
    events.push_back("aw " + std::to_string(pin));
  }

  void feed(const Bytes& bytes) { rx.insert(rx.end(), bytes.begin(), bytes.end()); }
  Bytes takeOutput() {
    Bytes out = tx;
    tx.clear();
    return out;
  }

  std::deque<uint8_t> rx;
  Bytes tx;
  std::vector<std::string> events;
  uint32_t nowMs;
  uint32_t baud;
  Mode mode[kPins];
  int level[kPins];
  uint8_t inputLevel[kPins];
  int duty[kPins];
  uint16_t adc[LINX_NUM_AI];

 private:
  static int checkPin(uint8_t pin) {
    if (pin >= kPins) {
      fprintf(stderr, "pin %d reached the board unchecked\n", pin);
      abort();
    }
    return pin;
  }
};

// ---- Frames ----------------------------------------------------------------------------

Bytes command(uint16_t packet, uint16_t cmd, const Bytes& args = Bytes()) {
  Bytes f;
  f.push_back(0xFF);
  f.push_back((uint8_t)(7 + args.size()));
  f.push_back((uint8_t)(packet >> 8));
  f.push_back((uint8_t)packet);
  f.push_back((uint8_t)(cmd >> 8));
  f.push_back((uint8_t)cmd);
  f.insert(f.end(), args.begin(), args.end());
  uint8_t sum = 0;
  for (size_t i = 0; i < f.size(); ++i) sum = (uint8_t)(sum + f[i]);
  f.push_back(sum);
  return f;
}

Bytes response(uint16_t packet, uint8_t status, const Bytes& data = Bytes()) {
  Bytes f;
  f.push_back(0xFF);
  f.push_back((uint8_t)(6 + data.size()));
  f.push_back((uint8_t)(packet >> 8));
  f.push_back((uint8_t)packet);
  f.push_back(status);
  f.insert(f.end(), data.begin(), data.end());
  uint8_t sum = 0;
  for (size_t i = 0; i < f.size(); ++i) sum = (uint8_t)(sum + f[i]);
  f.push_back(sum);
  return f;
}

// A reference packer written independently of linx::BitPacker: bit b of value i is stream
// bit 10 i + b, stream bit g is bit g % 8 of byte g / 8.
Bytes referencePack10(const std::vector<uint16_t>& values) {
  Bytes out((values.size() * 10 + 7) / 8, 0);
  for (size_t i = 0; i < values.size(); ++i)
    for (int b = 0; b < 10; ++b)
      if (values[i] & (1u << b)) out[(i * 10 + b) / 8] |= (uint8_t)(1u << ((i * 10 + b) % 8));
  return out;
}

struct Rig {
  FakeBoard board;
  linx::Listener listener;
  Rig() : listener(board) {
    listener.begin();
    board.events.clear();
  }
  // Deliver bytes, poll once, return what the listener answered (events: what it did).
  Bytes exchange(const Bytes& in) {
    board.events.clear();
    board.feed(in);
    listener.poll();
    return board.takeOutput();
  }
};

// ---- Shared vectors ----------------------------------------------------------------------

struct Vector {
  std::string name;
  Bytes command;
  Bytes response;
  int line;
};

std::string trim(const std::string& s) {
  size_t a = s.find_first_not_of(" \t\r\n");
  size_t b = s.find_last_not_of(" \t\r\n");
  return a == std::string::npos ? std::string() : s.substr(a, b - a + 1);
}

std::vector<Vector> loadVectors(const char* path) {
  std::vector<Vector> vectors;
  std::ifstream in(path);
  if (!in) {
    fprintf(stderr, "cannot open vectors file %s\n", path);
    exit(2);
  }
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    size_t a = t.find('|');
    size_t b = t.find('|', a + 1);
    if (a == std::string::npos || b == std::string::npos) {
      fprintf(stderr, "%s:%d: expected 'name | command | response'\n", path, lineno);
      exit(2);
    }
    Vector v;
    v.name = trim(t.substr(0, a));
    v.command = parseHex(t.substr(a + 1, b - a - 1));
    v.response = parseHex(t.substr(b + 1));
    v.line = lineno;
    vectors.push_back(v);
  }
  return vectors;
}

// What each named vector needs from the board, and what it must do to it.
struct VectorSpec {
  std::function<void(FakeBoard&)> setup;
  std::function<void(FakeBoard&)> verify;
};

void defaultBoard(FakeBoard& b) {
  b.adc[0] = 512;
  b.adc[1] = 1;
}

std::map<std::string, VectorSpec> vectorSpecs() {
  std::map<std::string, VectorSpec> m;
  m["analog_read_a0_512"].setup = [](FakeBoard& b) { b.adc[0] = 512; };
  m["analog_read_a0_a1_1023_1"].setup = [](FakeBoard& b) {
    b.adc[0] = 1023;
    b.adc[1] = 1;
  };
  m["pwm_d9_128"].verify = [](FakeBoard& b) {
    CHECK(b.duty[9] == 128);
    CHECK(b.mode[9] == FakeBoard::OUTPUT);
  };
  m["pwm_d9_200_d10_0"].verify = [](FakeBoard& b) {
    CHECK(b.duty[9] == 200);
    CHECK(b.duty[10] == 0);
  };
  m["digital_write_d7_1"].verify = [](FakeBoard& b) {
    CHECK(b.level[7] == 1);
    CHECK(b.mode[7] == FakeBoard::OUTPUT);
  };
  m["set_baud_115200"].verify = [](FakeBoard& b) {
    CHECK(b.baud == 115200);
    CHECK(b.events.size() == 3 && b.events[0] == "baud 115200" &&
          b.events[1] == "delay " + std::to_string(LINX_SET_BAUD_DELAY_MS) &&
          b.events[2] == "write");
  };
  m["unsupported_0065"].verify = [](FakeBoard& b) { CHECK(b.events.size() == 1); };
  VectorSpec custom;
  custom.setup = [](FakeBoard& b) { b.adc[0] = 512; };
  custom.verify = [](FakeBoard& b) {
    CHECK(b.duty[9] == 200);
    CHECK(b.duty[10] == 0);
    // Header out, duties set, then the read, then the counts and the checksum.
    CHECK(b.events.size() == 5 && b.events[0] == "write" && b.events[1] == "aw 9" &&
          b.events[2] == "aw 10" && b.events[3] == "ar 0" && b.events[4] == "write");
  };
  m["gflow_read_ai_set_pwm_a0_512_d9_200_d10_0"] = custom;
  return m;
}

void testVectors(const std::vector<Vector>& vectors) {
  std::map<std::string, VectorSpec> specs = vectorSpecs();
  int unchecked = 0;
  // Each vector alone, on a fresh board.
  for (size_t i = 0; i < vectors.size(); ++i) {
    const Vector& v = vectors[i];
    g_context = "vector " + v.name + " (line " + std::to_string(v.line) + ")";
    Rig rig;
    defaultBoard(rig.board);
    std::map<std::string, VectorSpec>::const_iterator spec = specs.find(v.name);
    if (spec != specs.end() && spec->second.setup) spec->second.setup(rig.board);
    CHECK_BYTES(rig.exchange(v.command), v.response);
    if (spec != specs.end() && spec->second.verify) {
      spec->second.verify(rig.board);
    } else if (spec == specs.end()) {
      ++unchecked;
    }
  }
  // All of them as one session, in file order.
  g_context = "vectors as one session";
  Rig rig;
  defaultBoard(rig.board);
  for (size_t i = 0; i < vectors.size(); ++i) {
    std::map<std::string, VectorSpec>::const_iterator spec = specs.find(vectors[i].name);
    if (spec != specs.end() && spec->second.setup) spec->second.setup(rig.board);
    CHECK_BYTES(rig.exchange(vectors[i].command), vectors[i].response);
  }
  CHECK(vectors.size() >= 12);
  printf("vectors: %zu checked (%d without a side-effect check)\n", vectors.size(), unchecked);
}

// ---- Commands ------------------------------------------------------------------------------

void testIdentity() {
  g_context = "identity";
  Rig rig;
  CHECK_BYTES(rig.exchange(command(0x0102, LINX_CMD_SYNC)), response(0x0102, 0));
  CHECK_BYTES(rig.exchange(command(0xABCD, LINX_CMD_GET_API_VERSION)),
              response(0xABCD, 0, Bytes{3, 0, 0}));
  // The stock name, then " (gflow N)": how a host tells this firmware from stock LINX.
  const char* text = "Arduino Nano 328 (gflow 1)";
  Bytes name(text, text + strlen(text) + 1);
  Bytes r = rig.exchange(command(7, LINX_CMD_GET_DEVICE_NAME));
  CHECK_BYTES(r, response(7, 0, name));
  CHECK(r.size() == 33);
  CHECK(GFLOW_FIRMWARE_VERSION == 1);
  CHECK_BYTES(rig.exchange(command(8, LINX_CMD_GET_AI_REF)),
              response(8, 0, Bytes{0x00, 0x4C, 0x4B, 0x40}));
  // Extra arguments on a command that takes none are ignored, as stock LINX does.
  CHECK_BYTES(rig.exchange(command(9, LINX_CMD_SYNC, Bytes{1, 2, 3})), response(9, 0));
}

void testChannelLists() {
  g_context = "channel lists";
  Rig rig;
  Bytes dio, ai;
  for (uint8_t i = 0; i < 14; ++i) dio.push_back(i);
  for (uint8_t i = 0; i < 8; ++i) ai.push_back(i);
  struct {
    uint16_t cmd;
    Bytes data;
  } lists[] = {
      {LINX_CMD_GET_DIO_CHANS, dio},         {LINX_CMD_GET_AI_CHANS, ai},
      {LINX_CMD_GET_AO_CHANS, Bytes()},      {LINX_CMD_GET_PWM_CHANS, Bytes{3, 5, 6, 9, 10, 11}},
      {LINX_CMD_GET_QE_CHANS, Bytes()},      {LINX_CMD_GET_UART_CHANS, Bytes{0}},
      {LINX_CMD_GET_I2C_CHANS, Bytes{0}},    {LINX_CMD_GET_SPI_CHANS, Bytes{0}},
      {LINX_CMD_GET_CAN_CHANS, Bytes()},
  };
  for (size_t i = 0; i < sizeof lists / sizeof lists[0]; ++i) {
    g_context = "channel list " + std::to_string(lists[i].cmd);
    CHECK_BYTES(rig.exchange(command((uint16_t)(20 + i), lists[i].cmd)),
                response((uint16_t)(20 + i), 0, lists[i].data));
  }
}

void testBaud() {
  g_context = "set baud";
  struct {
    uint32_t requested, chosen;
  } cases[] = {{115200, 115200}, {9600, 9600}, {100000, 57600}, {1000000, 115200},
               {250, 300}, {14400, 14400}, {31250, 31250}};
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
    Rig rig;
    uint32_t b = cases[i].requested;
    Bytes r = rig.exchange(command(1, LINX_CMD_SET_BAUD,
                                   Bytes{(uint8_t)(b >> 24), (uint8_t)(b >> 16),
                                         (uint8_t)(b >> 8), (uint8_t)b}));
    g_context = "set baud " + std::to_string(b);
    CHECK_BYTES(r, response(1, 0));
    CHECK(rig.board.baud == cases[i].chosen);
    CHECK(rig.board.nowMs == LINX_SET_BAUD_DELAY_MS);
  }
  g_context = "set baud, short argument";
  Rig rig;
  CHECK_BYTES(rig.exchange(command(2, LINX_CMD_SET_BAUD, Bytes{0x00, 0x01, 0xC2})),
              response(2, LINX_STATUS_UNKNOWN_ERROR));
  CHECK(rig.board.baud == LINX_DEFAULT_BAUD);

  g_context = "get max baud";
  CHECK_BYTES(rig.exchange(command(3, LINX_CMD_GET_MAX_BAUD)),
              response(3, 0, Bytes{0x00, 0x01, 0xC2, 0x00}));

  g_context = "disconnect";
  Rig d;
  d.exchange(command(4, LINX_CMD_SET_BAUD, Bytes{0x00, 0x01, 0xC2, 0x00}));
  CHECK(d.board.baud == 115200);
  CHECK_BYTES(d.exchange(command(5, LINX_CMD_DISCONNECT)), response(5, 0));
  // Answered at the old rate, then back to 9600.
  CHECK(d.board.events.size() == 2 && d.board.events[0] == "write" &&
        d.board.events[1] == "baud 9600");
  CHECK(d.board.baud == 9600);
  CHECK_BYTES(d.exchange(command(6, LINX_CMD_SYNC)), response(6, 0));
}

void testDigital() {
  g_context = "digital write, 9 pins in two value bytes (LSB first)";
  Rig rig;
  // pins 0..8; values 1,0,1,1,0,0,0,1 | 1 -> byte0 = 0b10001101 = 0x8D, byte1 = 0x01
  Bytes args = {9, 0, 1, 2, 3, 4, 5, 6, 7, 8, 0x8D, 0x01};
  CHECK_BYTES(rig.exchange(command(1, LINX_CMD_DIGITAL_WRITE, args)), response(1, 0));
  int expected[9] = {1, 0, 1, 1, 0, 0, 0, 1, 1};
  for (int i = 0; i < 9; ++i) {
    CHECK(rig.board.level[i] == expected[i]);
    CHECK(rig.board.mode[i] == FakeBoard::OUTPUT);
  }

  g_context = "digital write, pin 14 does not exist";
  Rig bad;
  CHECK_BYTES(bad.exchange(command(2, LINX_CMD_DIGITAL_WRITE, Bytes{2, 7, 14, 0x03})),
              response(2, LINX_STATUS_PIN_DOES_NOT_EXIST));
  CHECK(bad.board.level[7] == -1);  // nothing touched

  g_context = "digital write, count disagrees with size";
  CHECK_BYTES(bad.exchange(command(3, LINX_CMD_DIGITAL_WRITE, Bytes{2, 7, 0x01})),
              response(3, LINX_STATUS_UNKNOWN_ERROR));
  CHECK_BYTES(bad.exchange(command(4, LINX_CMD_DIGITAL_WRITE)),
              response(4, LINX_STATUS_UNKNOWN_ERROR));

  g_context = "digital read, 10 pins (MSB first)";
  Rig rd;
  Bytes pins = {2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
  int levels[10] = {1, 1, 0, 0, 1, 0, 1, 0, 0, 1};
  for (int i = 0; i < 10; ++i) rd.board.inputLevel[pins[i]] = (uint8_t)levels[i];
  // first byte: 1100 1010 = 0xCA; second: 01xx xxxx = 0x40
  CHECK_BYTES(rd.exchange(command(5, LINX_CMD_DIGITAL_READ, pins)),
              response(5, 0, Bytes{0xCA, 0x40}));
  for (int i = 0; i < 10; ++i) CHECK(rd.board.mode[pins[i]] == FakeBoard::INPUT);

  g_context = "digital read, no pins";
  CHECK_BYTES(rd.exchange(command(6, LINX_CMD_DIGITAL_READ)), response(6, 0));
  g_context = "digital read, pin 20 does not exist";
  CHECK_BYTES(rd.exchange(command(7, LINX_CMD_DIGITAL_READ, Bytes{3, 20})),
              response(7, LINX_STATUS_PIN_DOES_NOT_EXIST));
}

void testAnalog() {
  g_context = "analog read, all 8 channels";
  Rig rig;
  std::vector<uint16_t> values = {0, 1023, 512, 1, 700, 341, 682, 1000};
  for (int i = 0; i < 8; ++i) rig.board.adc[i] = values[i];
  Bytes data = {10};
  Bytes packed = referencePack10(values);
  data.insert(data.end(), packed.begin(), packed.end());
  CHECK(data.size() == 11);
  CHECK_BYTES(rig.exchange(command(1, LINX_CMD_ANALOG_READ, Bytes{0, 1, 2, 3, 4, 5, 6, 7})),
              response(1, 0, data));

  g_context = "analog read, channel order and repeats";
  std::vector<uint16_t> seq = {1000, 0, 1000, 1023};
  Bytes d2 = {10};
  Bytes p2 = referencePack10(seq);
  d2.insert(d2.end(), p2.begin(), p2.end());
  CHECK_BYTES(rig.exchange(command(2, LINX_CMD_ANALOG_READ, Bytes{7, 0, 7, 1})),
              response(2, 0, d2));

  g_context = "analog read, 45 channels fill a 64-byte response";
  Bytes many(45, 1);
  Bytes r = rig.exchange(command(3, LINX_CMD_ANALOG_READ, many));
  CHECK(r.size() == 64);
  CHECK(r.size() > 4 && r[4] == 0);
  g_context = "analog read, 46 channels would not fit";
  CHECK_BYTES(rig.exchange(command(4, LINX_CMD_ANALOG_READ, Bytes(46, 1))),
              response(4, LINX_STATUS_UNKNOWN_ERROR));
  g_context = "analog read, channel 8 does not exist";
  CHECK_BYTES(rig.exchange(command(5, LINX_CMD_ANALOG_READ, Bytes{0, 8})),
              response(5, LINX_STATUS_PIN_DOES_NOT_EXIST));
  g_context = "analog read, no channels";
  CHECK_BYTES(rig.exchange(command(6, LINX_CMD_ANALOG_READ)), response(6, 0, Bytes{10}));

  g_context = "analog read, counts above 10 bits are masked";
  rig.board.adc[0] = 0xFFFF;
  CHECK_BYTES(rig.exchange(command(7, LINX_CMD_ANALOG_READ, Bytes{0})),
              response(7, 0, Bytes{10, 0xFF, 0x03}));
}

void testPwm() {
  g_context = "PWM, all six pins";
  Rig rig;
  Bytes args = {6, 3, 5, 6, 9, 10, 11, 10, 50, 100, 150, 200, 255};
  CHECK_BYTES(rig.exchange(command(1, LINX_CMD_PWM_SET_DUTY, args)), response(1, 0));
  int pins[6] = {3, 5, 6, 9, 10, 11};
  int duties[6] = {10, 50, 100, 150, 200, 255};
  for (int i = 0; i < 6; ++i) {
    CHECK(rig.board.duty[pins[i]] == duties[i]);
    CHECK(rig.board.mode[pins[i]] == FakeBoard::OUTPUT);
  }
  g_context = "PWM, pin 4 has no PWM";
  CHECK_BYTES(rig.exchange(command(2, LINX_CMD_PWM_SET_DUTY, Bytes{2, 9, 4, 1, 2})),
              response(2, LINX_STATUS_PIN_DOES_NOT_EXIST));
  CHECK(rig.board.duty[9] == 150);  // unchanged: the frame is refused as a whole
  CHECK(rig.board.duty[4] == -1);
  g_context = "PWM, count disagrees with size";
  CHECK_BYTES(rig.exchange(command(3, LINX_CMD_PWM_SET_DUTY, Bytes{2, 9, 10, 1})),
              response(3, LINX_STATUS_UNKNOWN_ERROR));
  CHECK_BYTES(rig.exchange(command(4, LINX_CMD_PWM_SET_DUTY)),
              response(4, LINX_STATUS_UNKNOWN_ERROR));
}

void testCustom() {
  g_context = "0xFC00, two channels and two pins";
  Rig rig;
  rig.board.adc[0] = 300;
  rig.board.adc[3] = 901;
  Bytes args = {2, 0, 3, 2, 9, 10, 0, 77};
  Bytes data = {10};
  Bytes packed = referencePack10(std::vector<uint16_t>{300, 901});
  data.insert(data.end(), packed.begin(), packed.end());
  CHECK_BYTES(rig.exchange(command(1, GFLOW_CMD_SET_PWM_READ_AI, args)), response(1, 0, data));
  CHECK(rig.board.duty[9] == 0 && rig.board.duty[10] == 77);

  g_context = "0xFC00, read only";
  CHECK_BYTES(rig.exchange(command(2, GFLOW_CMD_SET_PWM_READ_AI, Bytes{1, 3, 0})),
              response(2, 0, Bytes{10, 0x85, 0x03}));
  g_context = "0xFC00, set only";
  CHECK_BYTES(rig.exchange(command(3, GFLOW_CMD_SET_PWM_READ_AI, Bytes{0, 1, 9, 5})),
              response(3, 0, Bytes{10}));
  CHECK(rig.board.duty[9] == 5);
  g_context = "0xFC00, 45 channels";
  Bytes big = {45};
  big.insert(big.end(), 45, 0);
  big.push_back(0);
  CHECK(rig.exchange(command(4, GFLOW_CMD_SET_PWM_READ_AI, big)).size() == 64);

  g_context = "0xFC00, bad AI channel touches no pin";
  CHECK_BYTES(rig.exchange(command(5, GFLOW_CMD_SET_PWM_READ_AI, Bytes{1, 9, 1, 9, 200})),
              response(5, LINX_STATUS_PIN_DOES_NOT_EXIST));
  CHECK(rig.board.duty[9] == 5);
  g_context = "0xFC00, bad PWM pin";
  CHECK_BYTES(rig.exchange(command(6, GFLOW_CMD_SET_PWM_READ_AI, Bytes{1, 0, 1, 7, 200})),
              response(6, LINX_STATUS_PIN_DOES_NOT_EXIST));
  g_context = "0xFC00, counts disagree with size";
  CHECK_BYTES(rig.exchange(command(7, GFLOW_CMD_SET_PWM_READ_AI, Bytes{1, 0, 1, 9})),
              response(7, LINX_STATUS_UNKNOWN_ERROR));
  CHECK_BYTES(rig.exchange(command(8, GFLOW_CMD_SET_PWM_READ_AI, Bytes{3, 0})),
              response(8, LINX_STATUS_UNKNOWN_ERROR));
  CHECK_BYTES(rig.exchange(command(9, GFLOW_CMD_SET_PWM_READ_AI, Bytes{0})),
              response(9, LINX_STATUS_UNKNOWN_ERROR));
  CHECK(rig.board.duty[9] == 5);
}

void testUnsupported() {
  uint16_t cmds[] = {0x0001, 0x0002, 0x0007, 0x0040, 0x0060, 0x0065, 0x0080,
                     0x0081, 0x0082, 0x0084, 0x00C0, 0x0140, 0xFC01, 0xFFFF};
  Rig rig;
  for (size_t i = 0; i < sizeof cmds / sizeof cmds[0]; ++i) {
    g_context = "unsupported " + std::to_string(cmds[i]);
    CHECK_BYTES(rig.exchange(command((uint16_t)i, cmds[i], Bytes{1, 2})),
                response((uint16_t)i, LINX_STATUS_NOT_SUPPORTED));
    CHECK(rig.board.events.size() == 1);  // the answer and nothing else
  }
}

// ---- Framing ---------------------------------------------------------------------------------

void testFraming() {
  const Bytes sync1 = command(1, LINX_CMD_SYNC);
  const Bytes sync2 = command(2, LINX_CMD_SYNC);
  const Bytes sync3 = command(3, LINX_CMD_SYNC);

  g_context = "garbage, then later a frame";
  {
    Rig rig;
    CHECK(rig.exchange(Bytes{0x00, 0x12, 0x34}).empty());
    CHECK(rig.listener.stats().badStart == 1);
    CHECK_BYTES(rig.exchange(sync1), response(1, 0));
  }
  g_context = "garbage and a frame in one burst: flushed together, as stock LINX does";
  {
    Rig rig;
    Bytes burst = {0x55, 0xAA};
    burst.insert(burst.end(), sync1.begin(), sync1.end());
    CHECK(rig.exchange(burst).empty());
    CHECK(rig.board.rx.empty());
    CHECK_BYTES(rig.exchange(sync2), response(2, 0));  // the client's retry
  }
  g_context = "bad checksum";
  {
    Rig rig;
    Bytes bad = sync1;
    bad.back() ^= 0x01;
    CHECK(rig.exchange(bad).empty());
    CHECK(rig.listener.stats().badChecksum == 1);
    CHECK_BYTES(rig.exchange(sync2), response(2, 0));
  }
  g_context = "truncated frame times out";
  {
    Rig rig;
    Bytes ar = command(5, LINX_CMD_ANALOG_READ, Bytes{0});
    CHECK(rig.exchange(Bytes(ar.begin(), ar.begin() + 5)).empty());
    rig.board.nowMs += LINX_FRAME_TIMEOUT_MS / 2;
    rig.listener.poll();
    CHECK(rig.listener.stats().timeouts == 0);
    rig.board.nowMs += LINX_FRAME_TIMEOUT_MS / 2 + 1;
    rig.listener.poll();
    CHECK(rig.listener.stats().timeouts == 1);
    CHECK(rig.board.tx.empty());
    CHECK_BYTES(rig.exchange(sync2), response(2, 0));
  }
  g_context = "truncated frame, the retry arrives after the deadline but before a poll";
  {
    Rig rig;
    CHECK(rig.exchange(Bytes(sync1.begin(), sync1.begin() + 4)).empty());
    rig.board.nowMs += LINX_FRAME_TIMEOUT_MS + 5;
    CHECK_BYTES(rig.exchange(sync2), response(2, 0));
  }
  g_context = "truncated frame, the next frame completes it within the deadline";
  {
    Rig rig;
    Bytes ar = command(5, LINX_CMD_ANALOG_READ, Bytes{0});
    CHECK(rig.exchange(Bytes(ar.begin(), ar.begin() + 5)).empty());
    rig.board.nowMs += 10;
    CHECK(rig.exchange(sync1).empty());  // mixed into a frame whose checksum fails
    CHECK_BYTES(rig.exchange(sync2), response(2, 0));
  }
  g_context = "size bytes outside 7..64";
  {
    Rig rig;
    uint8_t sizes[] = {0, 1, 6, 65, 0x80, 0xFF};
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; ++i) {
      Bytes bad = {0xFF, sizes[i], 0x00, 0x01, 0x00, 0x00, 0x07};
      bad.resize(70, 0x00);
      CHECK(rig.exchange(bad).empty());
      CHECK(rig.board.rx.empty());
    }
    CHECK(rig.listener.stats().badSize == sizeof sizes / sizeof sizes[0]);
    CHECK_BYTES(rig.exchange(sync3), response(3, 0));
  }
  g_context = "a 64-byte frame is accepted";
  {
    Rig rig;
    Bytes pins;
    for (int i = 0; i < LINX_MAX_ARGS; ++i) pins.push_back((uint8_t)(i % 14));
    Bytes f = command(9, LINX_CMD_DIGITAL_READ, pins);
    CHECK(f.size() == 64);
    CHECK_BYTES(rig.exchange(f), response(9, 0, Bytes(8, 0)));
  }
  g_context = "back-to-back frames in one burst";
  {
    Rig rig;
    rig.board.adc[0] = 512;
    Bytes burst = sync1;
    Bytes ar = command(2, LINX_CMD_ANALOG_READ, Bytes{0});
    burst.insert(burst.end(), ar.begin(), ar.end());
    burst.insert(burst.end(), sync3.begin(), sync3.end());
    Bytes expected = response(1, 0);
    Bytes r2 = response(2, 0, Bytes{10, 0x00, 0x02});
    Bytes r3 = response(3, 0);
    expected.insert(expected.end(), r2.begin(), r2.end());
    expected.insert(expected.end(), r3.begin(), r3.end());
    CHECK_BYTES(rig.exchange(burst), expected);
    CHECK(rig.listener.stats().frames == 3);
  }
  g_context = "one byte per poll";
  {
    Rig rig;
    Bytes out;
    for (size_t i = 0; i < sync1.size(); ++i) {
      Bytes r = rig.exchange(Bytes{sync1[i]});
      out.insert(out.end(), r.begin(), r.end());
      rig.board.nowMs += 1;
    }
    CHECK_BYTES(out, response(1, 0));
  }
  g_context = "the deadline survives millis() wrapping";
  {
    Rig rig;
    rig.board.nowMs = 0xFFFFFFF0u;
    CHECK(rig.exchange(Bytes(sync1.begin(), sync1.begin() + 3)).empty());
    rig.board.nowMs += 50;  // wrapped
    rig.listener.poll();
    CHECK(rig.listener.stats().timeouts == 0);
    CHECK_BYTES(rig.exchange(Bytes(sync1.begin() + 3, sync1.end())), response(1, 0));
  }
}

// ---- Random streams ------------------------------------------------------------------------

uint32_t g_rng = 12345u;
uint32_t rnd() {
  g_rng = g_rng * 1664525u + 1013904223u;
  return g_rng >> 8;
}

// Splits a listener's output into frames; false if it is not a sequence of whole, valid
// response frames.
bool wellFormed(const Bytes& out, int* frames) {
  size_t i = 0;
  *frames = 0;
  while (i < out.size()) {
    if (out[i] != 0xFF || i + 1 >= out.size()) return false;
    uint8_t size = out[i + 1];
    if (size < LINX_RESP_OVERHEAD || size > LINX_MAX_FRAME || i + size > out.size()) return false;
    uint8_t sum = 0;
    for (size_t k = i; k < i + size - 1; ++k) sum = (uint8_t)(sum + out[k]);
    if (sum != out[i + size - 1]) return false;
    i += size;
    ++*frames;
  }
  return true;
}

void testRandomStreams() {
  g_context = "random streams";
  const uint16_t cmds[] = {0x0000, 0x0003, 0x0004, 0x0005, 0x0008, 0x0009, 0x000B, 0x0024,
                           0x0041, 0x0042, 0x0061, 0x0064, 0x0065, 0x0083, 0xFC00, 0x1234};
  int answered = 0, bursts = 0, bad = 0;
  for (int round = 0; round < 200; ++round) {
    Rig rig;
    for (int i = 0; i < 8; ++i) rig.board.adc[i] = (uint16_t)(rnd() & 0x3FF);
    for (int step = 0; step < 100; ++step) {
      Bytes in;
      uint32_t kind = rnd() % 6;
      if (kind == 0) {
        // pure noise, sometimes with 0xFF in it
        size_t n = 1 + rnd() % 80;
        for (size_t k = 0; k < n; ++k) in.push_back((uint8_t)((rnd() % 4) ? rnd() : 0xFF));
      } else {
        // a frame with random arguments, sometimes corrupted or cut short
        Bytes args;
        size_t n = rnd() % (LINX_MAX_ARGS + 1);
        for (size_t k = 0; k < n; ++k) args.push_back((uint8_t)(rnd() % 16));
        in = command((uint16_t)rnd(), cmds[rnd() % (sizeof cmds / sizeof cmds[0])], args);
        if (kind == 1) in[rnd() % in.size()] ^= (uint8_t)(1 + rnd() % 255);
        if (kind == 2) in.resize(rnd() % in.size());
      }
      Bytes out = rig.exchange(in);
      int frames = 0;
      if (!wellFormed(out, &frames)) ++bad;
      answered += frames;
      ++bursts;
      // Let any partial frame expire, then the listener must answer a clean sync.
      rig.board.nowMs += LINX_FRAME_TIMEOUT_MS + 1;
      rig.listener.poll();
      Bytes r = rig.exchange(command(0x7777, LINX_CMD_SYNC));
      if (r != response(0x7777, 0)) ++bad;
      rig.board.nowMs += 1;
    }
  }
  CHECK(bad == 0);
  CHECK(answered > 1000);
  printf("random streams: %d bursts, %d frames answered, %d malformed\n", bursts, answered, bad);
}

void testBitPacker() {
  g_context = "BitPacker";
  for (int n = 0; n <= LINX_MAX_AI_PER_FRAME; ++n) {
    std::vector<uint16_t> values;
    for (int i = 0; i < n; ++i) values.push_back((uint16_t)(rnd() & 0xFFFF));  // masked to 10 bits
    Bytes out;
    linx::BitPacker packer;
    for (int i = 0; i < n; ++i) {
      packer.put(values[i], 10);
      while (packer.hasByte()) out.push_back(packer.takeByte());
      values[i] &= 0x3FF;
    }
    if (packer.hasPartial()) out.push_back(packer.takePartial());
    CHECK(!packer.hasByte() && !packer.hasPartial());
    CHECK_BYTES(out, referencePack10(values));
  }
  CHECK(linx::checksum(parseHex("FF 07 00 01 00 00").data(), 6) == 0x07);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: %s VECTORS_FILE\n", argv[0]);
    return 2;
  }
  testVectors(loadVectors(argv[1]));
  testIdentity();
  testChannelLists();
  testBaud();
  testDigital();
  testAnalog();
  testPwm();
  testCustom();
  testUnsupported();
  testFraming();
  testBitPacker();
  testRandomStreams();
  printf("host tests: %d checks, %d failed\n", g_checks, g_failures);
  return g_failures == 0 ? 0 : 1;
}
