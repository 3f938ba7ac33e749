"""Serialized jitted computations (`jax.export`) in the command line's cache folder.

Why: with JAX's persistent compilation cache filled, a fresh process still
traces every jitted function in Python and lowers it to MLIR before the cache
can even be consulted (optimistix's solvers and the undistortion's custom JVP
are slow to trace): that was ~6 of the ~8 s of a cold `sagjax measure` on two
cores. An exported computation is read back as StableHLO, so a later process
skips both. Beside it the compiled XLA executable is kept
(`jax.experimental.serialize_executable`), so that a later process also skips
lowering the StableHLO and JAX's persistent-cache lookup (~0.5 s of a cold
command line): reading an executable back is XLA's deserialization only. The
executable is keyed as its exported computation plus the processor (XLA
compiles for the host's instruction set) and is written only when its custom
calls are known to work read back (LAPACK's, after `_custom_calls_ready`).
Like JAX's own cache, it is code that gets run: the folder must be the
user's own.

`jit(f, static_argnames=...)` is `jax.jit` for a module-level function. It is a
pass-through (the plain jitted call) unless a folder is set with
`set_folder` (`sagjax.cli.enable_compilation_cache` does it): the library on
its own never writes files. With a folder, each call with concrete arguments
is looked up under a key of everything that can change the computation:

- this file format, the function's name and its static arguments;
- the pytree structure, shapes, dtypes and weak types of the other arguments;
- whether float64 is on (sagjax scopes it with `jax.enable_x64`), the backend;
- the versions of jax, jaxlib, equinox, lineax and optimistix, and a hash of
  every sagjax source file (a changed line anywhere makes every artifact stale).

A missing, corrupt, truncated or foreign artifact (its embedded key differs)
is re-exported (an executable: recompiled); a function that cannot be
exported falls back to the plain jitted call, and an unwritable folder only
means nothing is saved. A loaded artifact that fails when called (its first
call is waited for inside the check) is deleted with its executable and the
call made plain. Nothing
here raises for the cache's sake. Old artifacts (another jax, edited
sources) are not pruned: they are never read again, delete the folder to
reclaim the space.
Calls made under a trace (a wrapped function used inside another jitted one)
always take the plain path.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import os
import platform
import re
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax

FORMAT = b"sagjax-export-1"  # bump when the file layout or the key changes
SUFFIX = ".jaxexport"
EXE_FORMAT = b"sagjax-executable-1"
EXE_SUFFIX = ".jaxexe"

_state: dict[str, Any] = {"folder": None}
_lock = threading.Lock()
# key -> jitted call of the deserialized computation, or None (plain path).
_loaded: dict[str, Callable | None] = {}
# keys whose loaded call has run once to completion (see `Exportable.__call__`).
_verified: set[str] = set()


def set_folder(path: str | os.PathLike | None) -> bool:
    """Keep exported computations in `path` (None: off, every call is plain).
    Returns whether it is on: serialization needs the `flatbuffers` package."""
    if path is not None and importlib.util.find_spec("flatbuffers") is None:
        path = None
    _state["folder"] = Path(path) if path is not None else None
    return path is not None


def folder() -> Path | None:
    return _state["folder"]


@functools.cache
def _environment() -> str:
    """Versions of everything whose code is traced, and the sagjax sources' hash.
    Read from the installed packages' metadata: importing optimistix and
    lineax only for their versions would cost a cold command line ~0.2 s."""
    from importlib import metadata

    h = hashlib.sha256()
    for dist in ("jax", "jaxlib", "equinox", "lineax", "optimistix"):
        try:
            version = metadata.version(dist)
        except metadata.PackageNotFoundError:
            version = "?"
        h.update(f"{dist}={version};".encode())
    root = Path(__file__).resolve().parent
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _aval(x) -> str:
    a = jax.typeof(x)
    return f"{a.dtype}{list(a.shape)}{'w' if getattr(a, 'weak_type', False) else ''}"


def artifact_key(name: str, statics: dict, treedef, leaves) -> str:
    """The hex key of one (function, static arguments, argument types, environment)."""
    parts = [
        FORMAT.decode(),
        name,
        repr(sorted(statics.items())),
        str(treedef),
        ",".join(_aval(x) for x in leaves),
        f"x64={bool(jax.config.read('jax_enable_x64'))}",
        f"backend={jax.default_backend()}",
        _environment(),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _read(path: Path, key: str):
    """The deserialized `Exported` in `path`, or None if absent, corrupt or foreign."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    head = FORMAT + b" " + key.encode() + b"\n"
    if not blob.startswith(head):
        return None  # another format, another key (a copied or renamed file), truncated
    try:
        return jax.export.deserialize(bytearray(blob[len(head) :]))
    except Exception:  # corrupt payload: re-export
        return None


