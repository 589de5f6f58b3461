/*
 * deployed_host_test.cpp - host tests of the deployed image's listener (deployed_core.cpp) with a
 * fake serial port, a fake clock and a fake loop: every command's answer byte for byte, its
 * refusals, the stream frame, the host-silence watch and the framing rules. `make -C firmware
 * deployed-host-test` builds and runs it; exit status 0 when every check passes.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <deque>
#include <vector>

#include "../gflow_deployed/deployed_core.h"
#include "../gflow_linx/linx_protocol.h"

/* The LINX numbers the deployed image keeps are gflow_linx's. */
static_assert(GFD_SOF == LINX_SOF && GFD_MAX_FRAME == LINX_MAX_FRAME, "framing");
static_assert(GFD_CMD_OVERHEAD == LINX_CMD_OVERHEAD && GFD_RESP_OVERHEAD == LINX_RESP_OVERHEAD, "overheads");
static_assert(GFD_FRAME_TIMEOUT_MS == LINX_FRAME_TIMEOUT_MS, "partial-frame timeout");
static_assert(GFD_CMD_SYNC == LINX_CMD_SYNC && GFD_CMD_GET_DEVICE_ID == LINX_CMD_GET_DEVICE_ID &&
                  GFD_CMD_GET_API_VERSION == LINX_CMD_GET_API_VERSION &&
                  GFD_CMD_GET_MAX_BAUD == LINX_CMD_GET_MAX_BAUD && GFD_CMD_DISCONNECT == LINX_CMD_DISCONNECT &&
                  GFD_CMD_GET_DEVICE_NAME == LINX_CMD_GET_DEVICE_NAME,
              "command numbers");

typedef std::vector<uint8_t> Bytes;

