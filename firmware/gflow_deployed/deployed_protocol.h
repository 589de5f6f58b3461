/*
 * deployed_protocol.h - the wire of gflow's deployed image: LINX framing (the LINX numbers
 * below are those of gflow_linx/linx_protocol.h; the host test checks they agree) and the
 * commands that start, stop, tune and watch a model running on the board. firmware/README.md
 * ("The deployed image") documents every frame.
 *
 * Plain C preprocessor constants, for C and C++ on the AVR and on the host.
 */
#ifndef GFLOW_DEPLOYED_PROTOCOL_H
#define GFLOW_DEPLOYED_PROTOCOL_H

/* ---- LINX framing --------------------------------------------------------------------
 * Command:  FF size pktHi pktLo cmdHi cmdLo args... checksum
 * Response: FF size pktHi pktLo status data... checksum */
#define GFD_SOF 0xFF
#define GFD_MAX_FRAME 64
#define GFD_CMD_OVERHEAD 7
#define GFD_RESP_OVERHEAD 6
#define GFD_MAX_ARGS (GFD_MAX_FRAME - GFD_CMD_OVERHEAD)
#define GFD_FRAME_TIMEOUT_MS 100

/* The link runs at one rate from reset: 500000 baud 8N1, exact at 16 MHz with U2X
 * (UBRR0 = 3). 50,000 bytes/s: a row of 4 floats (26 bytes a frame) at 1 kHz is 52 % of it. */
#define GFD_BAUD 500000UL

/* ---- Standard LINX commands it answers ------------------------------------------------ */
#define GFD_CMD_SYNC 0x0000
#define GFD_CMD_GET_DEVICE_ID 0x0003
#define GFD_CMD_GET_API_VERSION 0x0004
#define GFD_CMD_GET_MAX_BAUD 0x0005
#define GFD_CMD_DISCONNECT 0x0011       /* here: stop, every output 0 */
#define GFD_CMD_GET_DEVICE_NAME 0x0024

#define GFD_DEVICE_FAMILY 0x02          /* Arduino */
#define GFD_DEVICE_ID 0x05              /* Nano */
#define GFD_API_MAJOR 3
#define GFD_API_MINOR 0
#define GFD_API_SUBMINOR 0
#define GFD_FIRMWARE_VERSION 1
/* followed by the model id, 8 hex digits, and ")" */
#define GFD_DEVICE_NAME_PREFIX "Arduino Nano 328 (gflow deployed 1 "

/* ---- gflow deployed commands (0xFC10..; gflow_linx's 0xFC00 is not here) -------------- */
#define GFD_CMD_MODEL_INFO 0xFC10       /* -> u32 rate, n_adc, n_pwm, n_param, n_log, u32 id, adc[], pwm[] */
#define GFD_CMD_START 0xFC11            /* u16 decimation, u16 silence_ms, u8 on_silent */
#define GFD_CMD_STOP 0xFC12             /* -> u32 ticks */
#define GFD_CMD_SET_PARAMS 0xFC13       /* n x (u8 slot, f32) */
#define GFD_CMD_STATUS 0xFC14           /* -> the status block below */
#define GFD_CMD_GET_PARAMS 0xFC15       /* u8 first, u8 count -> count x f32 */
#define GFD_CMD_STALL 0xFC1F            /* hang the main loop: the watchdog's test */

/* Multi-byte fields of the gflow commands and of the stream are little-endian (the AVR's
 * order; LINX's own fields stay big-endian). */

/* ---- Status codes ---------------------------------------------------------------------- */
#define GFD_OK 0x00
#define GFD_UNSUPPORTED 0x01
#define GFD_BAD_ARGS 0x03
#define GFD_RUNNING 0x40                /* start while running */
#define GFD_PIN_REFUSED 0x41            /* a PWM pin of Timer2 (D3, D11) or no PWM pin */
#define GFD_RATE_REFUSED 0x42           /* GF_RATE_HZ not made exactly by Timer2 */

/* ---- The loop's state (status byte 0) -------------------------------------------------- */
#define GFD_STATE_IDLE 0                /* since reset, outputs 0 */
#define GFD_STATE_RUNNING 1
#define GFD_STATE_STOPPED_HOST 2        /* stop or disconnect command */
#define GFD_STATE_STOPPED_SILENT 3      /* the host was silent past silence_ms, on_silent = stop */

#define GFD_ON_SILENT_KEEP 0
#define GFD_ON_SILENT_STOP 1

/* ---- The stream ------------------------------------------------------------------------
 * While running, every `decimation`-th tick sends one unsolicited frame:
 *   FF size 00 00 00 tick(u32) log[0..n_log-1](f32) checksum
 * Packet number 0 marks it: a host never sends packet 0. */
#define GFD_STREAM_PACKET 0x0000
#define GFD_MAX_LOG ((GFD_MAX_FRAME - GFD_RESP_OVERHEAD - 4) / 4)   /* 13 floats */

/* status data: state, reset flags (MCUSR at boot), ticks u32, overruns u16, max tick cycles
 * u16, last tick cycles u16, rows dropped u16, late ADC u16, decimation u16 */
#define GFD_STATUS_BYTES 18

#endif /* GFLOW_DEPLOYED_PROTOCOL_H */
