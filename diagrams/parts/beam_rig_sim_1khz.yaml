# yaml-language-server: $schema=../../schema/gflow-diagram.schema.json
gflow: 1
name: beam_rig_sim_1khz
description: >
  The simulation twin of beam_rig_nano_1khz.yaml, as beam_rig_sim.yaml at 1 ms: the MDD3A's
  duty quantization (12 V / 255) and clipping, the paper's beam 337.5/(s^2 + 8.1 s + 5994)
  from its rest position (1.0 mm on the calibration table), the Hall sensor's table and a
  10-bit 5 V ADC sampled every 1 ms that truncates as the ATmega's does, count = floor(V / q)
  with q = 5 / 1023 V, read as beam_rig_nano_1khz.yaml's analog_in (decode: mid) reads it, at the
  middle of the count's step, (count + 0.5) q: written q round((V - q/2) / q) + q/2 (the Hall
  volts stay inside 0.93 .. 2.51 V, so the ADC's 0 .. 1023 clip never acts), the calibration back
  to displacement, less the rest position. Ports u -> y.
blocks:
  u:      {type: inport, doc: "coil command, V"}
  pwm:    {type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.001,
           doc: "the driver as the rig's: duty quantization, clipping; y is the voltage applied"}
  plant:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0], doc: "Y(s)/V(s), eq. 11, mm"}
  at:     {type: bias, bias: 1.0, doc: "the rest position on the table, mm"}
  hall:   {type: hall_sensor, doc: "the KY-024: displacement to volts on the table"}
  sample: {type: zero_order_hold, sample_time: 0.001, doc: "the analog read, once a tick"}
  low:    {type: bias, bias: -0.0024437927663734115, doc: "- q/2 (q = 5 / 1023 V a count)"}
  adc:    {type: quantizer, interval: 0.004887585532746823, doc: "the count: floor(V / q) q, as round((V - q/2) / q) q"}
  mid:    {type: bias, bias: 0.0024437927663734115, doc: "+ q/2: the middle of the count's step (decode: mid)"}
  calib:  {type: hall_calibration, doc: "volts -> displacement on the table, mm"}
  rest:   {type: bias, bias: -1.0, doc: "deflection from the rest position"}
  y:      {type: outport, doc: "deflection, mm"}
wires:
  - u -> pwm
  - pwm -> plant
  - plant -> at
  - at -> hall
  - hall -> sample
  - sample -> low
  - low -> adc
  - adc -> mid
  - mid -> calib
  - calib -> rest
  - rest -> y