def _write(path: Path, key: str, payload: bytes, fmt: bytes = FORMAT) -> None:
    """Write atomically (a reader never sees half a file); an unwritable folder is no error."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(fmt + b" " + key.encode() + b"\n" + payload)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass


def _matches(exported, leaves) -> bool:
    """The artifact takes exactly these argument types (a last check on the key)."""
    if len(exported.in_avals) != len(leaves):
        return False
    return all(
        a.shape == jax.typeof(x).shape and a.dtype == jax.typeof(x).dtype
        for a, x in zip(exported.in_avals, leaves, strict=True)
    )


def _unguaranteed_targets(message: str) -> list[str]:
    """Custom-call targets that export's compatibility error names (none: another error)."""
    if "custom calls whose targets have no compatibility guarantees" not in message:
        return []
    return sorted(set(re.findall(r"stablehlo\.custom_call @(\w+)\(", message)))


# ----------------------------------------------------------------------------
# Compiled executables beside the exported computations.
#
# Calling an `Exported` still lowers it to MLIR (its StableHLO is read back,
# verified and wrapped in a jit) and hashes the module for JAX's persistent
# cache, whose entry is then read: ~25 ms a computation before its executable
# loads, ~0.5 s of a cold command line. `jax.experimental.serialize_executable`
# writes the XLA executable itself, and reading it back skips all of that.


@functools.cache
def _machine() -> str:
    """The processor a CPU executable was compiled for: XLA targets the host's
    instruction set, so a cache folder copied to another machine must not run
    code whose instructions that CPU lacks (it compiles afresh instead)."""
    try:
        info = Path("/proc/cpuinfo").read_text(errors="replace").splitlines()
    except OSError:
        info = []
    wanted = ("vendor_id", "model name", "flags", "Features", "CPU implementer", "CPU part")
    lines = sorted({line for line in info if line.startswith(wanted)})
    parts = [platform.machine(), platform.processor(), platform.platform(), *lines]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _executable_key(key: str) -> str:
    return hashlib.sha256(f"{EXE_FORMAT.decode()}\n{key}\n{_machine()}".encode()).hexdigest()


def _executable_path(exported_path: Path) -> Path:
    return exported_path.with_suffix(EXE_SUFFIX)


@functools.cache
def _custom_calls_ready() -> bool:
    """Fill jaxlib's LAPACK function table, which it otherwise fills while
    lowering a linear-algebra op: an executable read back without lowering
    would call through empty pointers (a segfault in lineax's QR solve). A
    jaxlib without this hook gets no executables read back."""
    try:
        from jax._src.lib import lapack

        lapack._lapack.initialize()
    except Exception:
        return False
    return True


# Custom-call targets an executable may contain and still be read back: XLA's
# own, and LAPACK's once `_custom_calls_ready` has run. Any other (a host
# callback, a kernel that needs its own set-up) keeps the lowering path.
_SAFE_TARGET = re.compile(r"lapack_\w+|Sharding|SPMDFullToShardShape|SPMDShardToFullShape")


def _custom_call_targets(exported) -> set[str]:
    text = exported.mlir_module()
    return set(re.findall(r"custom_call @(\w+)", text)) | set(
        re.findall(r'call_target_name = "(\w+)"', text)
    )


def _flat_trees(n_in: int, n_out: int):
    """The argument and result structure of `_flat_jit`: the executable's own."""
    return jax.tree.structure((tuple(range(n_in)), {})), jax.tree.structure(list(range(n_out)))


