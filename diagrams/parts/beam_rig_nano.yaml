# yaml-language-server: $schema=../../schema/gflow-diagram.schema.json
gflow: 1
name: beam_rig_nano
description: >
  The seed paper's rig on an Arduino Nano speaking LINX: the coil command u (volts) drives a
  Cytron MDD3A in dual-PWM mode, D9 forward and D10 backward, from a 12 V supply; the KY-024
  Hall sensor on A0 is read in volts and turned into displacement by the paper's calibration
  table, less the beam's rest position, so y is the deflection the model's y is. Every 10 ms,
  read, compute, write (actuation: same_tick). The same ports as beam_rig_sim.yaml, its
  simulation twin: u -> y.
blocks:
  u:     {type: inport, doc: "coil command, V"}
  pwm:   {type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.01,
          doc: "MDD3A: A = D9 forward, B = D10 backward; y is the voltage applied"}
  adc:   {type: analog_in, device: nano, channels: [0], divisor: 1023, sample_time: 0.01,
          doc: "the Hall sensor on A0, volts"}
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
