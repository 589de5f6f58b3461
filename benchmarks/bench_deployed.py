"""The paper's PID on the simulated chip at 1 kHz (--target deployed) against gflow's continuous
simulation of the same gains, gflow's simulation of the deployed model (gflow.deploy.hostsim: the
same model.c, simavr's ADC, the PWM duties, the firmware's timing; sample by sample against the
chip's log), gflow's plain simulation of the deployed diagram (its twin) and the same gains through
LINX at 100 Hz (the loop on the host, --target hardware), all on the
simulated ATmega328P with the beam on its pins. Prints the step metrics, the tick's cycles and
the image's size; writes docs/deploy.png.

    python benchmarks/bench_deployed.py            # about 15 s (the chip runs unthrottled)

Needs the AVR toolchain and simavr (firmware/README.md).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "firmware" / "sim"))

import simnano  # noqa: E402

from gflow import api  # noqa: E402
from gflow.metrics import step_metrics  # noqa: E402

STOP = 2.0
DEPLOYED = REPO / "diagrams" / "maglev_pid_deployed.yaml"
ADC_LEAD_CYCLES = 28 * 64  # gflow_deployed starts the conversion this early (1664 + 128 cycles in Timer2 counts)


def cli(*argv) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "gflow.cli", *argv], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise SystemExit(f"gflow {' '.join(argv)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def read_csv(path: Path) -> dict[str, np.ndarray]:
    a = np.genfromtxt(path, delimiter=",", names=True)
    return {n: a[n] for n in a.dtype.names}


def deployed_run(tmp: Path):
    out = tmp / "d.csv"
    proc = cli("run", str(DEPLOYED), "--target", "deployed", "--device", "nano=sim?speed=0", "--stop", str(STOP),
               "--out", str(out))
    log = read_csv(out)
    return log, proc.stdout


def hostsim_run():
    """gflow's simulation of the deployed diagram (gflow.deploy.hostsim): the same model.c on the host,
    float32, simavr's truncating 10-bit ADC, the PWM duties, the firmware's timing."""
    from gflow.deploy.emit import deploy
    from gflow.deploy.hostsim import SIMULATED_CHIP, simulate
    return simulate(deploy(str(DEPLOYED)), STOP, adc="simavr", **SIMULATED_CHIP)


def sample_by_sample(log: dict, sim: dict) -> list[str]:
    """The chip's logged rows against hostsim's at the same ticks: the logged beam.y (the ADC's reading,
    decoded) and the simulated beam itself (the harness's sim.beam_y_mm against hostsim's y_mm)."""
    k = np.rint(log["t"] * 1000.0).astype(int)  # a row lost on the link is left out of both
    k = k[k < len(sim["t"])]
    rows = []
    for what, chip, host in (("logged beam.y (the ADC's reading)", log["beamy_mm"], sim["beam.y"]),
                             ("the beam (plant) itself", log["simbeam_y_mm"], sim["y_mm"]),
                             ("logged pid.y, V", log["pidy_V"], sim["pid.y"])):
        d = np.asarray(chip[: len(k)], dtype=float) - np.asarray(host, dtype=float)[k]
        same = np.mean(np.float32(chip[: len(k)]) == np.float32(np.asarray(host)[k])) * 100.0
        rows.append(f"  {what:36s} max |d| {np.max(np.abs(d)):.4f}  RMS {np.sqrt(np.mean(d ** 2)):.4f}  "
                    f"identical {same:5.1f} % of {len(k)} samples")
    return rows


def sample_to_actuation(report: str) -> str:
    """From the run's summary (the harness's WRITES line): the conversion's start to the duties written."""
    import re
    m = re.search(r"duties written min ([\d,]+) / mean ([\d,]+) / max ([\d,]+) cycles", report)
    if not m:
        return "sample to actuation: (the harness did not report the write)"
    lo, mean, hi = (int(g.replace(",", "")) + ADC_LEAD_CYCLES for g in m.groups())
    return (f"sample to actuation (the conversion's start, {ADC_LEAD_CYCLES:,} cycles before the tick, to the duties "
            f"written): min {lo / 16:.0f} / mean {mean / 16:.0f} / max {hi / 16:.0f} us")


def sampled_loop():
    """The textbook 1 kHz sampled loop, no quantization, no delay (python-control): the printed PID by
    Tustin (n 1e4, as maglev_pid.yaml), the beam by ZOH, closed; the step to 0.5 mm at 0.1 s."""
    import control
    s = control.tf("s")
    C = control.sample_system(6.55 + 149.36 / s + 0.022 * s / (1 + s / 1e4), 1e-3, method="tustin")
    P = control.sample_system(control.tf([337.5], [1.0, 8.1, 5994.0]), 1e-3, method="zoh")
    k = np.arange(int(round((STOP - 0.1) * 1000)) + 1)
    _, y = control.step_response(control.feedback(C * P, 1), k * 1e-3)
    t = np.concatenate([np.arange(100) * 1e-3, 0.1 + k * 1e-3])
    return t, np.concatenate([np.zeros(100), 0.5 * np.asarray(y).ravel()])


