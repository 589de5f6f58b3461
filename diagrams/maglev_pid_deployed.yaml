# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_pid_deployed
description: >
  The paper's PID loop (kp 6.55, ki 149.36, kd 0.022, +-12 V) run on the Nano itself at 1 kHz
  (--target deployed): the reference, the error, the PID and the rig's calibration are compiled
  into the board's firmware and ticked from its timer; the host starts it, tunes it and logs
  it. At 1 ms the printed gains regulate the beam, where through LINX at 10 ms they oscillate
  (maglev_pid_rig.yaml, docs/deploy.md). The PID samples every 1 ms (its derivative a backward
  difference, as gflow's sampled PID); the beam is the rig at 1 ms, whose simulation twin
  (parts/beam_rig_sim_1khz.yaml) a plain `gflow run` uses. On the simulated chip:
  `gflow run diagrams/maglev_pid_deployed.yaml --target deployed --device nano=sim --stop 2 --out d.csv`.
simulation:
  stop: 2.0
  solver: rk4
  step: 1.0e-4
  output_step: 1.0e-3
blocks:
  ref:   {type: step, final: 0.5, t_step: 0.1, doc: "deflection set point, mm"}
  err:   {type: sum, signs: "+-"}
  pid:   {type: pid, kp: 6.55, ki: 149.36, kd: 0.022, sample_time: 0.001, lower: -12.0, upper: 12.0}
  beam:  {type: subsystem, diagram: parts/beam_rig_sim_1khz.yaml,
          hardware: {type: subsystem, diagram: parts/beam_rig_nano_1khz.yaml}}
wires:
  - ref -> err.u1
  - beam.y -> err.u2
  - err -> pid
  - pid -> beam.u
log: [ref.y, beam.y, pid.y, beam/pwm.y]
units: {ref.y: mm, beam.y: mm, pid.y: V, beam/pwm.y: V}
devices:
  nano: {protocol: linx, port: /dev/ttyUSB0, baud: 115200, on_host_silent: stop, host_timeout: 0.5,
         doc: "--target deployed: the board stops, every output 0, when the host is silent for 0.5 s"}
