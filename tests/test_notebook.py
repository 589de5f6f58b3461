"""Notebooks: a model shows its diagram, a run its summary and plot, a sweep its table; Result.to_pandas;
and examples/maglev_pid.ipynb executed with nbclient (docs/notebook.md)."""

import base64
import importlib.util
import os
import re
import sys

import numpy as np
import pytest

import gflow
from gflow.results import Result
from gflow.sweep import SweepResult

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PID = os.path.join(ROOT, "diagrams", "maglev_pid.yaml")
NOTEBOOK = os.path.join(ROOT, "examples", "maglev_pid.ipynb")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def model():
    return gflow.load(PID)


@pytest.fixture(scope="module")
def result(model):
    return model.run()


def test_a_model_shows_its_diagram(model):
    svg = model._repr_svg_()
    assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
    for name in model.diagram.blocks:
        assert f">{name}<" in svg  # the text stays text (gflow draw's svg.fonttype none)
    assert repr(model).startswith("<gflow.Model 'maglev_pid'") and "5 blocks" in repr(model)


def test_the_picture_draws_the_set_values():
    m = gflow.load(PID, set={"beam.den": [1.0, 8.1, 7000.0]})
    assert "7000" in m._repr_svg_() and "7000" not in gflow.load(PID)._repr_svg_()


def test_a_result_shows_its_summary_table_and_plot(result):
    page = result._repr_html_()
    assert "2001 samples" in page and "; ok" in page
    assert result.stats.summary().splitlines()[0] in page
    for name in result.names:
        assert f"<td>{name}</td>" in page
    assert "<td>mm</td>" in page and "<td>V</td>" in page
    m = re.search(r'src="data:image/png;base64,([^"]+)"', page)
    assert m and base64.b64decode(m.group(1)) == result._repr_png_()
    assert result._repr_png_().startswith(PNG_MAGIC)
    assert repr(result).startswith("<gflow.Result 'maglev_pid' 2001 samples") and "beam.y [mm]" in repr(result)


def test_a_result_with_nothing_logged_has_no_plot():
    r = Result(np.zeros(0), {}, name="empty")
    assert r._repr_png_() is None
    assert "<img" not in r._repr_html_() and "no samples" in r._repr_html_()


def test_a_failed_run_says_so_and_still_shows_what_it_logged():
    r = Result(np.array([0.0, 0.1]), {"x.y": np.array([1.0, 2.0])}, error=RuntimeError("step size underflow"))
    assert "failed: step size underflow" in r._repr_html_() and "failed: step size underflow" in repr(r)
    assert r._repr_png_().startswith(PNG_MAGIC)


def test_a_sweep_shows_its_table():
    from gflow.notebook import MAX_TABLE_ROWS
    cols = ["variant", "pid.kp", "status", "beam.y.overshoot", "error"]
    rows = [{"variant": i, "pid.kp": 2.0 + i, "status": "ok", "beam.y.overshoot": 0.5 * i, "error": ""}
            for i in range(MAX_TABLE_ROWS + 3)]
    res = SweepResult(cols, rows, ["pid.kp"], ["beam.y.overshoot"], total=len(rows))
    page = res._repr_html_()
    assert "<th>pid.kp</th>" in page and "<th>beam.y.overshoot</th>" in page
    assert page.count("<tr>") == MAX_TABLE_ROWS + 1  # the head and the rows shown
    assert "and 3 more rows" in page and res.summary().splitlines()[0] in page


def test_to_pandas(result):
    pd = pytest.importorskip("pandas", reason="Result.to_pandas needs pandas (the notebook extra)")
    df = result.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.index.name == "t"
    np.testing.assert_array_equal(df.index.to_numpy(), result.t)
    assert list(df.columns) == result.names
    np.testing.assert_array_equal(df["beam.y"].to_numpy(), result["beam.y"])
    assert df.attrs["units"] == {"ref.y": "mm", "beam.y": "mm", "pid.y": "V", "sat.y": "V"}


def test_to_pandas_flattens_vector_signals_as_the_csv_does():
    pytest.importorskip("pandas", reason="Result.to_pandas needs pandas (the notebook extra)")
    r = Result(np.array([0.0, 1.0]), {"v": np.array([[1.0, 2.0], [3.0, 4.0]])}, units={"v": "m"})
    df = r.to_pandas()
    assert list(df.columns) == ["v[0]", "v[1]"] and df.attrs["units"] == {"v[0]": "m", "v[1]": "m"}
    np.testing.assert_array_equal(df["v[1]"].to_numpy(), [2.0, 4.0])


def test_to_pandas_without_pandas_names_the_extra(result, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ImportError, match=r"needs pandas.*gflow\[notebook\]"):
        result.to_pandas()


# --- the example notebook, executed -------------------------------------------------------------

def _missing() -> list[str]:
    return [m for m in ("nbclient", "nbformat", "ipykernel") if importlib.util.find_spec(m) is None]


@pytest.mark.skipif(bool(_missing()), reason=f"executing the notebook needs {', '.join(_missing())} "
                                                "(pip install -e '.[notebook]')")
def test_the_example_notebook_runs_and_shows_the_picture_and_the_plot():
    import nbclient
    import nbformat
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=600,
                                     resources={"metadata": {"path": os.path.dirname(NOTEBOOK)}})
    client.execute()  # a cell that raises fails here (CellExecutionError, with the cell and its traceback)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    data = [o.get("data", {}) for o in outputs]
    assert any(d.get("image/svg+xml", "").startswith("<svg") and ">beam<" in d["image/svg+xml"] for d in data)
    runs = [d for d in data if "gflow.Result" in d.get("text/plain", "")]
    assert runs and "data:image/png;base64," in runs[0]["text/html"]
    assert base64.b64decode(runs[0]["image/png"]).startswith(PNG_MAGIC)
    assert any("<th>pid.kd</th>" in d.get("text/html", "") for d in data)  # the sweep's table
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "poles agree: True" in text and "margins agree: True" in text
    _the_docs_figures_are_the_notebooks(" ".join(text.split()))


def _the_docs_figures_are_the_notebooks(printed: str) -> None:
    """docs/notebook.md quotes the notebook's prints: each figure it shows, to its digits."""
    from doc_sessions import agrees, figures
    with open(os.path.join(ROOT, "docs", "notebook.md"), encoding="utf-8") as f:
        doc = f.read()
    table = r"paper phase margin NUM deg min\|1\+L\| NUM settling NUM s overshoot NUM % " \
            r"retuned phase margin NUM deg min\|1\+L\| NUM settling NUM s overshoot NUM %"
    pairs = [  # (the doc's words, the notebook's print, which of the printed numbers), NUM a number
        ("Table 1: settling NUM s, overshoot NUM %", "settling NUM s, overshoot NUM %", (0, 1)),
        (r"phase margin NUM deg at NUM rad/s, min \|1 \+ L\| = NUM",
         r"phase margin NUM deg at NUM rad/s, min \|1 \+ L\| = NUM", (0, 1, 2)),
        (r"phase margin NUM deg, min \|1 \+ L\| NUM, settling NUM s \(from NUM s\), overshoot NUM %",
         table, (4, 5, 6, 2, 7)),
        ("under the retuned controller: phase margin NUM deg", "phase margin with the stiffer beam: NUM deg", (0,)),
    ]
    for in_doc, in_print, picks in pairs:
        shown, got = figures(doc, in_doc), figures(printed, in_print)
        got = [float(got[k]) for k in picks]
        assert len(shown) == len(got) and all(agrees(a, b) for a, b in zip(shown, got)), (in_doc, shown, got)
