"""Stand-in networks for exercising the closed loop without the trained ones (tests, benchmarks).

The closed-loop controllers ``mr_viscous`` and ``nn_mrc`` need an inverse damper network and an F+NS
reference network. The project trains those with its own Levenberg-Marquardt NARX trainer
(``python -m sysid.fit inverse|reference``). Until they are plugged in, these functions fit small
stand-ins in a few seconds (a 2 x 10 tanh network fitted by full-batch L-BFGS in torch on at most 8000
rows) so that the loop, the tests and the report can
be exercised. Results obtained with them are labelled as stand-in results everywhere.

Inverse stand-in (paper eq. 6)
    Inputs ``|v(k..k-3)|``, ``|f(k..k-3)|``, output the commanded current ``i(k)`` [A], clipped to
    ``[0, 2]``. Training data: the Table 1 damper simulated at 1 kHz under a random multi-sine stroke
    (0.6-1.6 Hz, up to 12 mm) with a random piecewise-constant current (0-2 A, held 30-300 ms).
Reference stand-in (paper section 3.2)
    Inputs ``x(k - j d)``, ``v(k - j d)`` for ``j = 0..5`` (``d = lag_step`` samples, default 1), output the
    gain-normalised F+NS force ``f_ref / g = (Ahat sgn(v) - x) / 2`` [m] for harmonic motion over a grid of
    amplitudes (0.5-15 mm) and frequencies (0.9-1.3 f1). With ``d = 1`` the six samples span 5 ms, so the
    network effectively learns ``Ahat(x, v)`` averaged over the training frequencies; wider spacings
    (``d`` = 3-20 tried) fit the harmonic training data as well but extrapolate badly to the non-harmonic
    closed-loop motion (desired-force spikes of several hundred N, irregular response).
"""

from __future__ import annotations

import numpy as np

from sysid.control.policy import MLPPolicy
from sysid.models.bouc_wen import ClassicBoucWen

__all__ = ["standin_inverse", "standin_reference"]

_CACHE: dict[tuple, MLPPolicy] = {}


def _cached(key: tuple, build):
    """The fits are deterministic: reuse one per process and argument set (the policies are immutable)."""
    if key not in _CACHE:
        _CACHE[key] = build()
    return _CACHE[key]


