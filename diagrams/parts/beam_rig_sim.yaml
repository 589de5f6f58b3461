# yaml-language-server: $schema=../../schema/gflow-diagram.schema.json
gflow: 1
name: beam_rig_sim
description: >
  The simulation twin of beam_rig_nano.yaml: the same pwm_out (its twin: duty quantized to
  12 V / 255 and clipped to +-12 V), the paper's beam model 337.5/(s^2 + 8.1 s + 5994) from
  its rest position (1.0 mm on the calibration table), the Hall sensor's table and a 10-bit
  5 V ADC sampled every 10 ms as the Nano's analog read sees it (volts = counts * 5 / 1023),
  and the same calibration back to displacement, less the rest position. Ports u -> y.
blocks:
  u:      {type: inport, doc: "coil command, V"}
  pwm:    {type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.01,
           doc: "the driver as the rig's: duty quantization, clipping; y is the voltage applied"}
  plant:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0], doc: "Y(s)/V(s), eq. 11, mm"}
  at:     {type: bias, bias: 1.0, doc: "the rest position on the table, mm"}
  hall:   {type: hall_sensor, bits: 10, vref: 5.0, divisor: 1023, doc: "the KY-024 and the Nano's ADC"}
  sample: {type: zero_order_hold, sample_time: 0.01, doc: "the analog read, once a tick"}
  calib:  {type: hall_calibration, doc: "volts -> displacement on the table, mm"}
  rest:   {type: bias, bias: -1.0, doc: "deflection from the rest position"}
  y:      {type: outport, doc: "deflection, mm"}
wires:
  - u -> pwm
  - pwm -> plant
  - plant -> at
  - at -> hall
  - hall -> sample
  - sample -> calib
  - calib -> rest
  - rest -> y