def twin_run(tmp: Path):
    """gflow's own simulation of the deployed diagram, its plant's output logged too."""
    text = DEPLOYED.read_text().replace("log: [ref.y, beam.y, pid.y, beam/pwm.y]",
                                        "log: [ref.y, beam.y, pid.y, beam/pwm.y, beam/plant.y]")
    path = DEPLOYED.parent / ".bench_deployed_twin.yaml"
    path.write_text(text)
    try:
        r = api.run(str(path), stop=STOP)
    finally:
        path.unlink()
    return r.t, r["beam/plant.y"]


def linx_run(tmp: Path):
    """The rig diagram (the PID at 10 ms on the host) through gflow's LINX firmware on the simulated
    chip: the beam as the host read it (beam.y, every 10 ms)."""
    simnano.build_firmware(("all", "sim"))
    with simnano.SimulatedNano(beam=True, pwm_csv=tmp / "linx_pwm.csv") as board:
        cli("run", str(REPO / "diagrams" / "maglev_pid_rig.yaml"), "--target", "hardware", "--device",
            f"nano={board.port}", "--stop", str(STOP), "--out", str(tmp / "linx.csv"))
    log = read_csv(tmp / "linx.csv")
    return log["t"], log["beamy_mm"]


def metrics(t, y, band):
    final = float(np.mean(y[t > STOP - 0.5]))
    return step_metrics(t, y, reference=np.where(t >= 0.1, 0.5, 0.0), final=final, band=band), final


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cont = api.run(str(REPO / "diagrams" / "maglev_pid.yaml"), stop=STOP, set={"ref.final": 0.5, "ref.t_step": 0.1})
        sim = hostsim_run()
        traces = {"continuous (maglev_pid.yaml, filtered PID)": (cont.t, cont["beam.y"]),
                  "gflow's simulation of the deployed model (hostsim)": (sim["t"], sim["y_mm"]),
                  "plain simulation of the deployed diagram (twin)": twin_run(tmp)}
        log, report = deployed_run(tmp)
        textbook = sampled_loop()
        t, measured = log["t"], log["beamy_mm"]
        traces["on the simulated chip, 1 kHz (--target deployed)"] = (t, log["simbeam_y_mm"])
        traces["through LINX at 100 Hz (--target hardware)"] = linx_run(tmp)
    print(report)
    print(sample_to_actuation(report))
    print("the chip's logged samples against gflow's simulation of the deployed model (hostsim), tick by tick:")
    print("\n".join(sample_by_sample(log, sim)))
    print(f"{'run':52s} {'final mm':>9s} {'overshoot':>10s} {'rise':>7s} {'settle 2 %':>11s} {'settle 5 %':>11s}"
          f" {'last 0.5 s: min..max':>22s}")
    for name, (tt, yy) in {**traces, "sampled loop, 1 kHz, ideal (python-control)": textbook}.items():
        last = yy[tt > STOP - 0.5]
        m2, final = metrics(tt, yy, 0.02)
        m5, _ = metrics(tt, yy, 0.05)
        print(f"{name:52s} {final:9.4f} {m2.overshoot:9.2f}% {m2.rise_time:7.3f} {m2.settling_time:11.3f} "
              f"{m5.settling_time:11.3f} {last.min():10.3f}..{last.max():.3f} mm")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (top, zoom) = plt.subplots(2, 1, figsize=(9, 7.5))
    linx = "through LINX at 100 Hz (--target hardware)"
    chip = "on the simulated chip, 1 kHz (--target deployed)"
    colors = dict(zip(traces, ("C0", "C1", "C4", "C2", "C3")))
    for name in (linx, chip):
        top.plot(*traces[name], label=name, lw=1.0, color=colors[name])
    top.set_ylim(-1.2, 2.2)
    top.set_title("The paper's PID (kp 6.55, ki 149.36, kd 0.022), a step to 0.5 mm at 0.1 s")
    for name, (tt, yy) in traces.items():
        if name != linx:
            zoom.plot(tt, yy, label=name, lw=1.2, color=colors[name])
    zoom.step(t, measured, where="post", lw=0.8, color="0.5", label="the chip's ADC reading (its logged beam.y)")
    zoom.set_xlim(0.1, 1.2)
    zoom.set_ylim(0.3, 0.56)
    zoom.set_xlabel("t, s")
    for ax in (top, zoom):
        ax.grid(True, alpha=0.4)
        ax.set_ylabel("beam deflection, mm")
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(REPO / "docs" / "deploy.png", dpi=90)
    print("plot -> docs/deploy.png")


if __name__ == "__main__":
    main()
