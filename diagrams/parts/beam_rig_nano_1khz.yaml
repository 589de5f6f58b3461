# yaml-language-server: $schema=../../schema/gflow-diagram.schema.json
gflow: 1
name: beam_rig_nano_1khz
description: >
  The seed paper's rig on an Arduino Nano, read and driven every 1 ms: as beam_rig_nano.yaml
  (the coil command u in volts to a Cytron MDD3A in dual-PWM mode, D9 forward and D10
  backward, 12 V supply; the KY-024 Hall sensor on A0 turned into displacement by the paper's
  calibration table, less the beam's rest position), at the rate of a loop that runs on the
  board (--target deployed). The ADC truncates (the ATmega's: count = floor(V * 1024 / Vref);
  simavr's floor(mV * 1023 / Vref)), so analog_in decodes a count as the middle of its step
  (decode: mid): counts * 5 / 1023 would read the Hall volts half a count low on average, 12 um
  on the table's flat segment near 1.5 mm. Ports u -> y, as its twin beam_rig_sim_1khz.yaml.
blocks:
  u:     {type: inport, doc: "coil command, V"}
  pwm:   {type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.001,
          doc: "MDD3A: A = D9 forward, B = D10 backward; y is the voltage applied"}
  adc:   {type: analog_in, device: nano, channels: [0], divisor: 1023, decode: mid, sample_time: 0.001,
          doc: "the Hall sensor on A0, volts: the ATmega's ADC truncates, so a count is read as the middle of its step"}
  calib: {type: hall_calibration, doc: "volts -> displacement on the table, mm"}
  rest:  {type: bias, bias: -1.0, doc: "the beam's rest position on the table (1.0 mm): y is the deflection from it"}
  y:     {type: outport, doc: "deflection, mm"}
wires:
  - u -> pwm
  - adc -> calib
  - calib -> rest
  - rest -> y
devices:
  nano: {protocol: linx, port: /dev/ttyUSB0, baud: 115200}
