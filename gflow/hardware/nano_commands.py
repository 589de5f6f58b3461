"""What a LINX Nano answers: its identity and channel lists, and the commands that act on its pins and ADC."""

from __future__ import annotations

from gflow.hardware import linx

# What a Nano 328 with LINX firmware reports (shared/LINX.md, LinxArduinoNano328.cpp).
DEVICE_FAMILY = 0x02
DEVICE_ID = 0x05
API_VERSION = (3, 0, 0)
DEVICE_NAME = linx.STOCK_NANO_NAME.encode() + b"\0"
FIRMWARES = ("stock", "gflow")
DEVICE_NAMES = {"stock": DEVICE_NAME, "gflow": linx.GFLOW_NANO_NAME.encode() + b"\0"}
AI_REFERENCE_UV = 5_000_000
MAX_BAUD = 115200
SUPPORTED_BAUDS = (300, 600, 1200, 2400, 4800, 9600, 14400, 19200, 28800, 31250, 38400, 57600, 115200)
CHANNELS = {
    "dio": tuple(range(14)), "ai": tuple(range(8)), "ao": (), "pwm": (3, 5, 6, 9, 10, 11),
    "qe": (), "uart": (0,), "i2c": (0,), "spi": (0,), "can": (),
}
ADC_CONVERSION_S = 104e-6       # one 10-bit conversion at the Arduino core's ADC clock
HISTORY_LIMIT = 100_000
MAX_AI_PER_FRAME = 45           # the most 10-bit values an answer of at most 64 bytes holds

# Commands whose answer is always the same: status 0 and these data bytes.
FIXED_ANSWERS = {
    linx.CMD_SYNC: b"",
    linx.CMD_GET_DEVICE_ID: bytes((DEVICE_FAMILY, DEVICE_ID)),
    linx.CMD_GET_API_VERSION: bytes(API_VERSION),
    linx.CMD_GET_MAX_BAUD: linx.encode_u32(MAX_BAUD),
    linx.CMD_DISCONNECT: b"",
    linx.CMD_GET_AI_REFERENCE: linx.encode_u32(AI_REFERENCE_UV),
    **{cmd: bytes(CHANNELS[kind]) for kind, cmd in linx.CHANNEL_LIST_COMMANDS.items()},
}


class NanoCommands:
    """The command handlers of the virtual Nano, as gflow's firmware checks and applies them.

    Each takes (argument bytes, board time) and returns (status, data, busy seconds). They act
    on the board's state, which VirtualNano owns: plant, last_pwm, pwm_history, digital_out,
    digital_history, faults, baud, adc_conversion_s, t0.
    """

    def _set_baud(self, args: bytes, t: float):
        if len(args) != 4:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        target = int.from_bytes(args, "big")
        self.baud = max([b for b in SUPPORTED_BAUDS if b <= target] or [SUPPORTED_BAUDS[0]])
        return linx.STATUS_OK, b"", linx.SET_BAUD_DELAY_S

    def _record_pwm(self, pins, duties, t: float) -> None:
        frame = dict(zip(pins, duties))
        self.last_pwm.update(frame)
        if len(self.pwm_history) < HISTORY_LIMIT:
            self.pwm_history.append((t - self.t0, frame))

    @staticmethod
    def _check_pins(ai=(), pwm=()) -> int:
        """As gflow's firmware: every argument checked before anything is touched."""
        if len(ai) > MAX_AI_PER_FRAME:
            return linx.STATUS_UNKNOWN_ERROR
        if any(c not in CHANNELS["ai"] for c in ai) or any(p not in CHANNELS["pwm"] for p in pwm):
            return linx.STATUS_DIGITAL_PIN_MISSING
        return linx.STATUS_OK

    def _pwm_set(self, args: bytes, t: float):
        if self.faults.refuse_pwm:
            return self.faults.refuse_pwm, b"", 0.0
        try:
            pins, duties = linx.decode_pwm_duty(args)
        except ValueError:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        status = self._check_pins(pwm=pins)
        if status == linx.STATUS_OK:
            self._record_pwm(pins, duties, t)
        return status, b"", 0.0

    def _digital_write(self, args: bytes, t: float):
        try:
            pins, values = linx.decode_digital_write(args)
        except ValueError:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        if any(p not in CHANNELS["dio"] for p in pins):
            return linx.STATUS_DIGITAL_PIN_MISSING, b"", 0.0
        frame = dict(zip(pins, values))
        self.digital_out.update(frame)
        for pin, level in frame.items():
            if pin in self.last_pwm:    # digitalWrite ends PWM on the pin: it is a plain level now
                self.last_pwm[pin] = 255 if level else 0
        if len(self.digital_history) < HISTORY_LIMIT:
            self.digital_history.append((t - self.t0, frame))
        return linx.STATUS_OK, b"", 0.0

    def _digital_read(self, args: bytes, t: float):
        if any(p not in CHANNELS["dio"] for p in args):
            return linx.STATUS_DIGITAL_PIN_MISSING, b"", 0.0
        # LINX makes each pin an input before reading it: the plant drives the level.
        return linx.STATUS_OK, linx.pack_bits_msb_first([self.plant.digital_level(p) for p in args]), 0.0

    def _read_ai(self, channels, t: float):
        counts = [self.plant.analog_counts(c) for c in channels]
        return linx.encode_analog_values(counts), len(channels) * self.adc_conversion_s

    def _analog_read(self, args: bytes, t: float):
        status = self._check_pins(ai=args)
        if status != linx.STATUS_OK:
            return status, b"", 0.0
        data, busy = self._read_ai(args, t)
        return linx.STATUS_OK, data, busy

    def _exchange(self, args: bytes, t: float):
        try:
            channels, pins, duties = linx.decode_exchange(args)
        except ValueError:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        status = self._check_pins(ai=channels, pwm=pins)
        if status != linx.STATUS_OK:
            return status, b"", 0.0
        if pins:
            self._record_pwm(pins, duties, t)
        data, busy = self._read_ai(channels, t)
        return linx.STATUS_OK, data, busy
