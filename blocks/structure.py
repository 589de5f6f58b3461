"""Structure: subsystems and their ports (a subsystem embeds another diagram file, like a sub-VI)."""

from __future__ import annotations

from gflow.block import Block, Icon, Param, Port
from gflow.params import FLOAT, STR


class Subsystem(Block):
    """Embeds another diagram; its inport/outport blocks become this block's ports.

    Write `type: subsystem, diagram: other.yaml` (the path is relative to the including
    file). The subsystem is opened (flattened) when the diagram is planned; its blocks are
    named `subsystem_name/block_name` in logs and messages.
    """

    type_name = "subsystem"
    inputs = ()
    outputs = ()
    params = (Param("diagram", STR, doc="the embedded diagram file, relative to this one"),)

    def output(self, t, x, u, p):  # never runs: subsystems are flattened by the checker
        raise NotImplementedError("a subsystem is flattened before it runs")


class Inport(Block):
    """An input port of the diagram; the block's name is the port's name.

    Inside a subsystem it passes the outer signal through (it is resolved away when the
    diagram is flattened). In a diagram run on its own it is a source holding `value`.
    """

    type_name = "inport"
    inputs = ()
    outputs = (Port("y", doc="the signal entering the diagram (value when it runs on its own)"),)
    params = (Param("value", FLOAT, default=0.0, doc="the value when the diagram runs on its own"),)
    direct_feedthrough = False
    linear = True

    def output(self, t, x, u, p):
        return p.value

    def icon(self, p):
        return Icon(shape="port_in")


class Outport(Block):
    """An output port of the diagram; the block's name is the port's name.

    Inside a subsystem it is resolved away; in a diagram run on its own it is a sink
    (log its input with `log: [name]`).
    """

    type_name = "outport"
    inputs = (Port("u", doc="the signal leaving the diagram"),)
    outputs = ()
    linear = True

    def output(self, t, x, u, p):
        return ()

    def icon(self, p):
        return Icon(shape="port_out")
