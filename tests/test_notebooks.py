"""Every notebook (notebooks/NN_name.py, jupytext percent scripts) runs to the end.

Each notebook is converted with jupytext and executed cell by cell with
nbclient in a Jupyter kernel, which is what a user does. That needs the
"python3" kernel to run THIS interpreter (the one sagjax is installed in):
jupyter_client maps a bare "python" in a kernel spec to sys.executable, but a
user-level kernel spec may point elsewhere. If the kernel cannot be trusted
(or jupytext/nbclient are missing), the percent script is run as a plain
Python script instead, which executes the same code top to bottom. Either
way an exception in any cell fails the test.

The notebooks share one temporary JAX compilation cache (SAGJAX_CACHE_DIR),
so the later ones reuse what the earlier ones compiled; figures go to a
temporary folder (SAGJAX_NOTEBOOK_OUT).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.py"))
TIMEOUT_S = 900  # per notebook; they take about a minute on a 2-core machine


def _same_interpreter(argv0: str) -> bool:
    """Whether a kernel spec's argv[0] runs sys.executable."""
    major, minor = sys.version_info[:2]
    bare = {"python", f"python{major}", f"python{major}.{minor}"}
    if argv0 in bare:  # jupyter_client substitutes sys.executable for these
        return True
    try:
        return Path(argv0).resolve() == Path(sys.executable).resolve()
    except OSError:
        return False


def kernel_runner() -> str | None:
    """'nbclient' when a trustworthy python3 kernel exists, else None."""
    try:
        import jupytext  # noqa: F401
        import nbclient  # noqa: F401
        from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel
    except ImportError:
        return None
    try:
        spec = KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        return None
    return "nbclient" if spec.argv and _same_interpreter(spec.argv[0]) else None


@pytest.fixture(scope="module")
def shared(tmp_path_factory) -> dict[str, str]:
    """Environment shared by all notebooks: one compilation cache, one figure folder."""
    return {
        "SAGJAX_CACHE_DIR": str(tmp_path_factory.mktemp("jax_cache")),
        "SAGJAX_NOTEBOOK_OUT": str(tmp_path_factory.mktemp("notebook_out")),
        "MPLBACKEND": "Agg",
        "JAX_PLATFORMS": "cpu",
    }


def _run_with_nbclient(path: Path, workdir: Path) -> None:
    import jupytext
    import nbclient

    nb = jupytext.read(path)
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=TIMEOUT_S,
        resources={"metadata": {"path": str(workdir)}},
    )
    client.execute()  # raises CellExecutionError naming the cell and the traceback


def _run_as_script(path: Path, workdir: Path) -> None:
    proc = subprocess.run(
        [sys.executable, str(path)],
        cwd=workdir,
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        stdin=subprocess.DEVNULL,
    )
    if proc.returncode != 0:
        pytest.fail(
            f"{path.name} failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n"
            f"{proc.stderr[-6000:]}",
            pytrace=False,
        )


def test_notebooks_exist():
    names = [p.name for p in NOTEBOOKS]
    assert names[:4] == [
        "01_quickstart.py",
        "02_method_comparison.py",
        "03_error_budget.py",
        "04_calibration.py",
    ], names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path: Path, shared, tmp_path, monkeypatch):
    for key, value in shared.items():
        monkeypatch.setenv(key, value)  # inherited by the kernel or the subprocess
    if kernel_runner() == "nbclient":
        _run_with_nbclient(path, tmp_path)
    else:
        _run_as_script(path, tmp_path)
    figures = list(Path(shared["SAGJAX_NOTEBOOK_OUT"]).glob(f"{path.stem[:2]}_*.png"))
    assert figures, f"{path.name} wrote no figure to {shared['SAGJAX_NOTEBOOK_OUT']}"


def test_script_fallback_reports_a_failing_notebook(tmp_path):
    """The fallback runner turns an exception into a test failure (not a pass)."""
    bad = tmp_path / "99_bad.py"
    bad.write_text("# %%\nraise RuntimeError('boom')\n")
    with pytest.raises(pytest.fail.Exception, match="boom"):
        _run_as_script(bad, tmp_path)


@pytest.mark.skipif(kernel_runner() != "nbclient", reason="no python3 kernel for this interpreter")
def test_nbclient_reports_a_failing_notebook(tmp_path):
    """A cell that raises makes the nbclient runner raise too."""
    import nbclient

    bad = tmp_path / "99_bad.py"
    bad.write_text("# %%\nx = 1\n\n# %%\nraise RuntimeError('boom')\n")
    with pytest.raises(nbclient.exceptions.CellExecutionError, match="boom"):
        _run_with_nbclient(bad, tmp_path)
