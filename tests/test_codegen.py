"""gflow.codegen: the expression form, the literal writers, the float and numpy renderers, linear kernels, derived methods."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gflow.codegen import derive, form, linear
from gflow.codegen import numpy as numpy_renderer
from gflow.codegen import python_floats
from gflow.codegen.literals import FLOATS, TableLiterals, float_text

OUTSIDE = {
    "y0 = u0 ** 2": "outside the kernel form",
    "y0 = u0 / u1": "division",
    "y0 = u0 / 0.0": "division",
    "y0 = 1.0 if 0.0 < u0 < 1.0 else 0.0": "chained comparison",
    "y0 = (u0 > 0.0) + 1.0": "truth value where a number",
    "y0 = exp(u0)": "a call other than",
    "y0 = foo": "the name 'foo'",
    "y0 = u0 > 0.0": "assigns a truth value",
    "t = 1.0": "must assign one kernel name",
    "y0 = u0 if u1 else 0.0": "number where a truth value",
    "y0 = 1.0 if u0 and u1 else 0.0": "number where a truth value",
    "y0 = LA[u0]": "subscript",
    "y0 = 1.0; y1 = 2.0": "not one assignment",
    "y0 = 1.0 if (u0 > 0.0) < (u1 > 0.0) else 0.0": "ordering of truth values",
}


@pytest.mark.parametrize("line,why", OUTSIDE.items())
def test_the_form_refuses_what_has_no_single_meaning(line, why):
    with pytest.raises(form.FormError, match=why):
        form.parse(line)


INSIDE = [
    "y0 = (-12.0) if u0 < (-12.0) else 12.0 if u0 > 12.0 else u0",
    "nm0 = 1.0 if (x0 >= 1.0 and u0 > 0) or (x0 <= -1.0 and u0 < 0) else 0.0",
    "y0 = 1.0 if not (u0 != 0.0) else 0.0",
    "y0 = 1.0 if ((u0 != 0.0) != (u1 != 0.0)) != (u2 != 0.0) else 0.0",
    "dx0 = 0.0 if m0 else u0",
    "y0 = LA[0] + 2.0 * sin(3.0 * t + LA[1]) - abs(u0) / 4.0",
    "y0 = u0 if u1 >= 0.5 else u2",
    "w0 = x0 if (x0 <= u1 or x0 != x0) else u1",
    "y0 = -u0 - u1 + NAN * 0.0 + INF * 0.0",
]
POINTS = [-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0, math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("line", INSIDE)
def test_numpy_rendering_equals_the_float_one_element_by_element(line):
    """Each statement on arrays of inputs (every combination of POINTS, NaN and +-inf among them) equals
    the float statement evaluated at each element."""
    form.parse(line)
    grid = np.array(np.meshgrid(POINTS, POINTS, POINTS, indexing="ij")).reshape(3, -1)
    target = line.split("=", 1)[0].strip()
    names = {k: k for k in ("u0", "u1", "u2", "x0", "y0", "w0", "nm0", "dx0")} | {"m0": "m0"}
    table = [np.full(grid.shape[1], 0.25), np.full(grid.shape[1], -1.5)]
    arrays = {"u0": grid[0], "u1": grid[1], "u2": grid[2], "x0": grid[2][::-1].copy(), "m0": (grid[1] > 0) * 1.0,
              "t": 0.3, "LA": table}
    ns = {**numpy_renderer.NAMESPACE, **arrays}
    with np.errstate(invalid="ignore"):
        exec(numpy_renderer.render(line, names), ns)
    got = np.broadcast_to(ns[target], grid.shape[1:])
    code = compile(python_floats.render(line, names), "<float>", "exec")
    for k in range(grid.shape[1]):
        one = {**python_floats.NAMESPACE, "t": 0.3, "LA": [0.25, -1.5]}
        one |= {n: (float(v[k]) if isinstance(v, np.ndarray) else v) for n, v in arrays.items() if n not in ("t", "LA")}
        exec(code, one)
        assert (math.isnan(one[target]) and math.isnan(got[k])) or one[target] == got[k], \
            (line, {n: one[n] for n in ("u0", "u1", "u2", "x0")}, one[target], got[k])


def test_the_clip_idiom_and_only_it_becomes_one_clip_call():
    assert numpy_renderer.rewrite("y0 = (-1.0) if u0 < (-1.0) else 2.0 if u0 > 2.0 else u0") == "y0 = clip(u0, -1.0, 2.0)"
    assert numpy_renderer.rewrite("y0 = LA[0] if u0 < LA[0] else LA[1] if u0 > LA[1] else u0") == \
        "y0 = clip(u0, LA[0], LA[1])"
    for near in ("y0 = (-1.0) if u0 < (-1.0) else 2.0 if u0 > 2.0 else u1",   # another value inside
                 "y0 = (-1.0) if u0 <= (-1.0) else 2.0 if u0 > 2.0 else u0",  # <=: a different NaN/edge rule
                 "y0 = 0.0 if u0 < (-1.0) else 2.0 if u0 > 2.0 else u0"):     # not the limit below
        assert "clip" not in numpy_renderer.rewrite(near), near


def test_float_literals_are_exact_and_refuse_arrays():
    rng = np.random.default_rng(1)
    for v in list(rng.standard_normal(50) * 10.0 ** rng.integers(-300, 300, 50)) + [5e-324, -0.0, 1e308]:
        assert float(eval(float_text(v), {"INF": math.inf, "NAN": math.nan})) == v
    assert float_text(math.inf) == "INF" and float_text(-math.inf) == "(-INF)" and float_text(math.nan) == "NAN"
    with pytest.raises(form.NotScalar):
        FLOATS.lit(np.array([1.0, 2.0]))
    assert FLOATS.lit(np.float64(2.5)) == "2.5" and FLOATS.lit(np.array(3.0)) == "3.0"


def test_a_table_writer_writes_per_variant_values_as_their_place():
    w = TableLiterals()
    assert w.lit(2.0) == "2.0" and w.lit(np.array([1.0, 2.0])) == "LA[0]" and w.lit([3.0, 4.0]) == "LA[1]"
    np.testing.assert_array_equal(w.table[1], [3.0, 4.0])
    with pytest.raises(form.NotScalar):  # one value per variant is 1-D
        w.lit(np.zeros((2, 2)))


def test_poly_leaves_zeros_out_and_writes_unit_coefficients_as_signs():
    assert FLOATS.poly([(0.0, "x0"), (1.0, "x1"), (-1.0, "u0"), (-2.5, "x2"), (3.0, "x3")]) == "x1 - u0 - 2.5 * x2 + 3.0 * x3"
    assert FLOATS.poly([(-1.0, "x0")]) == "-x0" and FLOATS.poly([(0.0, "x0")]) == "0.0"
    w = TableLiterals()
    assert w.poly([(np.array([0.0, 1.0]), "x0")]) == "LA[0] * x0"  # zero for one variant only: kept


def _run_kernel(k, u, x):
    names = {n: n for n in form.names_read(k.output + k.derivative)}
    ns = {**python_floats.NAMESPACE, **{f"u{i}": v for i, v in enumerate(u)}, **{f"x{i}": v for i, v in enumerate(x)}}
    for line in k.output + k.derivative:
        exec(python_floats.render(line, names), ns)
    return ([ns[f"y{i}"] for i in range(len(k.output))], [ns[f"dx{i}"] for i in range(len(k.derivative))])


def test_linear_statements_are_the_matrix_products():
    rng = np.random.default_rng(8)
    A = rng.choice([0.0, 1.0, -1.0, 2.5, -0.3], (4, 4))
    B, C, D = rng.standard_normal((4, 2)), rng.choice([0.0, 1.0, -4.0], (3, 4)), np.zeros((3, 2))
    D[1, 0] = -1.0
    k = linear.statements(A, B, C, D, FLOATS)
    for _ in range(10):
        u, x = rng.standard_normal(2), rng.standard_normal(4)
        y, dx = _run_kernel(k, u, x)
        np.testing.assert_allclose(y, C @ x + D @ u, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(dx, A @ x + B @ u, rtol=1e-14, atol=1e-14)


def test_linear_statements_of_stacked_entries_compute_each_variant():
    rng = np.random.default_rng(9)
    A = rng.standard_normal((2, 2, 3))
    B, C, D = rng.standard_normal((2, 1, 3)), rng.standard_normal((1, 2, 3)), rng.standard_normal((1, 1, 3))
    w = TableLiterals()
    k = linear.statements(A, B, C, D, w)
    u, x = rng.standard_normal((1, 3)), rng.standard_normal((2, 3))
    m = derive.methods(k, "test", 1, 2, 1, 0, w.table)
    y, dx = m.output(0.0, x, tuple(u)), m.derivative(0.0, x, tuple(u))
    for j in range(3):
        np.testing.assert_allclose(y[j], C[:, :, j] @ x[:, j] + D[:, :, j] @ u[:, j], rtol=1e-14)
        np.testing.assert_allclose(dx[:, j], A[:, :, j] @ x[:, j] + B[:, :, j] @ u[:, j], rtol=1e-14)


def test_derived_methods_decide_the_modes_when_none_are_given():
    k = form.Kernel(output=("y0 = x0",), derivative=("dx0 = 0.0 if m0 else u0",),
                    modes=("nm0 = 1.0 if x0 >= 1.0 and u0 > 0.0 else 0.0",))
    m = derive.methods(k, "test", 1, 1, 1, 1, [])
    x, u = np.array([[1.0, 1.0, 0.0]]), (np.array([2.0, -2.0, 2.0]),)
    np.testing.assert_array_equal(m.modes(0.0, x, u)[0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.derivative(0.0, x, u)[0], [0.0, -2.0, 2.0])                 # decided here
    np.testing.assert_array_equal(m.derivative(0.0, x, u, np.array([[0.0, 1.0, 0.0]]))[0], [2.0, 0.0, 2.0])  # held
    assert m.output(0.0, np.array([0.5]), None) == 0.5  # u not read: may be None


def test_a_conditional_on_time_alone_stays_a_conditional():
    """A test of t and literals is one truth value for every variant: no where(); one on a swept value is."""
    assert numpy_renderer.rewrite("y0 = 2.0 if t >= 0.5 else LA[1]") == "y0 = 2.0 if t >= 0.5 else LA[1]"
    assert numpy_renderer.rewrite("y0 = 2.0 if t >= LA[0] else 0.0") == "y0 = where(t >= LA[0], 2.0, 0.0)"
    ns = {**numpy_renderer.NAMESPACE, "t": 0.7, "LA": [np.array([0.5, 1.0])]}
    exec(numpy_renderer.render("y0 = 2.0 if t >= LA[0] else 0.0", {"y0": "y0"}), ns)
    np.testing.assert_array_equal(ns["y0"], [2.0, 0.0])
