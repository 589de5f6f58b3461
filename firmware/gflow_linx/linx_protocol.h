/*
 * linx_protocol.h - every constant of the LINX serial protocol subset that gflow's Nano
 * firmware speaks: framing, command numbers, status codes, the Nano's identity and limits.
 *
 * This is the one place these numbers live (shared/LINX.md is the reference they were
 * checked against). Plain C preprocessor constants so that C and C++ code, on the AVR and on
 * the host, can include it.
 */
#ifndef GFLOW_LINX_PROTOCOL_H
#define GFLOW_LINX_PROTOCOL_H

/* ---- Framing ---------------------------------------------------------------------------
 * Command:  FF size pktHi pktLo cmdHi cmdLo args... checksum
 * Response: FF size pktHi pktLo status data... checksum
 * size counts the whole frame; checksum = sum of all preceding bytes mod 256. */
#define LINX_SOF 0xFF
#define LINX_MAX_FRAME 64             /* the Nano's listener buffer: no frame is longer */
#define LINX_CMD_HEADER 6             /* SOF, size, packet number (2), command (2) */
#define LINX_CMD_OVERHEAD 7           /* header + checksum: the smallest command frame */
#define LINX_RESP_OVERHEAD 6          /* SOF, size, packet number (2), status, checksum */
#define LINX_MAX_ARGS (LINX_MAX_FRAME - LINX_CMD_OVERHEAD)        /* 57 */
#define LINX_MAX_RESP_DATA (LINX_MAX_FRAME - LINX_RESP_OVERHEAD)  /* 58 */

/* A partial frame older than this is dropped (LINX: 100 polls of 1 ms). */
#define LINX_FRAME_TIMEOUT_MS 100

/* ---- Baud rates ------------------------------------------------------------------------ */
#define LINX_DEFAULT_BAUD 9600UL      /* at power-up and after disconnect */
#define LINX_MAX_BAUD 115200UL        /* answered by get-max-baud */
/* After set-baud the device switches its UART, waits this long, then answers at the new rate
 * (stock LINX waits 1000 ms; kept identical so clients written for stock LINX work). */
#define LINX_SET_BAUD_DELAY_MS 1000

/* ---- Commands (big-endian u16 on the wire) ------------------------------------------- */
#define LINX_CMD_SYNC 0x0000
#define LINX_CMD_GET_DEVICE_ID 0x0003
#define LINX_CMD_GET_API_VERSION 0x0004
#define LINX_CMD_GET_MAX_BAUD 0x0005
#define LINX_CMD_SET_BAUD 0x0006
#define LINX_CMD_GET_DIO_CHANS 0x0008
#define LINX_CMD_GET_AI_CHANS 0x0009
#define LINX_CMD_GET_AO_CHANS 0x000A
#define LINX_CMD_GET_PWM_CHANS 0x000B
#define LINX_CMD_GET_QE_CHANS 0x000C
#define LINX_CMD_GET_UART_CHANS 0x000D
#define LINX_CMD_GET_I2C_CHANS 0x000E
#define LINX_CMD_GET_SPI_CHANS 0x000F
#define LINX_CMD_GET_CAN_CHANS 0x0010
#define LINX_CMD_DISCONNECT 0x0011
#define LINX_CMD_GET_DEVICE_NAME 0x0024
#define LINX_CMD_DIGITAL_WRITE 0x0041
#define LINX_CMD_DIGITAL_READ 0x0042
#define LINX_CMD_GET_AI_REF 0x0061
#define LINX_CMD_ANALOG_READ 0x0064
#define LINX_CMD_ANALOG_WRITE 0x0065  /* not on the Nano: status 1 */
#define LINX_CMD_PWM_OPEN 0x0080      /* not on the Nano: status 1 */
#define LINX_CMD_PWM_SET_MODE 0x0081  /* not on the Nano: status 1 */
#define LINX_CMD_PWM_SET_FREQ 0x0082  /* not on the Nano: status 1 */
#define LINX_CMD_PWM_SET_DUTY 0x0083
#define LINX_CMD_CUSTOM_FIRST 0xFC00

/* gflow's custom command: set PWM duties, then read analog channels, in one frame.
 *   args: n_ai, ai_channel[n_ai], n_pwm, pwm_pin[n_pwm], duty[n_pwm]
 *   data: exactly as LINX_CMD_ANALOG_READ (resolution byte, 10-bit little-endian stream) */
#define GFLOW_CMD_SET_PWM_READ_AI 0xFC00

/* ---- Status byte --------------------------------------------------------------------- */
#define LINX_STATUS_OK 0
#define LINX_STATUS_NOT_SUPPORTED 1
#define LINX_STATUS_REQUEST_RESEND 2
/* LINX's catch-all; gflow's firmware also answers it for arguments that contradict the
 * frame size (a count that does not match the bytes present, a response that would not
 * fit in 64 bytes). Stock LINX reads past such frames; this firmware refuses them. */
#define LINX_STATUS_UNKNOWN_ERROR 3
/* LINX's "digital pin does not exist"; gflow's firmware answers it for any pin or channel
 * that is not in the Nano's lists below (digital, analog or PWM), before touching any pin. */
#define LINX_STATUS_PIN_DOES_NOT_EXIST 128

/* ---- The Nano (ATmega328P) as LINX describes it -------------------------------------- */
#define LINX_DEVICE_FAMILY 0x02       /* Arduino */
#define LINX_DEVICE_ID 0x05           /* Nano */
#define LINX_API_MAJOR 3
#define LINX_API_MINOR 0
#define LINX_API_SUBMINOR 0
/* The device name says which firmware this is: stock LINX answers "Arduino Nano 328"; gflow's
 * appends "(gflow N)", N = GFLOW_FIRMWARE_VERSION. A host sends gflow's custom command only to a
 * board whose name says so: stock LINX crashes on a custom command it has not registered. */
#define GFLOW_FIRMWARE_VERSION 1
#define LINX_DEVICE_NAME "Arduino Nano 328 (gflow 1)"  /* sent with its trailing NUL: 27 bytes */
#define LINX_AI_REF_UV 5000000UL      /* default reference: AVcc = 5 V */
#define LINX_AI_RESOLUTION_BITS 10
#define LINX_NUM_DIO 14               /* digital channels 0..13 */
#define LINX_NUM_AI 8                 /* analog channels 0..7 (A0..A7) */
#define LINX_PWM_CHANNELS {3, 5, 6, 9, 10, 11}
#define LINX_NUM_PWM 6
/* UART, I2C and SPI each report the single channel 0; AO, QE and CAN report none. */

/* Baud rates set-baud can choose from: the fastest one not above the request (LINX). */
#define LINX_UART_SPEEDS \
  {300UL, 600UL, 1200UL, 2400UL, 4800UL, 9600UL, 14400UL, 19200UL, 28800UL, 31250UL, \
   38400UL, 57600UL, 115200UL}
#define LINX_NUM_UART_SPEEDS 13

/* The most analog channels one response can carry: 7 + ceil(10 n / 8) <= 64. */
#define LINX_MAX_AI_PER_FRAME 45

#endif /* GFLOW_LINX_PROTOCOL_H */
