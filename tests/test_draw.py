"""The block-diagram drawing: layout geometry asserted (no overlaps, wires on their ports, feedback below), files written."""

from __future__ import annotations

import glob
import os
import struct

import pytest

from gflow.cli import main
from gflow.draw import build, draw
from gflow.draw_geometry import EdgeSpec, NodeSpec, PortSpec
from gflow.draw_layout import feedback_edges, layout
from gflow.notation import factors, poly

from test_linearize import PLANT, pid_loop, write

EPS = 1e-6
HERE = os.path.dirname(__file__)
EXAMPLES = sorted(glob.glob(os.path.join(HERE, "..", "diagrams", "*.yaml")))


def png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    return struct.unpack(">II", head[16:24])


def rect(b):
    return b.x, b.y, b.x + b.w, b.y + b.h


def overlap(a, b) -> bool:
    ax0, ay0, ax1, ay1 = rect(a)
    bx0, by0, bx1, by1 = rect(b)
    return ax0 < bx1 - EPS and bx0 < ax1 - EPS and ay0 < by1 - EPS and by0 < ay1 - EPS


def segment_enters(seg, b) -> bool:
    (x0, y0), (x1, y1) = seg
    bx0, by0, bx1, by1 = rect(b)
    lo_x, hi_x, lo_y, hi_y = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
    return lo_x < bx1 - 1 and hi_x > bx0 + 1 and lo_y < by1 - 1 and hi_y > by0 + 1


def check_geometry(lay):
    """What a person would find ugly, as numbers: overlaps, loose wire ends, wires through blocks, wrong sides."""
    boxes = list(lay.boxes.values())
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not overlap(a, b), f"{a.key} overlaps {b.key}"
        assert a.x >= 0 and a.y >= 0 and a.x + a.w <= lay.width + EPS and a.y + a.h <= lay.height + EPS
    for r in lay.routes:
        e = r.edge
        src, dst = lay.boxes[e.src], lay.boxes[e.dst]
        assert r.points[0] == pytest.approx(src.port(e.src_port, "out"))
        assert r.points[-1] == pytest.approx(dst.port(e.dst_port, "in"))
        for (x0, y0), (x1, y1) in zip(r.points, r.points[1:]):
            assert abs(x0 - x1) < EPS or abs(y0 - y1) < EPS, "wires are orthogonal"
        # leaves an output to the right, enters an input from its side
        assert r.points[1][0] > r.points[0][0]
        (xa, ya), (xb, yb) = r.points[-2], r.points[-1]
        side = dst.port_side(e.dst_port)
        if side == "left":
            assert xa < xb and abs(ya - yb) < EPS
        else:
            assert side == "bottom" and ya > yb and abs(xa - xb) < EPS
        for k, seg in enumerate(zip(r.points, r.points[1:])):
            for b in boxes:
                if (b is src and k == 0) or (b is dst and k == len(r.points) - 2):
                    continue  # the wire's own first and last pieces touch their blocks
                assert not segment_enters(seg, b), f"wire {e.src}->{e.dst} runs through {b.key}"
    bottom = max(b.y + b.h for b in boxes)
    for r in lay.routes:
        if r.feedback:
            assert max(y for _, y in r.points) > bottom, "feedback wires run underneath every block"


def test_paper_loop_layout(tmp_path):
    path = pid_loop(tmp_path)
    out = tmp_path / "d.png"
    lay = draw(path, str(out))
    check_geometry(lay)
    xs = [lay.boxes[k].x for k in ("ref", "err", "pid", "sat", "beam")]
    assert xs == sorted(xs) and len(set(xs)) == 5, "a chain flows left to right"
    assert [lay.layers[k] for k in ("ref", "err", "pid", "sat", "beam")] == [0, 1, 2, 3, 4]
    assert [(e.src, e.dst) for e in lay.feedback] == [("beam", "err")]
    # the feedback enters the sum from below; the forward chain is one straight line
    assert lay.boxes["err"].port_side("u2") == "bottom"
    ys = {lay.boxes["err"].port("u1")[1], lay.boxes["pid"].port("u")[1], lay.boxes["beam"].port("u")[1]}
    assert max(ys) - min(ys) < 1e-6
    assert lay.crossings == 0
    w, h = png_size(out)  # the drawing's points at 150 dpi (matplotlib truncates to whole pixels)
    assert abs(w - lay.width / 72 * 150) < 1 and abs(h - lay.height / 72 * 150) < 1


