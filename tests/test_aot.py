"""Exported computations in the cache folder (`sagjax._aot`): same numbers as
the plain jit, fallback on corrupt, foreign or unwritable artifacts, no
compilation on a second record, the caller's x64 flag untouched.

Each test sets the folder itself and switches it off again (`off` fixture):
the library's default is no folder, so the other test files never see it.
"""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scenes import padded_view, paper_view
from support import MLIR_LOWERING, XLA_COMPILE, jax_events

import sagjax
from sagjax import _aot


@pytest.fixture
def folder(tmp_path):
    """An export folder for one test; off (and nothing loaded) afterwards."""
    path = tmp_path / "exported"
    _aot.clear_memory()
    assert _aot.set_folder(path)
    yield path
    _aot.set_folder(None)
    _aot.clear_memory()


@_aot.jit(static_argnames=("n",))
def _poly(x, c, n: int):
    """A small jitted function with a static argument, for the artifact tests."""
    return sum(c[i] * x**i for i in range(n))


def _expected(x, c, n):
    return sum(c[i] * x**i for i in range(n))


def _artifacts(path, name="_poly"):
    return sorted(path.glob(f"*{name}-*{_aot.SUFFIX}"))


def test_off_by_default_is_the_plain_jit(tmp_path):
    assert _aot.folder() is None
    x, c = jnp.linspace(0.0, 1.0, 5), jnp.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(_poly(x, c, n=3), _poly._jitted(x, c, n=3))
    assert not list(tmp_path.rglob(f"*{_aot.SUFFIX}"))


def test_artifact_written_then_read_back_gives_the_same_numbers(folder):
    x, c = jnp.linspace(0.0, 1.0, 7), jnp.array([0.5, -2.0, 3.0])
    first = _poly(x, c, n=3)  # exports and writes
    (art,) = _artifacts(folder)
    _aot.clear_memory()  # as a fresh process: read from the file
    second = _poly(x, c, n=3)
    np.testing.assert_array_equal(first, _poly._jitted(x, c, n=3))
    np.testing.assert_array_equal(second, first)
    assert _artifacts(folder) == [art]
    # Another static argument or another shape is another artifact.
    _poly(x, c, n=2)
    _poly(x[:3], c, n=3)
    assert len(_artifacts(folder)) == 3


