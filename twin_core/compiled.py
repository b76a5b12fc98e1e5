"""CasADi functions compiled once (gcc through CasADi's JIT) and cached on disk, keyed by the code
they generate.

A function's key is the SHA-256 of its symbolic expression graph as CasADi serialises it (what the
C code is generated from), of the options it is built with (the Functions among them by their own
graphs, scratch directories left out), of the compiler and its flags, and of CasADi's version: a
change to any equation, layout or option gives another file, a change to a comment or a cache
directory none. A process loads the file when it is there (milliseconds) and otherwise compiles
and writes it (atomically: concurrent builders never see half a file). Without a compiler
(``jit=False``) the same expressions run in CasADi's virtual machine.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import shutil
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("twin_core.compiled")

#: what CasADi's JIT compiles with
COMPILER = "gcc"
COMPILER_FLAGS = ("-O2",)


def _jit_from_environment() -> bool:
    env = os.environ.get("ASV_TWIN_NMPC_JIT")
    if env is not None:
        return env.strip().lower() not in ("0", "false", "no", "off", "")
    return shutil.which(COMPILER) is not None


def _cache_dir_from_environment() -> Path:
    return Path(os.environ.get("ASV_TWIN_CACHE_DIR") or Path.home() / ".cache" / "asv-twin")


@dataclass(frozen=True)
class CompileConfig:
    """Whether to compile (``jit``: gcc through CasADi's JIT; default: where gcc is, unless
    ``ASV_TWIN_NMPC_JIT`` says 0/false/off) and where the compiled functions are cached
    (``cache_dir``; default ``ASV_TWIN_CACHE_DIR``, else ~/.cache/asv-twin). The library's one
    reader of the environment: the configs that compile (the NMPC's, the replay kernel's) take
    their defaults from here."""

    jit: bool = field(default_factory=_jit_from_environment)
    cache_dir: Path = field(default_factory=_cache_dir_from_environment)


def jit_options(name: str) -> dict[str, Any]:
    """CasADi's JIT options: gcc with :data:`COMPILER_FLAGS`, scratch files in the temp dir (not
    where the process runs), the binary embedded in the function (it saves and loads whole)."""
    return {
        "jit": True,
        "compiler": "shell",
        "jit_options": {
            "compiler": COMPILER,
            "flags": list(COMPILER_FLAGS),
            "verbose": False,
            "directory": os.path.join(tempfile.gettempdir(), ""),
        },
        "jit_name": f"{name}_jit",
        "jit_temp_suffix": True,
        "jit_serialize": "embed",
    }


def _option_text(value: Any) -> str:
    """An option's part of the key: a CasADi Function by its serialised graph, containers
    element by element, anything else by its repr; the JIT's scratch directory not at all."""
    import casadi as ca

    if isinstance(value, ca.Function):
        return hashlib.sha256(value.serialize().encode()).hexdigest()
    if isinstance(value, dict):
        items = sorted((k, v) for k, v in value.items() if k != "directory")
        return "{" + ",".join(f"{k}:{_option_text(v)}" for k, v in items) + "}"
    if isinstance(value, list | tuple):
        return "[" + ",".join(_option_text(v) for v in value) + "]"
    return repr(value)


def code_key(graph: Any, options: dict[str, Any]) -> str:
    """The cache key (16 hex digits) of a function built from ``graph`` (a CasADi Function of the
    expressions the generated code computes) with ``options``."""
    import casadi as ca

    digest = hashlib.sha256()
    digest.update(graph.serialize().encode())
    digest.update(_option_text(options).encode())
    digest.update(f"{COMPILER} {' '.join(COMPILER_FLAGS)} casadi {ca.__version__}".encode())  # type: ignore[attr-defined]
    return digest.hexdigest()[:16]


_LOCK = threading.Lock()


@contextlib.contextmanager
def _builder_lock(path: Path) -> Iterator[None]:
    """One builder of ``path`` at a time, across processes (an advisory lock on ``<path>.lock``):
    the others wait for its file, then load it. Where the lock cannot be had (a read-only cache),
    each builds its own."""
    import fcntl

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(path.with_name(path.name + ".lock"), "w")  # noqa: SIM115 - closed below
    except OSError:
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield


def load_or_build(path: Path, build: Callable[[], Any], what: str) -> Any:
    """The function cached at ``path``, or ``build()``'s (then written there; a file that will
    not load is rebuilt and replaced, one that cannot be written is only logged)."""
    import casadi as ca

    with _LOCK, _builder_lock(path):
        if path.exists():
            try:
                return ca.Function.load(str(path))
            except Exception as exc:  # noqa: BLE001 - a corrupt cache entry is rebuilt
                log.warning("ignoring unreadable cached %s %s: %s", what, path, exc)
        built = build()
        try:
            tmp = path.with_suffix(f".tmp{os.getpid()}.{threading.get_ident()}")
            built.save(str(tmp))
            os.replace(tmp, path)
        except OSError as exc:
            log.warning("could not cache the compiled %s at %s: %s", what, path, exc)
        return built


class Buffered:
    """A CasADi Function evaluated on buffers bound once (CasADi's FunctionBuffer: no argument
    conversion per call; what it saves: docs/design-notes.md): ``inputs``
    and ``outputs`` hold each argument's and result's nonzeros (column-major), by name; set the
    inputs, :meth:`evaluate`, read the outputs (overwritten by the next evaluation)."""

    def __init__(self, function: Any) -> None:
        self._buffer, self._evaluate = function.buffer()
        self.inputs = {name: np.zeros(function.nnz_in(i)) for i, name in enumerate(function.name_in())}
        self.outputs = {name: np.zeros(function.nnz_out(i)) for i, name in enumerate(function.name_out())}
        for i, name in enumerate(function.name_in()):
            self._buffer.set_arg(i, self.inputs[name].data)
        for i, name in enumerate(function.name_out()):
            self._buffer.set_res(i, self.outputs[name].data)

    def evaluate(self) -> int:
        """One evaluation; its return code (0: success)."""
        self._evaluate()
        return int(self._buffer.ret())