def test_svg_is_written(tmp_path):
    out = tmp_path / "d.svg"
    draw(pid_loop(tmp_path), str(out))
    text = out.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text and len(text) > 5000


def test_svg_text_is_text_placed_where_the_layout_puts_it(tmp_path):
    """svg.fonttype none: each label is one <text> element a browser can search, not glyph paths."""
    import xml.etree.ElementTree as ET
    out = tmp_path / "d.svg"
    lay = draw(pid_loop(tmp_path), str(out))
    ns = {"svg": "http://www.w3.org/2000/svg"}
    texts = {t.text: t for t in ET.parse(out).getroot().iterfind(".//svg:text", ns)}
    for name in ("ref", "err", "pid", "sat", "beam", "transfer_function", "kp 6.55", "±12"):
        assert name in texts, f"{name!r} is not a <text> of the SVG"
    for name in ("ref", "pid", "beam"):  # a block's name sits centred above its box
        b, t = lay.boxes[name], texts[name]
        assert float(t.get("x")) == pytest.approx(b.x + b.w / 2, abs=0.5)
        assert b.y <= float(t.get("y")) <= b.y + b.h
    first = out.read_bytes()
    assert b'id="DejaVuSans-' not in first  # no glyph outlines: matplotlib names them after the font
    draw(pid_loop(tmp_path), str(out))
    assert out.read_bytes() == first  # no date in it: the same diagram gives the same file


def test_nested_loops_fan_out_and_dots(tmp_path):
    path = write(tmp_path, """
        ref:  {type: step}
        e1:   {type: sum, signs: "+-"}
        c1:   {type: gain, k: 4}
        e2:   {type: sum, signs: "+-"}
        c2:   {type: gain, k: 10}
        v:    {type: integrator}
        x:    {type: integrator}
        k3:   {type: gain, k: 0.5}
        """, """
        - ref -> e1.u1
        - e1 -> c1
        - c1 -> e2.u1
        - e2 -> c2
        - c2 -> v
        - v -> x
        - x -> e1.u2
        - v -> e2.u2
        - x -> k3
        """)
    lay = draw(path, str(tmp_path / "c.png"))
    check_geometry(lay)
    assert sorted((e.src, e.dst) for e in lay.feedback) == [("v", "e2"), ("x", "e1")]
    assert lay.crossings == 0
    # the inner loop's lane is above the outer loop's (nested, no crossing)
    lanes = {r.edge.src: max(y for _, y in r.points) for r in lay.routes if r.feedback}
    assert lanes["v"] < lanes["x"]
    # one dot where each fanned-out output splits (v: to x and back; x: to k3 and back)
    assert len(lay.dots) == 2
    for src in ("v", "x"):
        px, py = lay.boxes[src].port("y", "out")
        assert any(abs(dy - py) < 1e-6 and dx > px for dx, dy in lay.dots)


