"""Fixed sparsity patterns for a dof partition and the sparse direct solvers.

The pattern of ``K_ff`` (free-free, upper triangle when symmetric) and of
``K_fD`` (free rows, prescribed columns) is computed once from the element dof
map; element matrices are scattered into it with a precomputed position map and
``np.bincount``. The pattern never changes (explicit zeros are kept), so the
symbolic factorization of PARDISO is reused for every refactorization.
"""

from __future__ import annotations

import logging
import os
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["DofPattern", "LinearSolver", "pardiso_available"]

log = logging.getLogger(__name__)


def _name_mkl_rt() -> None:
    """Point pypardiso at the mkl wheel's ``mkl_rt`` through ``PYPARDISO_MKL_RT``.

    Without it pypardiso globs ``sys.prefix`` recursively for the library at import and again
    for the first solver (1.5 s each here, in every process: a run, a sweep worker, a test);
    the wheel's file list names it at once.
    """
    if "PYPARDISO_MKL_RT" in os.environ:
        return
    try:
        files = metadata.files("mkl") or []
    except metadata.PackageNotFoundError:
        return
    for f in files:
        if f.name.startswith("libmkl_rt") or f.name.startswith("mkl_rt"):
            path = Path(str(f.locate())).resolve()
            if path.is_file():
                os.environ["PYPARDISO_MKL_RT"] = str(path)
                return


_name_mkl_rt()
try:  # pragma: no cover - import guard
    import pypardiso as _pypardiso
    from pypardiso.pardiso_wrapper import PyPardisoError as _PardisoError

    _HAVE_PARDISO = True
except Exception:  # noqa: BLE001 - any failure to import means: fall back
    _pypardiso = None
    _PardisoError = RuntimeError
    _HAVE_PARDISO = False


def _pardiso_iparm(mtype: int) -> dict[int, int]:
    """PARDISO's ``iparm`` (1-based) for ``mtype``: MKL's defaults (as a default-mode call
    reports them) but iterative refinement only after perturbed pivots (``iparm(8) = 0``).
    The default, two refinement steps in every solve, tripled a re-solve's cost on the coarse
    hex2 cell (0.083-0.092 s against 0.026-0.032 s, 37k dofs) for a residual at round-off
    either way (8.8e-14 and 8.3e-14 relative)."""
    unsymmetric = mtype == 11
    return {
        1: 1,  # the values below, not the defaults
        2: 3,  # nested dissection ordering, parallel METIS
        8: 0,  # refinement steps: only when pivots were perturbed
        10: 13 if unsymmetric else 8,  # pivot perturbation 1e-13 / 1e-8
        11: int(unsymmetric),  # scaling
        13: int(unsymmetric),  # weighted matching
        21: int(mtype == -2),  # Bunch-Kaufman 1x1 and 2x2 pivots
    }


def _new_pardiso(mtype: int):
    """A PyPardisoSolver with our iparm; the mkl_rt path it found is kept for the next ones
    (where :func:`_name_mkl_rt` found none)."""
    ps = _pypardiso.PyPardisoSolver(mtype=mtype)
    os.environ.setdefault("PYPARDISO_MKL_RT", ps.libmkl._name)
    for i, value in _pardiso_iparm(mtype).items():
        ps.set_iparm(i, value)
    return ps


def pardiso_available() -> bool:
    """True when pypardiso (MKL PARDISO) can be used."""
    return _HAVE_PARDISO


def _sorted_unique(keys: np.ndarray) -> np.ndarray:
    """Sorted unique values by sort + diff (much faster than numpy 2's hash-based unique here)."""
    k = np.sort(keys)
    if len(k) == 0:
        return k
    return k[np.concatenate(([True], k[1:] != k[:-1]))]


class _Block:
    """CSR pattern of one block given by sorted unique keys ``row * ncols + col``."""

    def __init__(self, keys: np.ndarray, nrows: int, ncols: int) -> None:
        self.keys = keys
        self.nrows, self.ncols = nrows, ncols
        rows = keys // ncols
        self.indices = (keys % ncols).astype(np.int32)
        self.indptr = np.searchsorted(rows, np.arange(nrows + 1)).astype(np.int32)

    @property
    def nnz(self) -> int:
        return len(self.keys)

    def locate(self, keys: np.ndarray) -> np.ndarray:
        pos = np.searchsorted(self.keys, keys)
        pos = np.minimum(pos, max(self.nnz - 1, 0))
        if self.nnz == 0 or not np.array_equal(self.keys[pos], keys):
            raise ValueError("entries outside the fixed sparsity pattern")
        return pos

    def matrix(self, data: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.nrows, self.ncols))


