r"""The linear solvers of the Newton systems: the project's sparse LU, or a CasADi plugin as the fallback.

Every Newton iteration of :mod:`experts.mcp` solves one unsymmetric sparse system ``A d = b`` whose pattern is fixed
for the life of the solver while its values, and with the active set which rows dominate, change from iteration to
iteration. :class:`SparseLU` exploits that:

- **Ordering.** Columns are ordered once by approximate minimum degree on the pattern of ``AᵀA`` (CasADi's AMD),
  which bounds the fill of ``L`` and ``U`` under any row pivoting (George & Ng, SIAM J. Sci. Stat. Comput. 8(6),
  1987).
- **Factorisation.** Left-looking LU with threshold partial pivoting (Gilbert & Peierls, SIAM J. Sci. Stat.
  Comput. 9(5), 1988), after ``cs_lu`` of CSparse (Davis, *Direct Methods for Sparse Linear Systems*, SIAM 2006);
  the diagonal is kept as the pivot if it is within ``pivot_tol`` of the column's largest entry. An entry that is
  numerically zero (the rows of inactive constraints keep their pattern but only their diagonal) updates nothing,
  so its column operation is skipped, in the triangular solves as well; the result is bitwise the same (up to
  the sign of a zero). A matrix with a NaN or an infinity is refused before any elimination, since a skipped
  operation could be the only one to meet it.
- **Refactorisation.** The next system reuses the pivot order and the patterns of the last factorisation (KLU's
  ``klu_refactor``), which skips the depth-first searches and the pivot search. If every pivot still passes the
  factorisation's threshold (``pivot_tol`` times its column's largest candidate), the result is a threshold-pivoting
  LU of the new matrix, as stable as a factorisation, and is used as it is. If some pivot only passes ``static_tol``,
  it is used if the solution's normwise backward error ``‖b − Ad‖∞ / (‖A‖∞‖d‖∞ + ‖b‖∞)`` is ``≤ accept`` after at
  most one step of iterative refinement (static pivoting with refinement: Li & Demmel, SC 1998; Skeel, Math. Comp.
  35, 1980). Otherwise, or if a pivot fails ``static_tol``, the matrix is factorised afresh.

:meth:`SparseLU.reset` forgets the pivots. :class:`experts.mcp.solver.MCPSolver` calls it at the start of every
solve, so that a solve's result depends only on its inputs and never on the solves before it in the process. A
caller that solves a sequence of nearby problems (the receding-horizon expert) can hand the pivot order of one solve
to the next explicitly (:meth:`SparseLU.pivots`, :meth:`SparseLU.load`): it is then one of the solve's inputs.

On the payload game (scenario 2, n = 380, 2116 nonzeros, 5.1·10³ in ``L + U``) a refactorisation with its solve
takes about a third of the time of CasADi's code-generated sparse QR and a factorisation about as long
(``scripts/bench_solver.py``; the numbers are in ``docs/solver.md``).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from experts.mcp.kernels import Kernel, shared_library

_SOURCE = Path(__file__).with_name("sparse_lu.c")
_INT, _DOUBLE = ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
_INT_ARRAYS = ("Lp", "Li", "Up", "Ui", "pinv", "xi", "mark")
_DOUBLE_ARRAYS = ("Lx", "Ux", "x", "r", "b0")


class _Factors(ctypes.Structure):
    """The ``lu_t`` struct of ``sparse_lu.c`` (field for field)."""

    _fields_ = [
        ("n", ctypes.c_int),
        ("cap", ctypes.c_int),
        ("Ap", _INT),
        ("Ai", _INT),
        ("q", _INT),
        ("Ax", _DOUBLE),
        ("pivot_tol", ctypes.c_double),
        ("static_tol", ctypes.c_double),
        ("accept", ctypes.c_double),
        ("valid", ctypes.c_int),
        *[(name, _INT) for name in _INT_ARRAYS],
        *[(name, _DOUBLE) for name in _DOUBLE_ARRAYS],
        ("lnz", ctypes.c_int),
        ("unz", ctypes.c_int),
        ("stamp", ctypes.c_int),
        ("n_factor", ctypes.c_int),
        ("n_refactor", ctypes.c_int),
        ("n_refine", ctypes.c_int),
    ]


@dataclass(frozen=True, eq=False)
class Pivots:
    """The pivot order and the factor patterns of a :class:`SparseLU` (what a refactorisation reuses).

    Attributes:
        pattern: SHA-1 of the matrix pattern and column order they belong to.
        arrays: ``pinv, Lp, Li, Up, Ui`` (read-only copies).
    """

    pattern: str
    arrays: tuple[np.ndarray, ...]


@functools.lru_cache(maxsize=8)
def load_library(cache_dir: str | None = None) -> ctypes.CDLL | None:
    """The compiled ``sparse_lu.c`` (built once per cache directory and process); ``None`` without gcc."""
    library = shared_library(_SOURCE.read_text(), cache_dir)
    if library is None:
        return None
    try:
        lib = ctypes.CDLL(str(library))
    except OSError:
        return None
    lib.lu_solve.argtypes = [ctypes.POINTER(_Factors), ctypes.c_void_p]
    lib.lu_solve.restype = ctypes.c_int
    return lib


def column_order(sparsity: ca.Sparsity) -> np.ndarray:
    """Approximate minimum degree order of the columns of a square pattern: AMD of the pattern of ``AᵀA``."""
    ones = ca.DM.ones(sparsity)
    return np.asarray(ca.mtimes(ones.T, ones).sparsity().amd(), dtype=np.int32)


class SparseLU:
    """Solves ``A x = b`` in place for the values of ``A`` in a bound array (see the module docstring).

    Args:
        sparsity: The square pattern of ``A`` (CSC, as CasADi stores it).
        values: The bound array of ``A``'s nonzeros in ``sparsity``'s order; read at every :meth:`solve`.
        rhs: The bound right-hand side, overwritten with the solution by :meth:`solve`.
        library: The compiled solver (:func:`load_library`).
        pivot_tol: Factorisation: the diagonal stays the pivot of its column if ``|x_k| ≥ pivot_tol·max_i |x_i|``
            over the column's candidates, in ``(0, 1]`` (``1``: plain partial pivoting).
        static_tol: Refactorisation: a pivot below ``static_tol`` times its column's largest candidate is
            rejected, in ``[0, pivot_tol]``; one below ``pivot_tol`` puts the solve to the backward-error test.
        accept: Normwise backward error above which a factorised (or weakly pivoted refactorised) solve takes one
            step of iterative refinement, and above which the latter is rejected after it, in ``(0, 1)``.

    Raises:
        ValueError: The pattern is not square, or the arrays do not match it.
    """

    def __init__(
        self,
        sparsity: ca.Sparsity,
        values: np.ndarray,
        rhs: np.ndarray,
        library: ctypes.CDLL,
        *,
        pivot_tol: float = 0.1,
        static_tol: float = 1e-8,
        accept: float = 1e-12,
    ) -> None:
        n = sparsity.size1()
        if sparsity.size2() != n:
            raise ValueError(f"sparsity must be square, got {sparsity.size1()}x{sparsity.size2()}")
        if values.shape != (sparsity.nnz(),) or rhs.shape != (n,):
            raise ValueError(f"values must have shape ({sparsity.nnz()},) and rhs ({n},)")
        if not 0.0 < pivot_tol <= 1.0:
            raise ValueError(f"pivot_tol must be in (0, 1], got {pivot_tol!r}")
        if not 0.0 <= static_tol <= pivot_tol:
            raise ValueError(f"static_tol must be in [0, pivot_tol={pivot_tol}], got {static_tol!r}")
        if not 0.0 < accept < 1.0:
            raise ValueError(f"accept must be in (0, 1), got {accept!r}")
        self.n, self._library, self._rhs = n, library, rhs
        self._arrays: dict[str, np.ndarray] = {
            "Ap": np.asarray(sparsity.colind(), dtype=np.int32),
            "Ai": np.asarray(sparsity.row(), dtype=np.int32),
            "q": column_order(sparsity),
            "pinv": np.zeros(n, np.int32),
            "xi": np.zeros(2 * n, np.int32),
            "mark": np.zeros(n, np.int32),
            "Lp": np.zeros(n + 1, np.int32),
            "Up": np.zeros(n + 1, np.int32),
            **{name: np.zeros(n) for name in ("x", "r", "b0")},
        }
        self._factors = _Factors(n=n, pivot_tol=pivot_tol, static_tol=static_tol, accept=accept, valid=0)
        for name in ("Ap", "Ai", "q", "pinv", "xi", "mark", "Lp", "Up", "x", "r", "b0"):
            self._bind(name, self._arrays[name])
        self._bind("Ax", values)
        self._values = values  # the struct holds a raw pointer: keep the array alive
        arrays = self._arrays
        self.pattern = hashlib.sha1(b"".join(arrays[k].tobytes() for k in ("Ap", "Ai", "q"))).hexdigest()
        self._grow(4 * sparsity.nnz() + 2 * n)
        self._pointer = ctypes.byref(self._factors)
        self._rhs_address = rhs.ctypes.data

    def _bind(self, name: str, array: np.ndarray) -> None:
        pointer = _INT if array.dtype == np.int32 else _DOUBLE
        setattr(self._factors, name, array.ctypes.data_as(pointer))

    def _grow(self, capacity: int) -> None:
        """(Re)allocate the factors with room for ``capacity`` nonzeros each; forgets the pivots."""
        for name, dtype in (("Li", np.int32), ("Ui", np.int32), ("Lx", np.float64), ("Ux", np.float64)):
            self._arrays[name] = np.zeros(capacity, dtype)
            self._bind(name, self._arrays[name])
        self._factors.cap = capacity
        self._factors.valid = 0

    def solve(self) -> bool:
        """``rhs ← A⁻¹ rhs``; ``False`` if ``A`` is singular or not finite (``rhs`` is then undefined)."""
        status = self._library.lu_solve(self._pointer, self._rhs_address)
        while status == 2:  # the factors outgrew their arrays: a rare pivot sequence with more fill
            self._grow(2 * int(self._factors.cap))
            self._rhs[:] = self._arrays["b0"]
            status = self._library.lu_solve(self._pointer, self._rhs_address)
        return status == 0

    def reset(self) -> None:
        """Forget the pivot order: the next :meth:`solve` factorises afresh."""
        self._factors.valid = 0

    def pivots(self) -> Pivots | None:
        """A copy of the current pivot order and patterns; ``None`` without a factorisation."""
        f, a = self._factors, self._arrays
        if not f.valid:
            return None
        arrays = (a["pinv"].copy(), a["Lp"].copy(), a["Li"][: f.lnz].copy(), a["Up"].copy(), a["Ui"][: f.unz].copy())
        for array in arrays:
            array.setflags(write=False)
        return Pivots(self.pattern, arrays)

    def load(self, pivots: Pivots) -> bool:
        """Start the next :meth:`solve` from ``pivots`` (a refactorisation).

        Returns:
            ``False`` (and a reset) if they belong to another pattern.
        """
        pinv, Lp, Li, Up, Ui = pivots.arrays
        if pivots.pattern != self.pattern:
            self.reset()
            return False
        if max(len(Li), len(Ui)) + self.n > self._factors.cap:
            self._grow(2 * (max(len(Li), len(Ui)) + self.n))
        a, f = self._arrays, self._factors
        a["pinv"][:], a["Lp"][:], a["Up"][:] = pinv, Lp, Up
        a["Li"][: len(Li)], a["Ui"][: len(Ui)] = Li, Ui
        f.lnz, f.unz, f.valid = len(Li), len(Ui), 1
        return True

    @property
    def counts(self) -> dict[str, int]:
        """Since construction: factorisations, refactorisation attempts and refinement steps."""
        f = self._factors
        return {"factor": int(f.n_factor), "refactor": int(f.n_refactor), "refine": int(f.n_refine)}

    @property
    def fill(self) -> int:
        """Nonzeros of ``L`` and ``U`` of the last factorisation."""
        return int(self._factors.lnz + self._factors.unz)


class PluginSolver:
    """The same interface over a CasADi linear-solver plugin (``qr``, ``ldl`` …), for builds without gcc.

    Args:
        fun: The function of :func:`plugin_function` (possibly compiled).
        values: The bound array of ``A``'s nonzeros.
        rhs: The bound right-hand side, overwritten with the solution.
    """

    def __init__(self, fun: ca.Function, values: np.ndarray, rhs: np.ndarray) -> None:
        self._rhs = rhs
        self._kernel = Kernel(fun, [values, rhs])

    def solve(self) -> bool:
        """``rhs ← A⁻¹ rhs``; ``False`` if the plugin fails or the solution is not finite."""
        if not self._kernel():
            return False
        self._rhs[:] = self._kernel.out[0]
        return bool(np.all(np.isfinite(self._rhs)))

    def reset(self) -> None:
        """Nothing to forget: every call factorises."""


def plugin_function(name: str, sparsity: ca.Sparsity, plugin: str) -> ca.Function:
    """``(A, b) → A⁻¹b`` through a CasADi linear-solver plugin (compiled with the other kernels)."""
    A, b = ca.MX.sym("A", sparsity), ca.MX.sym("b", sparsity.size1())
    return ca.Function(name, [A, b], [ca.solve(A, b, plugin)])


LinearSolver = SparseLU | PluginSolver
"""Either solver: ``solve() → bool`` overwrites the bound right-hand side, ``reset()`` forgets the pivots."""


def make_solver(
    name: str, funs: dict[str, ca.Function], values: np.ndarray, rhs: np.ndarray, library: ctypes.CDLL | None
) -> LinearSolver:
    """The solver of the system whose matrix is the first output of ``funs[name]`` (bound to ``values``).

    :class:`SparseLU` if ``library`` is given, else :class:`PluginSolver` over ``funs[name + "_linsol"]``.
    """
    if library is not None:
        return SparseLU(funs[name].sparsity_out(0), values, rhs, library)
    return PluginSolver(funs[name + "_linsol"], values, rhs)
