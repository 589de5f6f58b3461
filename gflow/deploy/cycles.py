"""An estimate of the tick's cost on the ATmega328P, counted from the statements it runs.

Each kernel statement's operations are counted from its parsed form (gflow.codegen.form): float
additions, multiplications, divisions, comparisons, calls, conversions; each is charged the
cycles avr-libc's float routines take (COSTS: estimates of avr-libc's fplib, each the slower
side of its range, so the estimate bounds the tick from above). The tick fits when the model's
cycles plus the firmware's own (FIRMWARE) stay below UTILIZATION of the period, the rest left to
the serial link. Measured against gflow_deployed on simavr (the harness's tick marks, ~2,000
ticks at 1 kHz, a 2 s run): diagrams/maglev_pid_deployed.yaml (a sampled PID with limits, the
Hall table) min 4,812, mean 5,155, max 6,757 cycles (the max with the interrupts that land in a
tick), estimated 6,446; the continuous maglev PID discretized by tustin, min 4,217, mean 4,340,
max 5,652, estimated 5,526. to_write estimates the cycles to the duties' write the same way:
3,374 and 3,264 against 2,687 and 2,387 measured (means; min 2,472 and 2,333).
Flash and RAM are estimated the same way (FLASH_PER_OP bytes of code per operation, the float
routines once, four bytes per float).
"""

from __future__ import annotations

import ast
import math
from collections import Counter
from dataclasses import dataclass

from ..codegen.form import INTERP, parse

F_CPU = 16_000_000  # the Nano's clock, Hz
UTILIZATION = 0.7   # the share of a period the tick may take
COSTS = {           # cycles per operation, avr-libc (call, arguments in registers, return)
    "add": 110, "mul": 160, "div": 490, "cmp": 60, "select": 6, "neg": 6, "abs": 10, "floor": 110,
    "sin": 1700, "cos": 1700, "convert": 80, "load": 8, "store": 8,
}
# gflow_deployed's own share of a tick: the interrupt, a channel's stored count (the conversion runs
# in the ADC before the tick), a duty into Timer1's compare register (D9, D10) or by analogWrite
# (D5, D6: Timer0's), a logged value into the row
FIRMWARE = {"interrupt": 150, "adc_channel": 60, "pwm_compare": 12, "pwm_analogwrite": 160, "log_value": 12}
COMPARE_PINS = (9, 10)
LIBM_FLASH = {"add": 420, "mul": 300, "div": 320, "cmp": 110, "floor": 160, "sin": 900, "cos": 900,
              "convert": 260}
FLASH_PER_OP = 22   # bytes: loading two floats into registers, the call, storing the result
FLASH_FIXED = 400   # gf_reset, gf_output's and gf_update's frames (gf_tick: two calls), the tables' loops
RAM_FIXED = 8       # the tick count and padding
STACK_PER_LOCAL = 4


@dataclass
class Estimate:
    """Operations counted, cycles, and the sizes in bytes."""

    ops: Counter
    model_cycles: int
    firmware_cycles: int
    flash_bytes: int
    ram_bytes: int

    @property
    def cycles(self) -> int:
        return self.model_cycles + self.firmware_cycles

    def fits(self, rate_hz: float) -> bool:
        return self.cycles <= UTILIZATION * F_CPU / rate_hz

    def describe(self, rate_hz: float) -> str:
        period = F_CPU / rate_hz
        return (f"about {self.cycles} cycles a tick (the model {self.model_cycles}, the firmware "
                f"{self.firmware_cycles}) of {period:.0f} at {rate_hz:g} Hz on a 16 MHz ATmega328P "
                f"({100 * self.cycles / period:.0f} %, at most {100 * UTILIZATION:.0f} %)")


def _count(node: ast.AST, ops: Counter) -> None:
    if isinstance(node, ast.BinOp):
        ops[{ast.Add: "add", ast.Sub: "add", ast.Mult: "mul", ast.Div: "div"}[type(node.op)]] += 1
    elif isinstance(node, ast.Compare):
        ops["cmp"] += 1
    elif isinstance(node, ast.IfExp):
        ops["select"] += 1
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        ops["neg"] += 1
    elif isinstance(node, (ast.Name, ast.Subscript)):
        ops["load"] += 1
    elif isinstance(node, ast.Call):
        name = node.func.id
        if name == INTERP:  # gf_interp_at: the last segment's test, a binary search, the slope's product
            n = len(node.args[1].elts)
            ops["cmp"] += 6 + math.ceil(math.log2(n))
            ops["add"] += 2
            ops["mul"] += 1
            ops["load"] += 8
            _count(node.args[0], ops)
            return
        ops[name] += 1
    for child in ast.iter_child_nodes(node):
        _count(child, ops)


def count(lines) -> Counter:
    """The operations of kernel statements (every branch of a conditional counted: the worst case)."""
    ops: Counter = Counter()
    for line in lines:
        ops["store"] += 1
        _count(parse(line).value, ops)
    return ops


def _pwm(pins) -> int:
    return sum(FIRMWARE["pwm_compare" if p in COMPARE_PINS else "pwm_analogwrite"] for p in pins)


def to_write(lines, *, n_adc: int, pins) -> int:
    """Cycles from the tick's start to its duties written: the interrupt, the counts in, the
    statements before the write (gflow.deploy.phases), the duties' conversions and writes."""
    ops = count(lines) + Counter(convert=n_adc + len(pins))
    return (FIRMWARE["interrupt"] + FIRMWARE["adc_channel"] * n_adc + _pwm(pins)
            + sum(COSTS.get(k, COSTS["add"]) * v for k, v in ops.items()))


def estimate(lines, *, n_adc: int, pins, n_log: int, n_state: int, n_param: int, n_table: int,
             n_locals: int, extra: Counter | None = None) -> Estimate:
    """The tick's cost from its statements and the glue around them (extra: the glue's operations)."""
    ops = count(lines) + (extra or Counter())
    model = sum(COSTS.get(k, COSTS["add"]) * v for k, v in ops.items())
    firmware = FIRMWARE["interrupt"] + FIRMWARE["adc_channel"] * n_adc + _pwm(pins) + FIRMWARE["log_value"] * n_log
    arith = sum(v for k, v in ops.items() if k not in ("load", "store", "select"))
    flash = FLASH_FIXED + FLASH_PER_OP * arith + sum(LIBM_FLASH.get(k, 0) for k in ops)
    ram = RAM_FIXED + 4 * (n_log + 2 * n_state + n_param + n_table) + STACK_PER_LOCAL * n_locals
    return Estimate(ops, model, firmware, flash, ram)
