"""Compiled CasADi kernels for :mod:`experts.mcp.solver`: zero-copy calls and an on-disk cache of gcc builds.

A :class:`Kernel` binds a CasADi Function once to preallocated numpy arrays (``Function.buffer``), so a call
from the solver's hot loop costs ~2 µs of Python instead of ~70 µs for ``fun(*args)`` with DM conversions.
:func:`compile_kernels` generates C for several Functions into one shared library, keyed by the SHA-256 of
the generated source, so a process reuses a library built by an earlier one.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

_CFLAGS = ("-O1", "-fPIC", "-shared")
# -O1: on the scenario-2 closed-loop warm solves with CasADi's QR, -O2 and -O3 were only 1.07× and 1.06× faster (the
# sparse QR's indirect indexing does not vectorise) for 1.6× and 2.2× the compile time of the first solve; the sparse
# LU's factorisation and refactorisation ran within 6 % of -O1 at -O2 and -O3 as well.


class Kernel:
    """A CasADi Function bound once to preallocated numpy arrays, so a call allocates nothing.

    CasADi's ``Function.buffer`` keeps raw pointers to the arrays: they must be written in place, never
    rebound.
    """

    def __init__(self, fun: ca.Function, args: list[np.ndarray]) -> None:
        self.out = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        self._buffer, self._eval = fun.buffer()
        for i, array in enumerate(args):
            self._buffer.set_arg(i, array.data)  # type: ignore[call-arg]  # the stub wants a size; the binding does not
        for i, array in enumerate(self.out):
            self._buffer.set_res(i, array.data)  # type: ignore[call-arg]

    def __call__(self) -> bool:
        """Evaluate; ``False`` if CasADi reports a failure (e.g. a singular factorisation)."""
        try:
            self._eval()
        except RuntimeError:
            return False
        return True


def _default_cache_dir() -> Path:
    return Path(os.environ.get("HRC_MCP_CACHE") or Path.home() / ".cache" / "hrc_game" / "mcp")


def shared_library(source: str, cache_dir: str | None, flags: tuple[str, ...] = _CFLAGS) -> Path | None:
    """Compile C ``source`` with gcc into a shared library cached by the hash of the source; ``None`` on failure.

    Args:
        source: The C source.
        cache_dir: Directory of the libraries; ``None`` uses ``$HRC_MCP_CACHE`` or ``~/.cache/hrc_game/mcp``.
        flags: The compiler flags (part of the cache key).
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    key = hashlib.sha256((source + " ".join(flags) + getattr(ca, "__version__", "")).encode()).hexdigest()[:20]
    directory = Path(cache_dir) if cache_dir else _default_cache_dir()
    library = directory / f"mcp_{key}.so"
    if library.exists():
        return library
    try:
        directory.mkdir(parents=True, exist_ok=True)
        # Compile to a private name and rename: concurrent processes never load a half-written file.
        partial = directory / f"mcp_{key}.{os.getpid()}.so"
        with tempfile.TemporaryDirectory() as tmp:
            c_file = Path(tmp, "mcp_kernels.c")
            c_file.write_text(source)
            command = [gcc, *flags, str(c_file), "-o", str(partial), "-lm"]
            subprocess.run(command, check=True, capture_output=True)
        os.replace(partial, library)
    except (OSError, subprocess.SubprocessError):
        return None
    return library


def compile_kernels(funs: dict[str, ca.Function], cache_dir: str | None) -> dict[str, ca.Function] | None:
    """C code of all kernels in one shared library (:func:`shared_library`); ``None`` on failure."""
    try:
        with tempfile.TemporaryDirectory() as tmp:
            generator = ca.CodeGenerator("mcp_kernels.c", {"with_header": False})
            for fun in funs.values():
                generator.add(fun)
            generator.generate(tmp + os.sep)
            source = Path(tmp, "mcp_kernels.c").read_text()
        library = shared_library(source, cache_dir)
        if library is None:
            return None
        return {name: ca.external(fun.name(), str(library)) for name, fun in funs.items()}
    except (OSError, RuntimeError):
        return None
