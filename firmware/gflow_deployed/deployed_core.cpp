/*
 * deployed_core.cpp - the deployed image's listener (see deployed_core.h).
 *
 * Receive rules as gflow_linx's: a frame not starting with 0xFF, with a size below 7 or
 * above 64, or with a bad checksum flushes the input and is not answered; a partial frame
 * older than GFD_FRAME_TIMEOUT_MS is dropped. Any well-formed frame counts as the host
 * speaking (the silence watch). Unknown commands answer status 1.
 */
#include "deployed_core.h"

#include <string.h>

namespace gfd {

namespace {

uint16_t readU16(const uint8_t* p) { return (uint16_t)(p[0] | (p[1] << 8)); }

char hexDigit(uint8_t v) { return (char)(v < 10 ? '0' + v : 'a' + v - 10); }

}  // namespace

uint8_t checksum(const uint8_t* frame, uint8_t length) {
  uint8_t sum = 0;
  for (uint8_t i = 0; i < length; ++i) sum = (uint8_t)(sum + frame[i]);
  return sum;
}

Listener::Listener(Port& port, Loop& loop)
    : port_(port), loop_(loop), rxLength_(0), sum_(0), frameStartMs_(0), lastHostMs_(0),
      silenceMs_(0), onSilent_(GFD_ON_SILENT_KEEP) {}

void Listener::begin() {
  rxLength_ = 0;
  lastHostMs_ = port_.millis();
}

void Listener::poll() {
  uint32_t now = port_.millis();
  if (rxLength_ > 0 && (uint32_t)(now - frameStartMs_) > (uint32_t)GFD_FRAME_TIMEOUT_MS)
    rxLength_ = 0;
  while (port_.available() > 0) {
    int c = port_.read();
    if (c < 0) break;
    uint8_t byte = (uint8_t)c;
    if (rxLength_ == 0) {
      if (byte != GFD_SOF) {
        while (port_.available() > 0 && port_.read() >= 0) {}
        break;
      }
      frameStartMs_ = port_.millis();
    }
    rx_[rxLength_++] = byte;
    if (rxLength_ == 2 && (byte < GFD_CMD_OVERHEAD || byte > GFD_MAX_FRAME)) {
      rxLength_ = 0;
      while (port_.available() > 0 && port_.read() >= 0) {}
      break;
    }
    if (rxLength_ >= 2 && rxLength_ == rx_[1]) {
      handleFrame();
      rxLength_ = 0;
    }
  }
  if (loop_.running() && silenceMs_ > 0 && onSilent_ == GFD_ON_SILENT_STOP &&
      (uint32_t)(port_.millis() - lastHostMs_) > (uint32_t)silenceMs_)
    loop_.stop(GFD_STATE_STOPPED_SILENT);
  sendRow();
}

void Listener::handleFrame() {
  uint8_t n = rx_[1];
  if (checksum(rx_, (uint8_t)(n - 1)) != rx_[n - 1]) {
    while (port_.available() > 0 && port_.read() >= 0) {}
    return;
  }
  lastHostMs_ = port_.millis();
  dispatch((uint16_t)((rx_[4] << 8) | rx_[5]), rx_ + 6, (uint8_t)(n - GFD_CMD_OVERHEAD));
}

/* ---- Answers ------------------------------------------------------------------------ */

void Listener::emit(uint8_t byte) {
  port_.write(byte);
  sum_ = (uint8_t)(sum_ + byte);
}

void Listener::begin(uint8_t status, uint8_t dataLength) {
  sum_ = 0;
  emit(GFD_SOF);
  emit((uint8_t)(GFD_RESP_OVERHEAD + dataLength));
  emit(rx_[2]);
  emit(rx_[3]);
  emit(status);
}

void Listener::emitU16(uint16_t v) {
  emit((uint8_t)v);
  emit((uint8_t)(v >> 8));
}

void Listener::emitU32(uint32_t v) {
  emitU16((uint16_t)v);
  emitU16((uint16_t)(v >> 16));
}

void Listener::emitFloat(float v) {
  uint8_t b[4];
  memcpy(b, &v, 4);
  for (uint8_t i = 0; i < 4; ++i) emit(b[i]);
}

void Listener::end() { port_.write(sum_); }

void Listener::dispatch(uint16_t command, const uint8_t* args, uint8_t n) {
  switch (command) {
    case GFD_CMD_SYNC: respondStatus(GFD_OK); return;
    case GFD_CMD_GET_DEVICE_ID:
      begin(GFD_OK, 2);
      emit(GFD_DEVICE_FAMILY);
      emit(GFD_DEVICE_ID);
      end();
      return;
    case GFD_CMD_GET_API_VERSION:
      begin(GFD_OK, 3);
      emit(GFD_API_MAJOR);
      emit(GFD_API_MINOR);
      emit(GFD_API_SUBMINOR);
      end();
      return;
    case GFD_CMD_GET_MAX_BAUD: {   /* LINX's order: big-endian */
      uint32_t baud = GFD_BAUD;
      begin(GFD_OK, 4);
      for (int8_t shift = 24; shift >= 0; shift -= 8) emit((uint8_t)(baud >> shift));
      end();
      return;
    }
    case GFD_CMD_GET_DEVICE_NAME: deviceName(); return;
    case GFD_CMD_DISCONNECT:
    case GFD_CMD_STOP: {
      if (loop_.running()) loop_.stop(GFD_STATE_STOPPED_HOST);
      if (command == GFD_CMD_DISCONNECT) {
        respondStatus(GFD_OK);
        return;
      }
      Status s;
      loop_.status(s);
      begin(GFD_OK, 4);
      emitU32(s.ticks);
      end();
      return;
    }
    case GFD_CMD_MODEL_INFO: modelInfo(); return;
    case GFD_CMD_START: startCmd(args, n); return;
    case GFD_CMD_SET_PARAMS: setParamsCmd(args, n); return;
    case GFD_CMD_GET_PARAMS: getParamsCmd(args, n); return;
    case GFD_CMD_STATUS: statusCmd(); return;
    case GFD_CMD_STALL:
      respondStatus(GFD_OK);
      loop_.stall();
      return;
    default: respondStatus(GFD_UNSUPPORTED); return;
  }
}

void Listener::deviceName() {
  static const char prefix[] = GFD_DEVICE_NAME_PREFIX;
  uint8_t nPrefix = (uint8_t)(sizeof prefix - 1);
  uint32_t id = loop_.info().modelId;
  begin(GFD_OK, (uint8_t)(nPrefix + 8 + 2));  /* prefix, 8 hex digits, ')', NUL */
  for (uint8_t i = 0; i < nPrefix; ++i) emit((uint8_t)prefix[i]);
  for (int8_t shift = 28; shift >= 0; shift -= 4) emit((uint8_t)hexDigit((uint8_t)((id >> shift) & 0xF)));
  emit(')');
  emit(0);
  end();
}

void Listener::modelInfo() {
  const ModelInfo& m = loop_.info();
  begin(GFD_OK, (uint8_t)(12 + m.nAdc + m.nPwm));
  emitU32(m.rateHz);
  emit(m.nAdc);
  emit(m.nPwm);
  emit(m.nParam);
  emit(m.nLog);
  emitU32(m.modelId);
  for (uint8_t i = 0; i < m.nAdc; ++i) emit(m.adcChannels[i]);
  for (uint8_t i = 0; i < m.nPwm; ++i) emit(m.pwmPins[i]);
  end();
}

void Listener::startCmd(const uint8_t* args, uint8_t n) {
  if (n != 5) return respondStatus(GFD_BAD_ARGS);
  uint16_t decimation = readU16(args);
  uint16_t silenceMs = readU16(args + 2);
  uint8_t onSilent = args[4];
  if (decimation == 0 || onSilent > GFD_ON_SILENT_STOP) return respondStatus(GFD_BAD_ARGS);
  if (loop_.running()) return respondStatus(GFD_RUNNING);
  uint8_t status = loop_.start(decimation);
  if (status == GFD_OK) {
    silenceMs_ = silenceMs;
    onSilent_ = onSilent;
    lastHostMs_ = port_.millis();
  }
  respondStatus(status);
}

void Listener::setParamsCmd(const uint8_t* args, uint8_t n) {
  const uint8_t pairs = (uint8_t)(n / 5);
  if (n % 5 != 0 || pairs == 0) return respondStatus(GFD_BAD_ARGS);
  uint8_t slots[GFD_MAX_ARGS / 5];
  float values[GFD_MAX_ARGS / 5];
  for (uint8_t i = 0; i < pairs; ++i) {
    slots[i] = args[5 * i];
    if (slots[i] >= loop_.info().nParam) return respondStatus(GFD_BAD_ARGS);
    memcpy(&values[i], args + 5 * i + 1, 4);
    if (values[i] != values[i]) return respondStatus(GFD_BAD_ARGS);   /* NaN */
  }
  loop_.setParams(slots, values, pairs);
  respondStatus(GFD_OK);
}

void Listener::getParamsCmd(const uint8_t* args, uint8_t n) {
  if (n != 2) return respondStatus(GFD_BAD_ARGS);
  uint8_t first = args[0], count = args[1];
  if (count > (GFD_MAX_FRAME - GFD_RESP_OVERHEAD) / 4 || first + count > loop_.info().nParam)
    return respondStatus(GFD_BAD_ARGS);
  begin(GFD_OK, (uint8_t)(4 * count));
  for (uint8_t i = 0; i < count; ++i) emitFloat(loop_.param((uint8_t)(first + i)));
  end();
}

void Listener::statusCmd() {
  Status s;
  loop_.status(s);
  begin(GFD_OK, GFD_STATUS_BYTES);
  emit(s.state);
  emit(s.resetFlags);
  emitU32(s.ticks);
  emitU16(s.overruns);
  emitU16(s.maxTickCycles);
  emitU16(s.lastTickCycles);
  emitU16(s.rowsDropped);
  emitU16(s.adcLate);
  emitU16(s.decimation);
  end();
}

/* A row goes out whole or waits in the loop (which counts it dropped when the next one
 * comes first): a command's answer is never interleaved with a row. */
void Listener::sendRow() {
  const uint8_t nLog = loop_.info().nLog;
  const uint8_t size = (uint8_t)(GFD_RESP_OVERHEAD + 4 + 4 * nLog);
  if (port_.writable() < size) return;
  uint32_t tick;
  float values[GFD_MAX_LOG];
  if (!loop_.takeRow(&tick, values)) return;
  sum_ = 0;
  emit(GFD_SOF);
  emit(size);
  emit((uint8_t)(GFD_STREAM_PACKET >> 8));
  emit((uint8_t)GFD_STREAM_PACKET);
  emit(GFD_OK);
  emitU32(tick);
  for (uint8_t i = 0; i < nLog; ++i) emitFloat(values[i]);
  end();
}

}  // namespace gfd