def _fit_mlp(X: np.ndarray, y: np.ndarray, hidden: tuple[int, ...], seed: int, max_iter: int,
             max_rows: int = 8000):
    """Fit a tanh MLP by full-batch L-BFGS (torch, float64, one thread) on min-max normalised data.

    At most ``max_rows`` rows (drawn with ``seed``) are used, so a fit takes a few seconds.
    """
    import torch

    rng = np.random.default_rng(seed)
    if X.shape[0] > max_rows:
        keep = np.sort(rng.choice(X.shape[0], max_rows, replace=False))
        X, y = X[keep], y[keep]
    lo, hi = X.min(axis=0), X.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    ylo, yhi = float(y.min()), float(y.max())
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        gen = torch.Generator().manual_seed(int(seed))
        Xn = torch.tensor(2.0 * (X - lo) / span - 1.0)
        yn = torch.tensor(2.0 * (y - ylo) / (yhi - ylo) - 1.0)
        params = []
        d = X.shape[1]
        for h in (*hidden, 1):
            bound = 1.0 / np.sqrt(d)
            W = ((torch.rand(h, d, generator=gen, dtype=torch.float64) * 2 - 1) * bound).requires_grad_()
            b = ((torch.rand(h, generator=gen, dtype=torch.float64) * 2 - 1) * bound).requires_grad_()
            params.append((W, b))
            d = h

        def forward(a):
            for li, (W, b) in enumerate(params):
                a = a @ W.T + b
                if li < len(params) - 1:
                    a = torch.tanh(a)
            return a[:, 0]

        opt = torch.optim.LBFGS([p for wb in params for p in wb], lr=1.0, max_iter=max_iter, history_size=50,
                                tolerance_grad=1e-10, tolerance_change=1e-14, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = ((forward(Xn) - yn) ** 2).mean()
            loss.backward()
            return loss

        opt.step(closure)
        layers = [(W.detach().numpy().copy(), b.detach().numpy().copy()) for W, b in params]
    finally:
        torch.set_num_threads(threads)
    return layers, lo, hi, ylo, yhi


def standin_inverse(*, seed: int = 0, duration: float = 40.0, hidden: tuple[int, ...] = (10, 10),
                    max_iter: int = 300, damper: ClassicBoucWen | None = None, dt: float = 1e-3,
                    i_max: float = 2.0) -> MLPPolicy:
    """Fit a stand-in inverse damper network (module docstring).

    Parameters
    ----------
    seed : int
        Seed of the training data and of the network initialisation.
    duration : float
        Length of the simulated training record [s].
    hidden : tuple of int
        Hidden layer sizes (tanh).
    max_iter : int
        L-BFGS iterations.
    damper : ClassicBoucWen, optional
        Default the paper's Table 1 damper.
    dt : float
        Sample interval [s].
    i_max : float
        Output clip [A].

    Returns
    -------
    MLPPolicy
        Inputs ``v``, ``f`` (abs, lags 0-3), output ``i``.
    """
    if damper is None:
        key = ("inverse", seed, duration, tuple(hidden), max_iter, dt, i_max)
        return _cached(key, lambda: standin_inverse(seed=seed, duration=duration, hidden=hidden, max_iter=max_iter,
                                                    damper=ClassicBoucWen.table1(), dt=dt, i_max=i_max))
    rng = np.random.default_rng(seed)
    dm = damper
    n = int(round(duration / dt))
    t = np.arange(n) * dt
    x = np.zeros(n)
    v = np.zeros(n)
    for _ in range(4):
        f = rng.uniform(0.6, 1.6)
        a = rng.uniform(0.5e-3, 4e-3)
        ph = rng.uniform(0, 2 * np.pi)
        env = 1.0 + 0.5 * np.sin(2 * np.pi * rng.uniform(0.02, 0.1) * t + rng.uniform(0, 2 * np.pi))
        x += a * env * np.sin(2 * np.pi * f * t + ph)
    v = np.gradient(x, dt)
    cur = np.empty(n)
    k = 0
    while k < n:
        hold = int(rng.uniform(0.03, 0.3) / dt)
        level = rng.uniform(0.0, i_max) if rng.random() > 0.2 else 0.0
        cur[k:k + hold] = level
        k += hold
    force = dm.simulate(dt, x, v, cur).force
    pol_feats = {"v": np.abs(v), "f": np.abs(force)}
    cols = []
    for name in ("v", "f"):
        for lag in range(4):
            col = np.zeros(n)
            col[lag:] = pol_feats[name][: n - lag]
            cols.append(col)
    X = np.column_stack(cols)[3:]
    y = cur[3:]
    layers, lo, hi, ylo, yhi = _fit_mlp(X, y, hidden, seed, max_iter)
    return MLPPolicy.from_lags(
        layers=layers, inputs=["v", "f"], lags={"v": [0, 1, 2, 3], "f": [0, 1, 2, 3]},
        transforms={"v": "abs", "f": "abs"}, lag_step=1, x_min=lo, x_max=hi, y_min=ylo, y_max=yhi,
        clip=(0.0, i_max), output="i", dt=dt, name="stand-in inverse (torch L-BFGS)",
    )


def standin_reference(omega1: float, *, seed: int = 0, lag_step: int = 1, hidden: tuple[int, ...] = (10, 10),
                      max_iter: int = 300, dt: float = 1e-3, amplitudes=None, ratios=None) -> MLPPolicy:
    """Fit a stand-in F+NS reference network (module docstring).

    Parameters
    ----------
    omega1 : float
        First natural frequency of the frame [rad/s]; training frequencies are ``ratios * omega1``.
    seed : int
        Seed (random phases, network initialisation).
    lag_step : int
        Spacing of the six lags [samples].
    hidden : tuple of int
    max_iter : int
    dt : float
        Sample interval [s].
    amplitudes : array_like, optional
        Training amplitudes [m]; default 12 values over 0.5-15 mm.
    ratios : array_like, optional
        Training frequency ratios; default 9 values over 0.9-1.3.

    Returns
    -------
    MLPPolicy
        Inputs ``x``, ``v`` (lags 0-5 times ``lag_step``), output ``f`` = ``f_ref / g`` [m].
    """
    if amplitudes is None and ratios is None:
        key = ("reference", float(omega1), seed, lag_step, tuple(hidden), max_iter, dt)
        return _cached(key, lambda: standin_reference(
            omega1, seed=seed, lag_step=lag_step, hidden=hidden, max_iter=max_iter, dt=dt,
            amplitudes=np.geomspace(0.5e-3, 15e-3, 12), ratios=np.linspace(0.9, 1.3, 9)))
    rng = np.random.default_rng(seed)
    amps = np.geomspace(0.5e-3, 15e-3, 12) if amplitudes is None else np.asarray(amplitudes, float)
    rats = np.linspace(0.9, 1.3, 9) if ratios is None else np.asarray(ratios, float)
    Xs, ys = [], []
    lags = np.arange(6) * lag_step
    for A in amps:
        for r in rats:
            om = r * omega1
            n = 600
            t = rng.uniform(0, 2 * np.pi / om, n)
            ph = om * t
            X = np.empty((n, 12))
            for j, d in enumerate(lags):
                X[:, j] = A * np.sin(ph - om * d * dt)
                X[:, 6 + j] = A * om * np.cos(ph - om * d * dt)
            Xs.append(X)
            ys.append(0.5 * (A * np.sign(X[:, 6]) - X[:, 0]))
    X = np.vstack(Xs)
    y = np.concatenate(ys)
    layers, lo, hi, ylo, yhi = _fit_mlp(X, y, hidden, seed, max_iter)
    return MLPPolicy.from_lags(
        layers=layers, inputs=["x", "v"], lags={"x": list(range(6)), "v": list(range(6))}, lag_step=lag_step,
        x_min=lo, x_max=hi, y_min=ylo, y_max=yhi, output="f", dt=dt,
        name=f"stand-in reference (torch L-BFGS, lag_step {lag_step})",
    )
