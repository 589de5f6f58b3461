/*
 * deployed_core.h - the deployed image's listener: LINX frames in, answers and the log
 * stream out, the host-silence watch. Plain C++ (no Arduino.h, no heap): the sketch binds it
 * to the UART and to the timer-driven loop, the host test to fakes.
 */
#ifndef GFLOW_DEPLOYED_CORE_H
#define GFLOW_DEPLOYED_CORE_H

#include <stdint.h>

#include "deployed_protocol.h"

namespace gfd {

/* The serial link. */
class Port {
 public:
  virtual int available() = 0;          /* bytes waiting to be read */
  virtual int read() = 0;               /* next byte, or -1 */
  virtual void write(uint8_t byte) = 0;
  virtual int writable() = 0;           /* bytes that can be written without waiting */
  virtual uint32_t millis() = 0;

 protected:
  ~Port() {}
};

/* What the loop reports (GFD_CMD_STATUS). */
struct Status {
  uint8_t state;          /* GFD_STATE_* */
  uint8_t resetFlags;     /* MCUSR at boot: 1 power-on, 2 external, 4 brown-out, 8 watchdog */
  uint32_t ticks;         /* ticks since start */
  uint16_t overruns;      /* ticks that ended after the next one was due */
  uint16_t maxTickCycles; /* longest tick, CPU cycles (from the tick's due time) */
  uint16_t lastTickCycles;
  uint16_t rowsDropped;   /* rows the link could not take in time */
  uint16_t adcLate;       /* ticks that waited for their conversions to finish */
  uint16_t decimation;
};

/* The model's shape (GFD_CMD_MODEL_INFO). */
struct ModelInfo {
  uint32_t rateHz;
  uint8_t nAdc, nPwm, nParam, nLog;
  uint32_t modelId;
  const uint8_t* adcChannels;  /* in RAM or, on the AVR, read by the binding */
  const uint8_t* pwmPins;
};

/* The timer-driven loop, implemented by the sketch. */
class Loop {
 public:
  virtual const ModelInfo& info() = 0;
  /* Reset the model (keeping its parameters) and run it; GFD_OK or why not. */
  virtual uint8_t start(uint16_t decimation) = 0;
  /* Stop ticking, every output 0; state says why (GFD_STATE_STOPPED_*). */
  virtual void stop(uint8_t state) = 0;
  virtual bool running() = 0;
  /* Apply n (slot, value) pairs at once, between two ticks (slots already checked). */
  virtual void setParams(const uint8_t* slots, const float* values, uint8_t n) = 0;
  virtual float param(uint8_t slot) = 0;
  virtual void status(Status& out) = 0;
  /* The row a tick left for the stream, if one waits: its tick and GF_N_LOG values. */
  virtual bool takeRow(uint32_t* tick, float* values) = 0;
  /* Hang (the watchdog's test): never returns on the board. */
  virtual void stall() = 0;

 protected:
  ~Loop() {}
};

class Listener {
 public:
  Listener(Port& port, Loop& loop);
  void begin();
  /* From the main loop: answer complete frames, stop the loop when the host has been silent
   * too long (on_silent = stop), send a waiting row when the link can take it whole. */
  void poll();

 private:
  void handleFrame();
  void dispatch(uint16_t command, const uint8_t* args, uint8_t n);
  void begin(uint8_t status, uint8_t dataLength);
  void emit(uint8_t byte);
  void emitU16(uint16_t v);
  void emitU32(uint32_t v);
  void emitFloat(float v);
  void end();
  void respondStatus(uint8_t status) { begin(status, 0); end(); }
  void modelInfo();
  void startCmd(const uint8_t* args, uint8_t n);
  void setParamsCmd(const uint8_t* args, uint8_t n);
  void getParamsCmd(const uint8_t* args, uint8_t n);
  void statusCmd();
  void deviceName();
  void sendRow();

  Port& port_;
  Loop& loop_;
  uint8_t rx_[GFD_MAX_FRAME];
  uint8_t rxLength_;
  uint8_t sum_;
  uint32_t frameStartMs_;
  uint32_t lastHostMs_;
  uint16_t silenceMs_;
  uint8_t onSilent_;
};

uint8_t checksum(const uint8_t* frame, uint8_t length);

}  // namespace gfd

#endif /* GFLOW_DEPLOYED_CORE_H */
