"""``notebooks/quickstart.ipynb``: committed clean, and executed top to bottom.

The notebook runs in a fresh kernel with a temporary working directory, so
nothing it writes lands in the repository. It finds the real Crazyflie logs
through ``$SNMNN_DATA`` (set here to the folder the other tests use); when they
are absent its real-data cell says so and the rest runs on simulated flights.
"""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import pytest
from conftest import CRAZYFLIE_FILES, DATA_DIR, REPO_ROOT

nbformat = pytest.importorskip("nbformat", reason="the notebook test needs nbformat (test extra)")
nbclient = pytest.importorskip("nbclient", reason="the notebook test needs nbclient (test extra)")
kernelspec = pytest.importorskip("ipykernel.kernelspec",
                                 reason="the notebook test needs ipykernel (test extra)")

NOTEBOOK = REPO_ROOT / "notebooks" / "quickstart.ipynb"
KERNEL = "snmnn-test"
#: Generous: a cell that hangs fails instead of blocking the suite (not a speed check).
CELL_TIMEOUT_S = 600

# Appended to the executed copy only: the kernel must be the interpreter running the tests.
CHECK_KERNEL = "import sys, snmnn; print(repr(sys.executable)); print(repr(snmnn.__file__))"


def _code_cells(nb: dict) -> list[dict]:
    return [c for c in nb["cells"] if c["cell_type"] == "code"]


def _source(cell: dict) -> str:
    src = cell["source"]
    return src if isinstance(src, str) else "".join(src)


def _text(cell: dict, name: str = "stdout") -> str:
    """Everything a cell printed to ``name``."""
    parts = []
    for out in cell.get("outputs", []):
        if out["output_type"] == "stream" and out["name"] == name:
            parts.append(out["text"] if isinstance(out["text"], str) else "".join(out["text"]))
    return "".join(parts)


def _data(cell: dict, mime: str) -> list[str]:
    """The ``mime`` payloads of a cell's rich outputs."""
    found = []
    for out in cell.get("outputs", []):
        if out["output_type"] in ("display_data", "execute_result") and mime in out["data"]:
            value = out["data"][mime]
            found.append(value if isinstance(value, str) else "".join(value))
    return found


def _cell(nb: dict, needle: str) -> dict:
    """The one code cell whose source contains ``needle``."""
    cells = [c for c in _code_cells(nb) if needle in _source(c)]
    assert len(cells) == 1, f"expected one code cell containing {needle!r}, found {len(cells)}"
    return cells[0]


def test_committed_without_outputs() -> None:
    raw = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    nbformat.validate(nbformat.from_dict(raw))
    assert raw["metadata"]["kernelspec"]["name"] == "python3"
    cells = _code_cells(raw)
    assert len(cells) >= 10
    for i, cell in enumerate(cells):
        assert cell["outputs"] == [], f"code cell {i} was committed with outputs"
        assert cell["execution_count"] is None, f"code cell {i} was committed with a count"


@pytest.fixture(scope="module")
def executed(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """The notebook after a run in a temporary directory, as a plain dict."""
    tmp = tmp_path_factory.mktemp("notebook")
    # A kernel spec of our own pins the kernel to this interpreter (sys.executable,
    # written by ipykernel into kernel.json): the "python3" name could resolve to a
    # user's or the system's kernel spec, running another Python without snmnn.
    kernels = tmp / "jupyter" / "kernels"
    kernels.mkdir(parents=True)
    spec_dir = Path(kernelspec.write_kernel_spec(path=str(kernels / KERNEL)))
    assert json.loads((spec_dir / "kernel.json").read_text())["argv"][0] == sys.executable
    workdir = tmp / "cwd"
    workdir.mkdir()
    before = sorted(p.name for p in (REPO_ROOT / "notebooks").iterdir())

    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(CHECK_KERNEL))
    with pytest.MonkeyPatch.context() as mp:
        # the kernel inherits this environment
        mp.setenv("JUPYTER_PATH", str(tmp / "jupyter"))
        mp.setenv("SNMNN_DATA", str(DATA_DIR))
        client = nbclient.NotebookClient(nb, kernel_name=KERNEL, timeout=CELL_TIMEOUT_S,
                                         allow_errors=False,
                                         resources={"metadata": {"path": str(workdir)}})
        client.execute()  # raises CellExecutionError naming the failing cell

    assert sorted(p.name for p in (REPO_ROOT / "notebooks").iterdir()) == before
    return json.loads(nbformat.writes(nb)), workdir


def test_runs_in_this_interpreter(executed: tuple[dict, Path]) -> None:
    import snmnn

    nb, _ = executed
    lines = _text(_code_cells(nb)[-1]).splitlines()
    assert Path(ast.literal_eval(lines[0])).resolve() == Path(sys.executable).resolve()
    assert Path(ast.literal_eval(lines[1])).resolve() == Path(snmnn.__file__).resolve()