def test_subsystem_collapsed_and_expanded(tmp_path):
    write(tmp_path, f"""
        u: {{type: inport}}
        add: {{type: sum}}
        d: {{type: inport}}
        {PLANT}
        y: {{type: outport}}
        """, "- u -> add.u1\n- d -> add.u2\n- add -> beam\n- beam -> y", name="plant.yaml")
    path = write(tmp_path, """
        ref: {type: step}
        dist: {type: step, final: 0.5, t_step: 0.5}
        err: {type: sum, signs: "+-"}
        k: {type: gain, k: 20}
        plant: {type: subsystem, diagram: plant.yaml}
        """, "- ref -> err.u1\n- plant.y -> err.u2\n- err -> k\n- k -> plant.u\n- dist -> plant.d")
    lay = draw(path, str(tmp_path / "s.png"))
    check_geometry(lay)
    assert set(lay.boxes) == {"ref", "dist", "err", "k", "plant"}
    assert set(lay.boxes["plant"].inputs) == {"u", "d"}
    lay_x, vis, _ = build(path, expand=True)
    check_geometry(lay_x)
    inner, _ = vis["plant"].inner
    check_geometry(inner)
    frame = lay_x.boxes["plant"]
    assert set(inner.boxes) == {"u", "add", "d", "beam", "y"}
    for b in inner.boxes.values():  # the inner blocks sit inside the frame
        assert b.x + b.w <= frame.w and b.y + b.h <= frame.h
    assert inner.layers["y"] == max(inner.layers.values()) and inner.layers["u"] == inner.layers["d"] == 0


def test_feedback_edges_are_the_back_edges_from_the_sources():
    def n(k, ins, outs):
        return NodeSpec(k, 40, 30, [PortSpec(p, 0, 10, "left") for p in ins], [PortSpec(p, 40, 10, "right") for p in outs])
    nodes = [n("a", [], ["y"]), n("s", ["u1", "u2"], ["y"]), n("p", ["u"], ["y"])]
    edges = [EdgeSpec("a", "y", "s", "u1"), EdgeSpec("s", "y", "p", "u"), EdgeSpec("p", "y", "s", "u2")]
    assert feedback_edges(nodes, edges) == {2}
    lay = layout(nodes, edges)
    check_geometry(lay)


def test_block_texts():
    from gflow.block import REGISTRY, Params
    import numpy as np
    icon = REGISTRY["transfer_function"]().icon(Params(num=np.array([337.5]), den=np.array([1.0, 8.1, 5994.0])))
    rows = list(icon.rows)
    assert rows == [("frac", "337.5", "s² + 8.1 s + 5994")]
    assert poly([0.022, 6.55, -149.36]) == "0.022 s² + 6.55 s − 149.4"
    assert factors([-180.0, -4.05 + 77.3j, -4.05 - 77.3j]) == "(s + 180)(s² + 8.1 s + 5992)"


@pytest.mark.parametrize("path", EXAMPLES, ids=[os.path.basename(p) for p in EXAMPLES])
def test_example_diagrams_draw_cleanly(path, tmp_path):
    from gflow.errors import DiagramError
    try:
        lay = draw(path, str(tmp_path / "x.png"))
    except DiagramError as e:  # an example still being written; its own tests report it
        pytest.skip(f"does not check: {e}")
    check_geometry(lay)
    assert os.path.getsize(tmp_path / "x.png") > 2000


def test_cli_draw(tmp_path, capsys):
    out = tmp_path / "d.svg"
    assert main(["draw", pid_loop(tmp_path), "-o", str(out)]) == 0
    assert "5 blocks, 5 wires (1 feedback)" in capsys.readouterr().out and out.exists()
    assert main(["draw", pid_loop(tmp_path), "-o", str(tmp_path / "d.gif")]) == 2


def test_the_hardware_target_draws_each_blocks_hardware_entry():
    rig = os.path.join(os.path.dirname(__file__), "..", "diagrams", "maglev_pid_rig.yaml")
    _, sim, _ = build(rig, target="simulation")
    _, hw, _ = build(rig, target="hardware", expand=True)
    assert sim["beam"].rows == [("text", "beam_rig_sim.yaml", False)]
    assert hw["beam"].subtitle == "beam_rig_nano.yaml"
    inner = hw["beam"].inner[1]
    assert {v.type for v in inner.values()} >= {"pwm_out", "analog_in", "hall_calibration"}
