"""The LINX protocol's constants, as the firmware's linx_protocol.h has them: framing, commands, statuses, names."""

# --- framing (shared/LINX.md "Frames") -------------------------------------------------------
SOF = 0xFF                  # start of every frame, both directions
MAX_FRAME = 64              # the Nano listener's buffer: no frame may be longer
MIN_COMMAND_SIZE = 7        # SOF, size, packet(2), command(2), checksum
MIN_RESPONSE_SIZE = 6       # SOF, size, packet(2), status, checksum
MAX_COMMAND_ARGS = MAX_FRAME - MIN_COMMAND_SIZE
MAX_RESPONSE_DATA = MAX_FRAME - MIN_RESPONSE_SIZE
BITS_PER_BYTE_8N1 = 10      # start + 8 data + stop bits on the wire
PARTIAL_FRAME_TIMEOUT_S = 0.100   # firmware drops a frame whose rest does not come within this
SET_BAUD_DELAY_S = 1.0            # firmware waits this long after switching before answering
DEFAULT_BAUD = 9600               # every LINX serial listener starts (and restarts) here

# --- commands ---------------------------------------------------------------------------------
CMD_SYNC = 0x0000
CMD_GET_DEVICE_ID = 0x0003
CMD_GET_API_VERSION = 0x0004
CMD_GET_MAX_BAUD = 0x0005
CMD_SET_BAUD = 0x0006
CMD_GET_DIO_CHANNELS = 0x0008
CMD_GET_AI_CHANNELS = 0x0009
CMD_GET_AO_CHANNELS = 0x000A
CMD_GET_PWM_CHANNELS = 0x000B
CMD_GET_QE_CHANNELS = 0x000C
CMD_GET_UART_CHANNELS = 0x000D
CMD_GET_I2C_CHANNELS = 0x000E
CMD_GET_SPI_CHANNELS = 0x000F
CMD_GET_CAN_CHANNELS = 0x0010
CMD_DISCONNECT = 0x0011
CMD_GET_DEVICE_NAME = 0x0024
CMD_DIGITAL_WRITE = 0x0041
CMD_DIGITAL_READ = 0x0042
CMD_GET_AI_REFERENCE = 0x0061
CMD_ANALOG_READ = 0x0064
CMD_ANALOG_WRITE = 0x0065        # not implemented on the Nano: status 1
CMD_PWM_OPEN = 0x0080            # not implemented on the Nano: status 1
CMD_PWM_SET_MODE = 0x0081        # not implemented on the Nano: status 1
CMD_PWM_SET_FREQUENCY = 0x0082   # not implemented on the Nano: status 1
CMD_PWM_SET_DUTY = 0x0083
CMD_CUSTOM_FIRST = 0xFC00
CMD_GFLOW_EXCHANGE = 0xFC00      # gflow: set PWM duties, then read analog channels, one frame

# --- which firmware a board runs (its answer to get device name) ------------------------------
# Stock LINX on a Nano answers STOCK_NANO_NAME; gflow's firmware (firmware/) appends
# "(gflow N)". Stock LINX dispatches every command >= 0xFC00 through a table it never fills: an
# unregistered custom command jumps through a null pointer and restarts the sketch, with no
# answer. So 0xFC00 goes only to a board whose name announces gflow's firmware.
STOCK_NANO_NAME = "Arduino Nano 328"
GFLOW_FIRMWARE_VERSION = 1
GFLOW_NANO_NAME = f"{STOCK_NANO_NAME} (gflow {GFLOW_FIRMWARE_VERSION})"


# Channel-list commands by the kind names the client accepts.
CHANNEL_LIST_COMMANDS = {
    "dio": CMD_GET_DIO_CHANNELS, "ai": CMD_GET_AI_CHANNELS, "ao": CMD_GET_AO_CHANNELS,
    "pwm": CMD_GET_PWM_CHANNELS, "qe": CMD_GET_QE_CHANNELS, "uart": CMD_GET_UART_CHANNELS,
    "i2c": CMD_GET_I2C_CHANNELS, "spi": CMD_GET_SPI_CHANNELS, "can": CMD_GET_CAN_CHANNELS,
}

COMMAND_NAMES = {
    CMD_SYNC: "sync", CMD_GET_DEVICE_ID: "get device id", CMD_GET_API_VERSION: "get API version",
    CMD_GET_MAX_BAUD: "get max baud", CMD_SET_BAUD: "set baud",
    **{cmd: f"get {kind.upper()} channels" for kind, cmd in CHANNEL_LIST_COMMANDS.items()},
    CMD_DISCONNECT: "disconnect", CMD_GET_DEVICE_NAME: "get device name",
    CMD_DIGITAL_WRITE: "digital write", CMD_DIGITAL_READ: "digital read",
    CMD_GET_AI_REFERENCE: "get AI reference", CMD_ANALOG_READ: "analog read",
    CMD_ANALOG_WRITE: "analog write", CMD_PWM_OPEN: "PWM open", CMD_PWM_SET_MODE: "PWM set mode",
    CMD_PWM_SET_FREQUENCY: "PWM set frequency", CMD_PWM_SET_DUTY: "PWM set duty",
    CMD_GFLOW_EXCHANGE: "gflow exchange (set PWM, read AI)",
}

# --- statuses ---------------------------------------------------------------------------------
STATUS_OK = 0
STATUS_NOT_SUPPORTED = 1
STATUS_RESEND = 2
STATUS_UNKNOWN_ERROR = 3
STATUS_DIGITAL_PIN_MISSING = 128
STATUS_AI_REF_MODE_ERROR = 129
STATUS_AI_REF_VALUE_ERROR = 130

STATUS_NAMES = {
    STATUS_OK: "OK", STATUS_NOT_SUPPORTED: "function not supported",
    STATUS_RESEND: "request resend", STATUS_UNKNOWN_ERROR: "unknown error",
    STATUS_DIGITAL_PIN_MISSING: "digital pin does not exist",
    STATUS_AI_REF_MODE_ERROR: "analog reference mode error",
    STATUS_AI_REF_VALUE_ERROR: "analog reference value error",
}

AI_RESOLUTION_BITS = 10      # the Nano's ADC; the analog read response carries it

# Stable E41x codes for malformed frames (E400 family: hardware).
E_BAD_START = "E411"
E_BAD_SIZE = "E412"
E_OVERSIZE = "E413"
E_CHECKSUM = "E414"
E_PACKET = "E415"
E_PAYLOAD = "E416"
