# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_pid_rig
description: >
  The paper's PID loop as it runs on the rig: the beam is the rig subsystem, whose simulation
  twin (parts/beam_rig_sim.yaml: PWM duty quantization on the MDD3A's two pins, the beam model,
  the Hall sensor's table and the Nano's 10-bit ADC read every 10 ms) is swapped for the real
  Nano under --target hardware (parts/beam_rig_nano.yaml). The PID samples at the rig's 10 ms,
  as the paper's LabVIEW loop did: at that rate the printed gains do not regulate the beam (the
  sampled loop is unstable; with +-12 V it becomes the bounded oscillation the paper describes
  as 'continuous oscillations and fluctuating actions', see docs/paper.md). Gains that do
  settle at 10 ms, found with `gflow sweep` over kp, ki, kd:
  `--set pid.kp=1 --set pid.ki=50 --set pid.kd=0.002`.
simulation:
  stop: 2.0
  solver: rk4
  step: 1.0e-3
  output_step: 1.0e-2
blocks:
  ref:   {type: step, final: 0.5, t_step: 0.1, doc: "deflection set point, mm"}
  err:   {type: sum, signs: "+-"}
  pid:   {type: pid, kp: 6.55, ki: 149.36, kd: 0.022, sample_time: 0.01, lower: -12.0, upper: 12.0}
  beam:  {type: subsystem, diagram: parts/beam_rig_sim.yaml,
          hardware: {type: subsystem, diagram: parts/beam_rig_nano.yaml}}
wires:
  - ref -> err.u1
  - beam.y -> err.u2
  - err -> pid
  - pid -> beam.u
log: [ref.y, beam.y, pid.y, beam/pwm.y]
units: {ref.y: mm, beam.y: mm, pid.y: V, beam/pwm.y: V}
devices:
  nano: {protocol: linx, port: /dev/ttyUSB0, baud: 115200}