class _Scatter:
    """Precomputed map from a stack of small dense matrices to block data arrays."""

    def __init__(self, sel_ff, pos_ff, sel_fd, pos_fd, nnz_ff, nnz_fd):
        self.sel_ff, self.pos_ff, self.sel_fd, self.pos_fd = sel_ff, pos_ff, sel_fd, pos_fd
        self.nnz_ff, self.nnz_fd = nnz_ff, nnz_fd

    def __call__(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = values.reshape(-1)
        ff = np.bincount(self.pos_ff, weights=v[self.sel_ff], minlength=self.nnz_ff)
        fd = np.bincount(self.pos_fd, weights=v[self.sel_fd], minlength=self.nnz_fd)
        return ff, fd


class DofPattern:
    """Free/prescribed partition of the dofs and the fixed patterns of K_ff and K_fD.

    Parameters
    ----------
    edofs : (M, n) int
        Dofs of each element.
    ndof : int
        Number of dofs.
    fixed_dofs : (d,) int
        Prescribed dofs (unique).
    symmetric : bool
        Store the upper triangle of K_ff only.
    inactive : (c,) int, optional
        Dofs that are neither unknown nor prescribed (their values follow others: a mixed
        mesh's constrained nodes); element entries on them must be zero and are dropped.
    """

    def __init__(
        self,
        edofs: np.ndarray,
        ndof: int,
        fixed_dofs: np.ndarray,
        symmetric: bool = True,
        inactive: np.ndarray | None = None,
    ) -> None:
        fixed = np.unique(np.asarray(fixed_dofs, dtype=np.int64))
        if len(fixed) != len(np.asarray(fixed_dofs).ravel()):
            raise ValueError("fixed_dofs contains duplicates")
        if len(fixed) and (fixed[0] < 0 or fixed[-1] >= ndof):
            raise ValueError(f"fixed_dofs must lie in 0..{ndof - 1}")
        self.ndof = ndof
        self.symmetric = symmetric
        self.fixed = np.asarray(fixed_dofs, dtype=np.int64).ravel()  # user order
        mask = np.zeros(ndof, bool)
        mask[self.fixed] = True
        if inactive is not None:
            mask[np.asarray(inactive, dtype=np.int64)] = True
        self.free = np.flatnonzero(~mask)
        self.nf, self.nd = len(self.free), len(self.fixed)
        self.fmap = np.full(ndof, -1, np.int64)
        self.fmap[self.free] = np.arange(self.nf)
        self.dmap = np.full(ndof, -1, np.int64)
        self.dmap[self.fixed] = np.arange(self.nd)
        t0 = time.perf_counter()
        kff, kfd = self._keys(edofs)
        # The whole diagonal is in the pattern, as PARDISO's symmetric types need (a free
        # dof of no element, e.g. an orphan node, would otherwise leave a row empty).
        diag = np.arange(self.nf, dtype=np.int64) * (self.nf + 1)
        self.ff = _Block(_sorted_unique(np.concatenate([kff[kff >= 0], diag])), self.nf, self.nf)
        self.fd = _Block(_sorted_unique(kfd[kfd >= 0]), self.nf, self.nd)
        self.element_scatter = self.scatter_for(edofs, kff, kfd)
        self._cache: dict[int, _Scatter] = {}
        log.info(
            "DofPattern: %d free, %d prescribed dofs, nnz(K_ff)=%d, %.2f s",
            self.nf,
            self.nd,
            self.ff.nnz,
            time.perf_counter() - t0,
        )

    def _keys(self, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = dofs.shape[1]
        r = np.broadcast_to(dofs[:, :, None], (len(dofs), n, n)).ravel()
        c = np.broadcast_to(dofs[:, None, :], (len(dofs), n, n)).ravel()
        rf, cf, cd = self.fmap[r], self.fmap[c], self.dmap[c]
        okff = (rf >= 0) & (cf >= 0)
        if self.symmetric:
            okff &= rf <= cf
        kff = np.where(okff, rf * self.nf + cf, -1)
        kfd = np.where((rf >= 0) & (cd >= 0), rf * max(self.nd, 1) + cd, -1)
        return kff, kfd

    def scatter_for(self, dofs: np.ndarray, kff=None, kfd=None) -> _Scatter:
        """Scatter map for a stack of dense matrices over ``dofs`` (m, n) (entries must be in the pattern)."""
        if kff is None:
            kff, kfd = self._keys(dofs)
        sel_ff = np.flatnonzero(kff >= 0)
        sel_fd = np.flatnonzero(kfd >= 0)
        return _Scatter(
            sel_ff, self.ff.locate(kff[sel_ff]), sel_fd, self.fd.locate(kfd[sel_fd]), self.ff.nnz, self.fd.nnz
        )

    def cached_scatter(self, key: object, dofs: np.ndarray) -> _Scatter:
        """Scatter map cached under ``id(key)`` (e.g. a facet set)."""
        k = id(key)
        if k not in self._cache:
            self._cache[k] = (key, self.scatter_for(dofs))
        return self._cache[k][1]


class LinearSolver:
    """Sparse direct solver for K_ff with a reused symbolic factorization.

    Backends: ``"pardiso"`` (MKL PARDISO via pypardiso on the upper triangle when
    symmetric: Cholesky, mtype 2, for a positive definite matrix, as a stable
    equilibrium's tangent is, else symmetric indefinite, mtype -2; or 11, real
    unsymmetric), ``"scipy"`` (SuperLU ``splu``), ``"auto"`` (pardiso if importable).
    Which factorization a matrix gets depends on that matrix alone, so a resumed run
    repeats the straight run's arithmetic.
    """

    def __init__(self, symmetric: bool = True, backend: str = "auto") -> None:
        if backend not in ("auto", "pardiso", "scipy"):
            raise ValueError(f"linear solver backend = {backend!r}; valid: 'auto', 'pardiso', 'scipy'")
        if backend == "pardiso" and not _HAVE_PARDISO:
            raise ValueError("linear solver backend 'pardiso' requested but pypardiso is not importable")
        self.backend = "pardiso" if (backend in ("auto", "pardiso") and _HAVE_PARDISO) else "scipy"
        self.symmetric = symmetric
        #: PARDISO matrix type of the stored factorization: 2 or -2 (symmetric), 11
        self.mtype = 2 if symmetric else 11
        self._ps: dict[int, Any] = {}  # one PARDISO handle per matrix type, each analysed once
        self._analysed_for: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._A = None
        self._lu = None
        self.t_factor = 0.0
        self.t_solve = 0.0
        self.n_factor = 0

    @property
    def factorized(self) -> bool:
        return self._A is not None

    def factorize(self, A: sp.csr_matrix) -> None:
        """Numerical factorization of ``A`` (upper triangle if symmetric); analysis only on the first call
        or when the pattern object changes."""
        t0 = time.perf_counter()
        self._A = A
        if self.backend == "pardiso":
            if not self.symmetric:
                self._pardiso_factorize(A, 11)
            else:
                try:
                    self._pardiso_factorize(A, 2)
                except _PardisoError as exc:
                    if getattr(exc, "value", None) != -4:  # -4: zero or negative pivot
                        raise
                    # Cholesky met a non-positive pivot: the matrix is indefinite (a load
                    # stiffness, a pressure much larger than the shear modulus).
                    log.debug("K_ff is not positive definite: symmetric indefinite factorization")
                    self._pardiso_factorize(A, -2)
        else:
            full = A + sp.triu(A, k=1).T if self.symmetric else A
            self._lu = spla.splu(full.tocsc())
        self.n_factor += 1
        self.t_factor += time.perf_counter() - t0

    def _pardiso_factorize(self, A: sp.csr_matrix, mtype: int) -> None:
        self.mtype = mtype
        ps = self._ps.get(mtype)
        if ps is None:
            ps = self._ps[mtype] = _new_pardiso(mtype)
        b = np.zeros((A.shape[0], 1))
        old = self._analysed_for.get(mtype)
        if old is None or not (
            (old[0] is A.indptr and old[1] is A.indices)
            or (np.array_equal(old[0], A.indptr) and np.array_equal(old[1], A.indices))
        ):
            ps.set_phase(11)  # symbolic analysis (ordering), once per pattern
            ps._call_pardiso(A, b)
            self._analysed_for[mtype] = (A.indptr, A.indices)
        ps.set_phase(22)
        ps._call_pardiso(A, b)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve with the stored factorization; ``b`` of any real dtype (converted to float64)."""
        if self._A is None:
            raise RuntimeError("solve() before factorize()")
        t0 = time.perf_counter()
        # PARDISO reads the buffer as float64 whatever its dtype: an int8 vector (scipy's
        # LinearOperator probes with one) made it read and write past the array.
        b = np.asarray(b, dtype=np.float64)
        if self.backend == "pardiso":
            ps = self._ps[self.mtype]
            ps.set_phase(33)
            x = ps._call_pardiso(self._A, np.asfortranarray(b.reshape(-1, 1))).ravel()
        else:
            x = self._lu.solve(b)
        self.t_solve += time.perf_counter() - t0
        return x

    @property
    def refinement_steps(self) -> int:
        """Iterative refinement steps of the last PARDISO solve (0 with SuperLU)."""
        if self.backend != "pardiso" or self.mtype not in self._ps:
            return 0
        return int(self._ps[self.mtype].get_iparm(7))

    def release(self) -> None:
        """Free the factorization memory."""
        for ps in self._ps.values():
            ps.free_memory(everything=True)
        self._analysed_for = {}
        self._A = self._lu = None