def test_key_covers_statics_shapes_dtypes_weak_types_and_x64():
    tree = jax.tree.structure((1, 2))

    def key(name="f", n=3, x=None, y=1.0):
        x = np.zeros(3) if x is None else x
        return _aot.artifact_key(name, {"n": n}, tree, [x, y])

    with jax.enable_x64(True):  # as sagjax calls them
        base = key()
        assert base == key()
        assert base != key(name="g")
        assert base != key(n=4)
        assert base != key(x=np.zeros(4))
        assert base != key(x=np.zeros(3, np.float32))
        assert base != key(y=np.float64(1.0))  # a weak-typed Python float is another signature
    with jax.enable_x64(False):
        assert base != key()


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign", "bad_payload"])
def test_corrupt_or_foreign_artifact_falls_back_and_is_rewritten(folder, damage):
    x, c = jnp.linspace(0.0, 2.0, 6), jnp.array([1.0, 1.0, 1.0, 1.0])
    _poly(x, c, n=4)
    (art,) = _artifacts(folder)
    good = art.read_bytes()
    head, payload = good.split(b"\n", 1)
    if damage == "garbage":
        art.write_bytes(b"\x00not an artifact")
    elif damage == "truncated":
        art.write_bytes(good[: len(good) // 2])
    elif damage == "foreign":  # another key's (another jax, another source) file under this name
        _poly(x, c, n=2)
        other = next(p for p in _artifacts(folder) if p != art)
        art.write_bytes(other.read_bytes())
    else:  # the right header, a damaged payload
        art.write_bytes(head + b"\n" + payload[:40] + b"\xff" * 64)
    _aot.clear_memory()
    np.testing.assert_allclose(_poly(x, c, n=4), _expected(x, c, 4), rtol=1e-6)
    assert art.read_bytes().split(b"\n", 1)[0] == head  # re-exported under its own key
    _aot.clear_memory()
    np.testing.assert_allclose(_poly(x, c, n=4), _expected(x, c, 4), rtol=1e-6)


def test_unwritable_folder_still_computes(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("a file where the folder should be")
    _aot.clear_memory()
    _aot.set_folder(blocker / "exported")  # mkdir fails (also as root)
    try:
        x, c = jnp.linspace(0.0, 1.0, 4), jnp.array([2.0, 1.0])
        np.testing.assert_allclose(_poly(x, c, n=2), _expected(x, c, 2), rtol=1e-6)
        np.testing.assert_allclose(_poly(x, c, n=2), _expected(x, c, 2), rtol=1e-6)
    finally:
        _aot.set_folder(None)
        _aot.clear_memory()
    assert blocker.is_file()


def test_under_a_trace_the_plain_function_is_inlined(folder):
    @jax.jit
    def outer(x, c):
        return _poly(x, c, n=2) * 2.0

    x, c = jnp.linspace(0.0, 1.0, 3), jnp.array([1.0, 3.0])
    np.testing.assert_allclose(outer(x, c), 2.0 * _expected(x, c, 2), rtol=1e-6)
    assert not _artifacts(folder)


def test_measurement_through_artifacts_equals_the_plain_path(folder):
    """The whole refine measurement, written then read back as a fresh process
    would, gives bit-identical numbers; a second record of the same size, and
    one of another size in the same buckets, then compile and export nothing;
    the caller's x64 flag is never touched."""
    _, img, rec = paper_view(0)
    _, img2, rec2 = paper_view(1)
    x64 = jax.config.read("jax_enable_x64")
    _aot.set_folder(None)
    plain = sagjax.measure(rec, image=img, uncertainty="linear")
    _aot.set_folder(folder)
    written = sagjax.measure(rec, image=img, uncertainty="linear")
    n_files = len(list(folder.glob(f"*{_aot.SUFFIX}")))
    assert n_files >= 10  # refine, polish, grid, stations, the linear budget's solves...
    _aot.clear_memory()
    read = sagjax.measure(rec, image=img, uncertainty="linear")
    assert len(list(folder.glob(f"*{_aot.SUFFIX}"))) == n_files  # nothing new to export
    for m in (written, read):
        assert m.status == plain.status == "ok"
        assert m.sag_m == plain.sag_m
        assert m.sag_std_m == plain.sag_std_m
        np.testing.assert_array_equal(m.curve_px, plain.curve_px)
    n_compiles, _ = jax_events(
        lambda: sagjax.measure(rec2, image=img2, uncertainty="linear"), XLA_COMPILE
    )
    assert n_compiles == 0
    # A photo of another size whose shapes fall in the same buckets: the same
    # artifacts, nothing exported or compiled.
    _, img3, rec3 = padded_view(1)
    assert img3.shape != img.shape
    n_compiles, _ = jax_events(
        lambda: sagjax.measure(rec3, image=img3, uncertainty="linear"), XLA_COMPILE
    )
    assert n_compiles == 0
    assert len(list(folder.glob(f"*{_aot.SUFFIX}"))) == n_files
    assert jax.config.read("jax_enable_x64") == x64


def _executables(path, name="_poly"):
    return sorted(path.glob(f"*{name}-*{_aot.EXE_SUFFIX}"))


def test_executable_written_beside_the_artifact_and_read_back(folder):
    """The compiled executable is saved next to the exported computation and a
    fresh process (memory cleared) runs it without lowering or compiling."""
    x, c = jnp.linspace(0.0, 1.0, 9), jnp.array([1.0, -1.0, 0.5])
    first = _poly(x, c, n=3)
    (exe,) = _executables(folder)
    assert exe.with_suffix(_aot.SUFFIX) in _artifacts(folder)
    _aot.clear_memory()
    lowered, second = jax_events(lambda: _poly(x, c, n=3), MLIR_LOWERING)
    np.testing.assert_array_equal(second, first)
    assert lowered == 0  # read back as an executable: no lowering, no compilation


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign", "bad_payload"])
def test_corrupt_or_foreign_executable_falls_back_and_is_rewritten(folder, damage):
    x, c = jnp.linspace(-1.0, 1.0, 5), jnp.array([0.0, 2.0, 1.0])
    _poly(x, c, n=3)
    (exe,) = _executables(folder)
    good = exe.read_bytes()
    head, payload = good.split(b"\n", 1)
    if damage == "garbage":
        exe.write_bytes(b"\x00not an executable")
    elif damage == "truncated":
        exe.write_bytes(good[: len(good) // 2])
    elif damage == "foreign":  # another key's executable under this name
        _poly(x, c, n=2)
        other = next(p for p in _executables(folder) if p != exe)
        exe.write_bytes(other.read_bytes())
    else:
        exe.write_bytes(head + b"\n" + payload[:40] + b"\xff" * 64)
    _aot.clear_memory()
    np.testing.assert_allclose(_poly(x, c, n=3), _expected(x, c, 3), rtol=1e-6)
    assert exe.read_bytes().split(b"\n", 1)[0] == head  # compiled and written again
    _aot.clear_memory()
    np.testing.assert_allclose(_poly(x, c, n=3), _expected(x, c, 3), rtol=1e-6)


def test_executable_that_fails_when_run_takes_the_plain_path(folder, monkeypatch):
    """An executable can load and still fail in XLA when run (one serialized
    from a persistent-cache hit lacks its kernels): its first call is waited
    on inside the fallback, so the caller gets the plain jit's numbers and
    both files are deleted (the next process exports afresh)."""
    x, c = jnp.linspace(0.0, 2.0, 4), jnp.array([1.0, 1.0])
    _poly(x, c, n=2)
    (exe,) = _executables(folder)
    _aot.clear_memory()

    class Failing:
        def block_until_ready(self):
            raise RuntimeError("NOT_FOUND: Function fusion not found")

    monkeypatch.setattr(_aot, "_read_executable", lambda *a: lambda *xs: [Failing()])
    np.testing.assert_allclose(_poly(x, c, n=2), _expected(x, c, 2), rtol=1e-6)
    assert not exe.exists() and not exe.with_suffix(_aot.SUFFIX).exists()


def test_saving_an_executable_leaves_the_persistent_cache_on(tmp_path):
    """An executable to be saved is compiled outside JAX's persistent cache,
    in a scoped setting; JAX decides once per process whether that cache is
    used, so a process whose first compilation is such a one must still use
    it afterwards (an eager op then lands in the cache folder). A fresh
    process: in this one the decision was taken long ago."""
    cache = tmp_path / "cache"
    code = f"""
import jax, jax.numpy as jnp, numpy as np
from sagjax import _aot, cli
cli.enable_compilation_cache({str(cache)!r})
f = _aot.jit(lambda x: jnp.cos(x) * 2.0)
f(np.linspace(0.0, 1.0, 5)).block_until_ready()  # the process's first compilation
jnp.sin(jax.device_put(np.arange(3.0))).block_until_ready()
"""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    assert list((cache / "exported").glob(f"*{_aot.EXE_SUFFIX}"))  # the executable was saved
    assert list(cache.glob("jit_sin-*")), sorted(x.name for x in cache.iterdir())
