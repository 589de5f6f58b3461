"""The controller on the chip (issue 15): a diagram's hardware variant compiled to float32 C,
built into gflow's firmware for the ATmega328P and run from a timer at the diagram's rate, the
host as its front panel."""
