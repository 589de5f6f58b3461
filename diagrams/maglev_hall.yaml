# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_hall
description: >
  The PID loop closed through the Hall sensor, as on the rig: the beam's displacement about
  its operating point (1.0 mm) is sampled every 1 ms, turned into volts by the calibration
  table and a 10-bit 5 V ADC (hall_sensor), and back into millimetres by the inverse table
  (hall_calibration) before the error junction; the PID runs at the same 1 ms (backward-Euler
  integral, backward-difference derivative). The step moves the set point from 1.0 mm
  to 1.5 mm at t = 0.1 s, inside the +-12 V limit.
simulation:
  stop: 2.0
  solver: rk23
  rtol: 1.0e-6
  atol: 1.0e-9
  max_step: 1.0e-3
  output_step: 1.0e-3
blocks:
  ref:    {type: step, initial: 1.0, final: 1.5, t_step: 0.1, doc: "set point, mm"}
  err:    {type: sum, signs: "+-"}
  pid:    {type: pid, kp: 6.55, ki: 149.36, kd: 0.022, sample_time: 1.0e-3, doc: "sampled with the ADC"}
  sat:    {type: saturation, lower: -12.0, upper: 12.0}
  beam:   {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0], doc: "mm about the operating point"}
  y0:     {type: bias, bias: 1.0, doc: "operating point, mm"}
  sample: {type: zero_order_hold, sample_time: 1.0e-3, doc: "the ADC's sampling"}
  hall:   {type: hall_sensor, bits: 10, vref: 5.0}
  calib:  {type: hall_calibration}
wires:
  - ref -> err.u1
  - calib -> err.u2
  - err -> pid
  - pid -> sat
  - sat -> beam
  - beam -> y0
  - y0 -> sample
  - sample -> hall
  - hall -> calib
log: [ref.y, y0.y, hall.y, calib.y, sat.y]
units: {ref.y: mm, y0.y: mm, calib.y: mm, sat.y: V}