def _read_executable(path: Path, key: str, n_in: int, n_out: int):
    """The loaded executable in `path`, or None if absent, corrupt or foreign."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    head = EXE_FORMAT + b" " + _executable_key(key).encode() + b"\n"
    if not blob.startswith(head) or not _custom_calls_ready():
        return None
    from jax.experimental import serialize_executable

    try:
        return serialize_executable.deserialize_and_load(
            blob[len(head) :], *_flat_trees(n_in, n_out)
        )
    except Exception:  # corrupt payload: compile again
        return None


def _savable(exported) -> bool:
    """Whether its executable may be written: only custom calls known to work read back."""
    try:
        return all(_SAFE_TARGET.fullmatch(t) for t in _custom_call_targets(exported))
    except Exception:
        return False


def _fresh_compilation():
    """A context that compiles without JAX's persistent cache (None: not available).

    An executable that XLA read back from that cache serializes without its
    kernels (the copy fails with "NOT_FOUND: Function ... fusion not found"
    when run), so one to be written is compiled afresh. This is a scoped,
    this-thread-only setting, not the process-wide flag; but JAX decides once
    per process, at its first compilation, whether the persistent cache is in
    use, so that decision is taken first, outside the scope (else a process
    whose first compilation is this one would leave the cache off for good)."""
    try:
        from jax._src import compilation_cache, config

        compilation_cache.is_cache_used(jax.devices()[0].client)
        return config.enable_compilation_cache(False)
    except Exception:
        return None


def _save_executable(compiled, path: Path, key: str, n_in: int, n_out: int) -> None:
    """Write `compiled` (its structure checked against what a reader rebuilds)."""
    from jax.experimental import serialize_executable

    try:
        payload, in_tree, out_tree = serialize_executable.serialize(compiled)
    except Exception:  # this executable cannot be serialized: it is used here only
        return
    if (in_tree, out_tree) != _flat_trees(n_in, n_out):
        return
    _write(path, _executable_key(key), payload, EXE_FORMAT)


def _executable(exported, exported_path: Path, key: str, leaves) -> Callable:
    """A call of `exported` on arguments shaped like `leaves`: its executable
    read from the folder, or compiled (through JAX's persistent cache) and
    written there. The executable takes and returns flat lists."""
    path = _executable_path(exported_path)
    n_in, n_out = len(leaves), exported.out_tree.num_leaves
    compiled = _read_executable(path, key, n_in, n_out)
    if compiled is None:
        lowered = jax.jit(lambda *xs: jax.tree.leaves(exported.call(*xs))).lower(*leaves)
        fresh = _fresh_compilation() if _savable(exported) else None
        if fresh is None:
            compiled = lowered.compile()
        else:
            with fresh:
                compiled = lowered.compile()
            _save_executable(compiled, path, key, n_in, n_out)
    out_tree = exported.out_tree
    return lambda *xs: jax.tree.unflatten(out_tree, compiled(*xs))


class Exportable:
    """A jitted function whose calls go through `jax.export` artifacts when a
    folder is set (see the module docstring). Attributes of the jitted function
    (`lower`, `_cache_size`, ...) are its own."""

    def __init__(self, jitted: Callable, name: str, static_argnames: tuple[str, ...] = ()):
        self._jitted = jitted
        self._name = name
        self._static = tuple(static_argnames)
        self._signature = inspect.signature(jitted)
        functools.update_wrapper(self, jitted)

    def __getattr__(self, attr):
        return getattr(self._jitted, attr)

    def __call__(self, *args, **kwargs):
        if _state["folder"] is None:
            return self._jitted(*args, **kwargs)
        bound = self._signature.bind(*args, **kwargs)
        bound.apply_defaults()
        statics = {k: v for k, v in bound.arguments.items() if k in self._static}
        dynamic = {k: v for k, v in bound.arguments.items() if k not in self._static}
        leaves, treedef = jax.tree.flatten(dynamic)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self._jitted(*args, **kwargs)  # inside another trace: inline as usual
        key = artifact_key(self._name, statics, treedef, leaves)
        call = _loaded.get(key, False)
        if call is False:
            call = self._load_or_export(key, statics, treedef, leaves)
        if call is None:
            return self._jitted(*args, **kwargs)
        try:
            out = call(*leaves)
            if key not in _verified:  # a broken executable fails here, not in the caller
                jax.block_until_ready(out)
                _verified.add(key)
            return out
        except Exception:  # e.g. an artifact XLA rejects: this key takes the plain path now,
            with _lock:  # and the next process exports it afresh
                _loaded[key] = None
            for path in (self._path(key), _executable_path(self._path(key))):
                try:
                    path.unlink(missing_ok=True)
                except OSError:
                    pass
            return self._jitted(*args, **kwargs)

    def _path(self, key: str) -> Path:
        return _state["folder"] / f"{self._name}-{key[:40]}{SUFFIX}"

    def _load_or_export(self, key, statics, treedef, leaves):
        path = self._path(key)
        exported = _read(path, key)
        if exported is not None and not _matches(exported, leaves):
            exported = None
        if exported is None:
            exported, payload = self._export(statics, treedef, leaves)
            if payload is not None:
                _write(path, key, payload)
        call = None if exported is None else _executable(exported, path, key, leaves)
        with _lock:
            _loaded[key] = call
        return call

    def _export(self, statics, treedef, leaves):
        fn = self._jitted

        def flat(*xs):
            return fn(**statics, **jax.tree.unflatten(treedef, xs))

        # Export refuses custom calls without a cross-version compatibility
        # guarantee (LAPACK's QR in lineax, say). An artifact here is read only
        # by the jaxlib that wrote it (its version is in the key), so that
        # guarantee is not needed: allow the targets export names, and retry.
        checks: list = []
        for _ in range(4):
            try:
                exported = jax.export.export(jax.jit(flat), disabled_checks=checks)(*leaves)
                break
            except ValueError as e:
                targets = _unguaranteed_targets(str(e))
                if not targets:
                    return None, None
                checks += [jax.export.DisabledSafetyCheck.custom_call(t) for t in targets]
            except Exception:  # not exportable (a host callback, say)
                return None, None
        else:
            return None, None
        try:
            return exported, bytes(exported.serialize())
        except Exception:  # an output type export cannot name: usable here, not saved
            return exported, None


def jit(fun: Callable | None = None, *, static_argnames: tuple[str, ...] = ()):
    """`jax.jit` whose calls may go through exported artifacts: `@jit(static_argnames=...)`
    on a module-level function, or `jit(f)`. Named by module and qualified name."""

    def wrap(f):
        name = re.sub(r"[^\w.]", "_", f"{f.__module__.removeprefix('sagjax.')}.{f.__qualname__}")
        return Exportable(jax.jit(f, static_argnames=static_argnames), name, static_argnames)

    return wrap if fun is None else wrap(fun)


def register_constant_node(example, serialized_name: str) -> None:
    """Let `jax.export` name the pytree type of `example` in a serialized output.

    Export serializes only built-in containers unless told how to write a
    custom node's auxiliary data. For a type whose auxiliary data never varies
    (an `eqx.Module` without static fields: `RefineOut`; optimistix's RESULTS
    items) it is written as nothing and read back as `example`'s; any other
    value refuses to serialize, and that computation is then used in this
    process only, not saved.
    """
    nodetype, aux = jax.tree.structure(example).node_data()

    def serialize(a) -> bytes:
        if a != aux:
            raise ValueError(f"{serialized_name}: auxiliary data differs from the registered one")
        return b""

    jax.export.register_pytree_node_serialization(
        nodetype,
        serialized_name=serialized_name,
        serialize_auxdata=serialize,
        deserialize_auxdata=lambda _: aux,
    )


def to_device(x):
    """`jnp.asarray(x)` (same dtype, same weak type) without an XLA compilation.

    For a NumPy array or scalar, `jnp.asarray` runs a tiny jitted identity,
    lowered and compiled (or read from the persistent cache) once per shape
    and dtype in every process, ~20 of them in one measurement;
    `jax.device_put` copies the buffer with no computation. For eager call
    sites only (under a trace `jnp.asarray` is what inlines).
    """
    return jax.device_put(x)


def clear_memory() -> None:
    """Forget the computations loaded in this process (tests; files stay)."""
    with _lock:
        _loaded.clear()
        _verified.clear()