static int failures = 0, checks = 0;
#define CHECK(cond)                                                           \
  do {                                                                        \
    ++checks;                                                                 \
    if (!(cond)) {                                                            \
      ++failures;                                                             \
      fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                         \
  } while (0)

class FakePort : public gfd::Port {
 public:
  std::deque<uint8_t> in;
  Bytes out;
  uint32_t now = 0;
  int room = 63;
  int available() override { return (int)in.size(); }
  int read() override {
    if (in.empty()) return -1;
    uint8_t b = in.front();
    in.pop_front();
    return b;
  }
  void write(uint8_t byte) override { out.push_back(byte); }
  int writable() override { return room; }
  uint32_t millis() override { return now; }
};

class FakeLoop : public gfd::Loop {
 public:
  gfd::ModelInfo m;
  uint8_t adc[1] = {3};
  uint8_t pins[2] = {9, 10};
  float params[3] = {1.0f, 2.0f, 3.0f};
  bool on = false;
  uint8_t startStatus = GFD_OK, stoppedWith = 0xFF;
  uint16_t decimation = 0;
  int sets = 0, stalls = 0;
  bool rowWaiting = false;
  uint32_t rowTick = 0;
  float row[2] = {0, 0};
  FakeLoop() {
    m.rateHz = 1000;
    m.nAdc = 1;
    m.nPwm = 2;
    m.nParam = 3;
    m.nLog = 2;
    m.modelId = 0x02d7668aUL;
    m.adcChannels = adc;
    m.pwmPins = pins;
  }
  const gfd::ModelInfo& info() override { return m; }
  uint8_t start(uint16_t d) override {
    if (startStatus == GFD_OK) {
      on = true;
      decimation = d;
    }
    return startStatus;
  }
  void stop(uint8_t why) override {
    on = false;
    stoppedWith = why;
  }
  bool running() override { return on; }
  void setParams(const uint8_t* slots, const float* values, uint8_t n) override {
    ++sets;
    for (uint8_t i = 0; i < n; ++i) params[slots[i]] = values[i];
  }
  float param(uint8_t slot) override { return params[slot]; }
  void status(gfd::Status& s) override {
    s.state = on ? GFD_STATE_RUNNING : GFD_STATE_IDLE;
    s.resetFlags = 8;
    s.ticks = 0x01020304UL;
    s.overruns = 5;
    s.maxTickCycles = 7104;
    s.lastTickCycles = 6848;
    s.rowsDropped = 1;
    s.adcLate = 2;
    s.decimation = 3;
  }
  bool takeRow(uint32_t* tick, float* values) override {
    if (!rowWaiting) return false;
    *tick = rowTick;
    values[0] = row[0];
    values[1] = row[1];
    rowWaiting = false;
    return true;
  }
  void stall() override { ++stalls; }
};

static Bytes command(uint16_t packet, uint16_t cmd, const Bytes& args = Bytes()) {
  Bytes f = {0xFF, (uint8_t)(7 + args.size()), (uint8_t)(packet >> 8), (uint8_t)packet, (uint8_t)(cmd >> 8),
             (uint8_t)cmd};
  f.insert(f.end(), args.begin(), args.end());
  uint8_t sum = 0;
  for (uint8_t b : f) sum = (uint8_t)(sum + b);
  f.push_back(sum);
  return f;
}

static Bytes answer(uint16_t packet, uint8_t status, const Bytes& data = Bytes()) {
  Bytes f = {0xFF, (uint8_t)(6 + data.size()), (uint8_t)(packet >> 8), (uint8_t)packet, status};
  f.insert(f.end(), data.begin(), data.end());
  uint8_t sum = 0;
  for (uint8_t b : f) sum = (uint8_t)(sum + b);
  f.push_back(sum);
  return f;
}

static Bytes le32(uint32_t v) { return {(uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24)}; }
static Bytes le16(uint16_t v) { return {(uint8_t)v, (uint8_t)(v >> 8)}; }
static Bytes f32(float v) {
  uint8_t b[4];
  memcpy(b, &v, 4);
  return Bytes(b, b + 4);
}
static Bytes cat(std::initializer_list<Bytes> parts) {
  Bytes out;
  for (const Bytes& p : parts) out.insert(out.end(), p.begin(), p.end());
  return out;
}

struct Rig {
  FakePort port;
  FakeLoop loop;
  gfd::Listener listener{port, loop};
  Rig() { listener.begin(); }
  Bytes send(const Bytes& frame) {
    port.out.clear();
    port.in.insert(port.in.end(), frame.begin(), frame.end());
    listener.poll();
    return port.out;
  }
};

static void test_standard_commands() {
  Rig r;
  CHECK(r.send(command(1, 0x0000)) == answer(1, 0));
  CHECK(r.send(command(2, 0x0003)) == answer(2, 0, {0x02, 0x05}));
  CHECK(r.send(command(3, 0x0004)) == answer(3, 0, {3, 0, 0}));
  CHECK(r.send(command(4, 0x0005)) == answer(4, 0, {0x00, 0x07, 0xA1, 0x20}));  /* 500000, big-endian */
  const char* name = "Arduino Nano 328 (gflow deployed 1 02d7668a)";
  Bytes data(name, name + strlen(name) + 1);
  CHECK(r.send(command(5, 0x0024)) == answer(5, 0, data));
  CHECK(r.send(command(6, 0x0065)) == answer(6, 1));    /* analog write: not here */
  CHECK(r.send(command(7, 0xFC00)) == answer(7, 1));    /* gflow_linx's custom command: not here */
}

static void test_model_info_and_status() {
  Rig r;
  CHECK(r.send(command(9, 0xFC10)) == answer(9, 0, cat({le32(1000), {1, 2, 3, 2}, le32(0x02d7668aUL), {3, 9, 10}})));
  CHECK(r.send(command(10, 0xFC14)) ==
        answer(10, 0, cat({{GFD_STATE_IDLE, 8}, le32(0x01020304UL), le16(5), le16(7104), le16(6848), le16(1),
                           le16(2), le16(3)})));
}

static void test_start_and_its_refusals() {
  Rig r;
  CHECK(r.send(command(1, 0xFC11, {1, 0, 0, 0})) == answer(1, GFD_BAD_ARGS));         /* 4 bytes, not 5 */
  CHECK(r.send(command(2, 0xFC11, {0, 0, 0, 0, 0})) == answer(2, GFD_BAD_ARGS));      /* decimation 0 */
  CHECK(r.send(command(3, 0xFC11, {1, 0, 0, 0, 2})) == answer(3, GFD_BAD_ARGS));      /* on_silent 2 */
  CHECK(!r.loop.on);
  r.loop.startStatus = GFD_PIN_REFUSED;
  CHECK(r.send(command(4, 0xFC11, {1, 0, 0, 0, 0})) == answer(4, GFD_PIN_REFUSED));
  r.loop.startStatus = GFD_OK;
  CHECK(r.send(command(5, 0xFC11, {7, 1, 0, 0, 0})) == answer(5, GFD_OK));
  CHECK(r.loop.on && r.loop.decimation == 263);
  CHECK(r.send(command(6, 0xFC11, {1, 0, 0, 0, 0})) == answer(6, GFD_RUNNING));
  CHECK(r.send(command(7, 0xFC12)) == answer(7, 0, le32(0x01020304UL)));
  CHECK(!r.loop.on && r.loop.stoppedWith == GFD_STATE_STOPPED_HOST);
  r.loop.on = true;
  CHECK(r.send(command(8, 0x0011)) == answer(8, 0));
  CHECK(!r.loop.on && r.loop.stoppedWith == GFD_STATE_STOPPED_HOST);
}

static void test_parameters() {
  Rig r;
  CHECK(r.send(command(1, 0xFC13, cat({{0}, f32(5.5f), {2}, f32(-1.25f)}))) == answer(1, 0));
  CHECK(r.loop.sets == 1 && r.loop.params[0] == 5.5f && r.loop.params[1] == 2.0f && r.loop.params[2] == -1.25f);
  CHECK(r.send(command(2, 0xFC13, cat({{0}, f32(9.0f), {3}, f32(1.0f)}))) == answer(2, GFD_BAD_ARGS));
  CHECK(r.send(command(3, 0xFC13, cat({{0}, f32(NAN)}))) == answer(3, GFD_BAD_ARGS));
  CHECK(r.send(command(4, 0xFC13, {0, 1, 2})) == answer(4, GFD_BAD_ARGS));
  CHECK(r.send(command(5, 0xFC13)) == answer(5, GFD_BAD_ARGS));
  CHECK(r.loop.sets == 1 && r.loop.params[0] == 5.5f);    /* a refused frame applies nothing */
  CHECK(r.send(command(6, 0xFC15, {1, 2})) == answer(6, 0, cat({f32(2.0f), f32(-1.25f)})));
  CHECK(r.send(command(7, 0xFC15, {2, 2})) == answer(7, GFD_BAD_ARGS));
  /* the most a frame holds: 11 pairs */
  Bytes many;
  for (int i = 0; i < 11; ++i) many = cat({many, {(uint8_t)(i % 3)}, f32((float)i)});
  CHECK(r.send(command(8, 0xFC13, many)) == answer(8, 0));
  CHECK(r.loop.params[0] == 9.0f && r.loop.params[1] == 10.0f && r.loop.params[2] == 8.0f);
}

static void test_stream_rows() {
  Rig r;
  r.loop.rowWaiting = true;
  r.loop.rowTick = 0x00ABCDEFUL;
  r.loop.row[0] = 0.5f;
  r.loop.row[1] = -3.0f;
  r.port.room = 17;                       /* the row's 18 bytes do not fit: it waits in the loop */
  r.listener.poll();
  CHECK(r.port.out.empty() && r.loop.rowWaiting);
  r.port.room = 18;
  r.listener.poll();
  CHECK(r.port.out == answer(0, 0, cat({le32(0x00ABCDEFUL), f32(0.5f), f32(-3.0f)})));
  CHECK(!r.loop.rowWaiting);
  /* a command's answer and a row in one poll: the answer first, each frame whole */
  r.loop.rowWaiting = true;
  Bytes both = r.send(command(3, 0x0000));
  CHECK(both == cat({answer(3, 0), answer(0, 0, cat({le32(0x00ABCDEFUL), f32(0.5f), f32(-3.0f)}))}));
}

static void test_the_silence_watch() {
  Rig r;
  r.send(command(1, 0xFC11, cat({le16(1), le16(200), {GFD_ON_SILENT_STOP}})));
  CHECK(r.loop.on);
  r.port.now = 150;
  r.send(command(2, 0x0000));             /* the host speaks at 150 ms */
  r.port.now = 350;
  r.listener.poll();
  CHECK(r.loop.on);                       /* 200 ms since then, not more */
  r.port.now = 351;
  r.listener.poll();
  CHECK(!r.loop.on && r.loop.stoppedWith == GFD_STATE_STOPPED_SILENT);
  /* a bad frame is not the host speaking */
  Rig k;
  k.send(command(1, 0xFC11, cat({le16(1), le16(200), {GFD_ON_SILENT_STOP}})));
  k.port.now = 150;
  Bytes bad = command(2, 0x0000);
  bad.back() ^= 1;
  k.send(bad);
  k.port.now = 201;
  k.listener.poll();
  CHECK(!k.loop.on && k.loop.stoppedWith == GFD_STATE_STOPPED_SILENT);
  /* keep: the loop runs on */
  Rig q;
  q.send(command(1, 0xFC11, cat({le16(1), le16(200), {GFD_ON_SILENT_KEEP}})));
  q.port.now = 100000;
  q.listener.poll();
  CHECK(q.loop.on);
  /* silence 0: no watch */
  Rig z;
  z.send(command(1, 0xFC11, cat({le16(1), le16(0), {GFD_ON_SILENT_STOP}})));
  z.port.now = 100000;
  z.listener.poll();
  CHECK(z.loop.on);
}

static void test_framing() {
  Rig r;
  CHECK(r.send(cat({{0x00, 0x13}, command(1, 0x0000)})).empty());    /* a bad start flushes all */
  CHECK(r.send(command(2, 0x0000)) == answer(2, 0));
  Bytes bad = command(3, 0x0000);
  bad.back() ^= 0x55;
  CHECK(r.send(bad).empty());
  CHECK(r.send({0xFF, 0x03, 0x00}).empty());                         /* size below 7 */
  CHECK(r.send({0xFF, 0x41}).empty());                               /* size above 64 */
  CHECK(r.send(command(4, 0x0000)) == answer(4, 0));
  Bytes part = command(5, 0x0000);
  r.send(Bytes(part.begin(), part.begin() + 3));
  r.port.now += 101;                                                 /* the rest too late: dropped */
  r.listener.poll();
  CHECK(r.send(command(6, 0x0000)) == answer(6, 0));
  Bytes slow = command(7, 0x0003);                                   /* a byte a poll, in time */
  Bytes got;
  for (uint8_t b : slow) {
    Bytes o = r.send({b});
    got.insert(got.end(), o.begin(), o.end());
  }
  CHECK(got == answer(7, 0, {0x02, 0x05}));
  /* noise: after each burst, a clean sync (after the partial-frame timeout) is answered */
  srand(7);
  for (int i = 0; i < 5000; ++i) {
    Bytes noise(1 + rand() % 80);
    for (uint8_t& b : noise) b = (uint8_t)rand();
    r.send(noise);
    r.port.now += 101;
    r.listener.poll();
    CHECK(r.send(command(8, 0x0000)) == answer(8, 0));
  }
}

static void test_stall() {
  Rig r;
  CHECK(r.send(command(1, 0xFC1F)) == answer(1, 0));   /* answered before the loop hangs */
  CHECK(r.loop.stalls == 1);
}

int main() {
  test_standard_commands();
  test_model_info_and_status();
  test_start_and_its_refusals();
  test_parameters();
  test_stream_rows();
  test_the_silence_watch();
  test_framing();
  test_stall();
  printf("deployed core: %d checks, %d failed\n", checks, failures);
  return failures ? 1 : 0;
}
