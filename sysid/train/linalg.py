"""Linear algebra of the Levenberg-Marquardt step: the Gram accumulator, damped solves, ``trace(A^-1)``.

:class:`_Gram` accumulates ``J^T J``, ``J^T r`` and ``r^T r`` over chunks of Jacobian rows with one
symmetric rank-k update per chunk (BLAS ``syrk`` on CPU), so memory stays ``O(P^2 + chunk * P)``;
the public entry point for a :class:`torch.nn.Module` is :func:`sysid.train.problems.normal_equations`.
"""

from __future__ import annotations

import numpy as np
import torch

__all__: list[str] = []

try:  # BLAS syrk halves the flops of J^T J on CPU
    from scipy.linalg import blas as _blas

    _SYRK = {torch.float64: _blas.dsyrk, torch.float32: _blas.ssyrk}
except Exception:  # pragma: no cover - scipy is a dependency
    _SYRK = {}


class _Gram:
    """Accumulator of ``J^T J``, ``J^T r`` and ``r^T r`` over chunks of Jacobian rows.

    Rows are added as the augmented, parameter-major block ``[J | r]^T`` of shape (P + 1, n),
    so one symmetric rank-k update (BLAS ``syrk`` on CPU, ``addmm`` elsewhere) gives all three.
    """

    def __init__(self, n_params: int, dtype: torch.dtype, device: torch.device) -> None:
        self.p = n_params
        self.dtype = dtype
        self.device = device
        self.use_syrk = device.type == "cpu" and dtype in _SYRK
        q = n_params + 1
        if self.use_syrk:
            np_dt = np.float64 if dtype == torch.float64 else np.float32
            self._g_np = np.zeros((q, q), dtype=np_dt, order="F")
        else:
            self.G = torch.zeros(q, q, dtype=dtype, device=device)

    def add_aug_t(self, A: torch.Tensor) -> None:
        """Add rows given as the augmented block ``A = [J | r]^T`` of shape (P + 1, n), C-contiguous."""
        if self.use_syrk:
            a = A.numpy().T  # (n, P + 1), Fortran-ordered: no copy
            _SYRK[self.dtype](1.0, a, beta=1.0, c=self._g_np, trans=1, lower=0, overwrite_c=1)
        else:
            self.G.addmm_(A, A.T)

    def add_aug(self, R: torch.Tensor) -> None:
        """Add rows given as the augmented block ``R = [J | r]`` of shape (n, P + 1), C-contiguous."""
        if self.use_syrk:
            a = R.numpy().T  # (P + 1, n), Fortran-ordered: no copy
            _SYRK[self.dtype](1.0, a, beta=1.0, c=self._g_np, trans=0, lower=0, overwrite_c=1)
        else:
            self.G.addmm_(R.T, R)

    def add_rows(self, J: torch.Tensor, r: torch.Tensor) -> None:
        """Add rows given as ``J`` of shape (n, P) and residuals ``r`` (n,)."""
        A = torch.empty(self.p + 1, J.shape[0], dtype=self.dtype, device=self.device)
        A[: self.p].copy_(J.T)
        A[self.p].copy_(r)
        self.add_aug_t(A)

    def result(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.use_syrk:  # syrk fills the upper triangle only
            G = torch.from_numpy(np.ascontiguousarray(self._g_np))
            G = torch.triu(G) + torch.triu(G, 1).T
        else:
            G = self.G
        p = self.p
        return G[:p, :p].contiguous(), G[:p, p].clone(), G[p, p].clone()


def _solve_spd(A: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, bool]:
    """Solve ``A x = b`` for symmetric ``A``: Cholesky, least squares if it is not positive definite.

    Returns ``(x, used_fallback)``.
    """
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) == 0:
        return torch.cholesky_solve(b.unsqueeze(1), L).squeeze(1), False
    if A.device.type == "cpu":
        x = torch.linalg.lstsq(A, b.unsqueeze(1), driver="gelsd").solution.squeeze(1)
    else:
        x = torch.linalg.pinv(A, hermitian=True) @ b
    return x, True


def _trace_inv_spd(A: torch.Tensor) -> float:
    """``trace(A^-1)`` of a symmetric positive-definite matrix (pseudo-inverse if it is not)."""
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) != 0:
        return float(torch.trace(torch.linalg.pinv(A, hermitian=True)))
    eye = torch.eye(A.shape[0], dtype=A.dtype, device=A.device)
    Linv = torch.linalg.solve_triangular(L, eye, upper=False)
    return float((Linv * Linv).sum())