def test_every_cell_ran_without_error(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    counts = []
    for cell in _code_cells(nb):
        assert all(o["output_type"] != "error" for o in cell["outputs"])
        counts.append(cell["execution_count"])
    assert counts == list(range(1, len(counts) + 1))


def test_version_printed(executed: tuple[dict, Path]) -> None:
    import snmnn

    nb, _ = executed
    assert f"snmnn {snmnn.__version__}" in _text(_cell(nb, "snmnn.__version__"))


def test_plot_cells_show_a_png(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    plot_cells = [c for c in _code_cells(nb)
                  if "plots.plot_" in _source(c) or ".plot(" in _source(c)]
    assert len(plot_cells) >= 6
    real_cell = _cell(nb, "load_log(")
    for cell in plot_cells:
        pngs = _data(cell, "image/png")
        if cell is real_cell and not CRAZYFLIE_FILES:
            assert pngs == []
            continue
        assert len(pngs) == 1, f"expected one PNG from:\n{_source(cell)}"
        assert len(pngs[0]) > 1000


def test_real_flight_cell(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    out = _text(_cell(nb, "load_log("))
    if CRAZYFLIE_FILES:
        assert CRAZYFLIE_FILES[0].name in out
        assert "rpm measured" in out
    else:
        assert "No Crazyflie logs found" in out


def test_comparison_table_shown(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    cell = _cell(nb, "to_markdown()")
    tables = _data(cell, "text/markdown")
    assert len(tables) == 1
    table = tables[0]
    assert table.startswith("| name | mode |")
    for name, mode in [("SN-MNN", "teacher"), ("MNN", "teacher"), ("persistence", "teacher"),
                       ("SN-MNN", "free"), ("hold", "free"), ("physics dead reckoning", "free"),
                       ("SN-MNN", "fused"), ("EKF IMU+baro", "fused"),
                       ("EKF GPS (no outage)", "fused")]:
        assert f"| {name} | {mode} |" in table
    assert "10s end (m)" in table
    assert "best baseline" in _text(cell)


def test_sweep_covers_every_gamma_deterministically(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    out = _text(_cell(nb, "ThreadPoolExecutor(max_workers"))
    for g in ("0.5", "1.0", "2.0", "None"):
        assert f"gamma={g}:" in out
    # trained on a worker thread, the gamma=1 point equals the estimator trained in the kernel
    assert "reproduces the SN-MNN row of the table: True" in out


def test_saved_model_and_bound(executed: tuple[dict, Path]) -> None:
    nb, workdir = executed
    out = _text(_cell(nb, "Estimator.load("))
    assert "predicts identically: True" in out
    norms = ast.literal_eval(out.split("spectral norms (SN-MNN):", 1)[1].splitlines()[0])
    assert set(norms) == {"W1", "Q1", "W2", "Q2"}
    assert all(v == pytest.approx(1.0, abs=1e-3) for v in norms.values())
    bound = float(out.split("Lipschitz bound: SN-MNN", 1)[1].split(",")[0])
    assert bound <= 1.0 + 1e-3
    # model and header went to a temporary folder the notebook removed, not the cwd
    assert list(workdir.iterdir()) == []


def test_c_header_shown(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    out = _text(_cell(nb, "export_c("))
    assert "snmnn_model.h: sizes (11, " in out
    assert "exported by snmnn" in out
    assert "(float32)" in out


# -- each cell needs only the cells above it -----------------------------------------------------


class _Names(ast.NodeVisitor):
    """Module-level names a cell binds, and the names it reads that it does not bind locally."""

    def __init__(self) -> None:
        self.binds: set[str] = set()
        self.reads: set[str] = set()
        self._local: list[set[str]] = []

    def _bind(self, name: str) -> None:
        (self._local[-1] if self._local else self.binds).add(name)

    def visit_Name(self, node: ast.Name) -> None:
        if isinstance(node.ctx, ast.Store):
            self._bind(node.id)
        elif not any(node.id in scope for scope in self._local):
            self.reads.add(node.id)

    def _scoped(self, node: ast.AST, params: list[str]) -> None:
        self._local.append(set(params))
        # bindings first, so a local read before its assignment in the source still counts
        for sub in ast.walk(node):
            if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                self._local[-1].add(sub.id)
        self.generic_visit(node)
        self._local.pop()

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._bind(node.name)
        args = node.args
        self._scoped(node, [a.arg for a in (*args.posonlyargs, *args.args, *args.kwonlyargs)])

    def visit_Lambda(self, node: ast.Lambda) -> None:
        self._scoped(node, [a.arg for a in node.args.args])

    def visit_ListComp(self, node: ast.AST) -> None:
        self._scoped(node, [])

    visit_SetComp = visit_DictComp = visit_GeneratorExp = visit_ListComp

    def visit_Import(self, node: ast.Import | ast.ImportFrom) -> None:
        for alias in node.names:
            self._bind((alias.asname or alias.name).split(".")[0])

    visit_ImportFrom = visit_Import


def _cell_names(cell: dict) -> _Names:
    code = "\n".join(line for line in _source(cell).splitlines() if not line.startswith("%"))
    names = _Names()
    names.visit(ast.parse(code))
    return names


def test_each_cell_needs_only_the_cells_above_it() -> None:
    import builtins

    raw = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    known = set(dir(builtins)) | {"display"}
    owner: dict[str, int] = {}
    for i, cell in enumerate(_code_cells(raw)):
        names = _cell_names(cell)
        missing = names.reads - known - set(owner) - names.binds
        assert not missing, f"code cell {i} reads {sorted(missing)} before any cell defines it"
        for name in names.binds:
            # a name rebound by a later cell would make re-running an earlier one wrong
            assert name not in owner, f"{name!r} is bound by code cells {owner[name]} and {i}"
            owner[name] = i
        known |= names.binds


def test_the_recommended_estimator_is_shown(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    out = _text(_cell(nb, "snmnn.recommended("))
    assert "OdometryEstimator(" in out and "fitted on 6 flights: drag k = " in out
    table = _data(_cell(nb, "to_markdown()"), "text/markdown")[0]
    for mode in ("teacher", "free", "fused"):
        assert f"| recommended | {mode} |" in table
    assert "recommended free" in _text(_cell(nb, "to_markdown()"))


def test_the_bound_is_printed_with_its_tolerance(executed: tuple[dict, Path]) -> None:
    nb, _ = executed
    out = _text(_cell(nb, "Estimator.load("))
    excess = float(out.split("SN-MNN bound - gamma = ", 1)[1].split()[0])
    assert excess <= 1e-6 and "(tolerance 1e-6: within)" in out
