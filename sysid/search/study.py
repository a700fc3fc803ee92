"""Optuna studies for sysid: storage selection, search-space bookkeeping, resumption and workers.

Storage
-------
* embedded (default): an optuna journal file ``DIR/study.journal``; several local processes may share it
  (file lock). A killed run resumes with the same command: finished trials stay, the trial count continues,
  and trials left RUNNING by a dead local process are marked FAIL (reason recorded).
* shared: any SQLAlchemy URL optuna's RDB storage accepts, e.g. ``postgresql://user:pw@host:5432/db``.
  Any number of workers on any number of machines run the same command against it. Stale trials of dead
  workers are failed by optuna's heartbeat (60 s interval, 120 s grace).

The search space is stored in the study (``user_attrs['search_space']``): reopening a study with another
space is refused, so results of different searches never mix.
"""

from __future__ import annotations

import json
import math
import os
import socket
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from sysid._errors import SysidError

__all__ = [
    "SearchError",
    "open_study",
    "suggest",
    "storage_from_url",
    "recover_stale_trials",
    "study_summary",
    "optimize",
]

FINISHED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)


class SearchError(SysidError, ValueError):
    """A search cannot start: bad storage URL, unreachable database, mismatched study, bad budget."""


def storage_from_url(url: str | None, out_dir: str | os.PathLike) -> tuple[Any, str]:
    """Build the optuna storage for ``url`` (None: journal file under ``out_dir``).

    Returns
    -------
    storage, description
        The storage object and a printable description (password removed).
    """
    if url is None:
        path = Path(out_dir) / "study.journal"
        path.parent.mkdir(parents=True, exist_ok=True)
        backend = optuna.storages.journal.JournalFileBackend(str(path))
        return optuna.storages.JournalStorage(backend), f"journal:{path}"
    if url.startswith("journal:"):
        p = Path(url[len("journal:"):])
        p.parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(p))), url
    from sqlalchemy.engine import make_url

    try:
        u = make_url(url)
    except Exception:
        raise SearchError(
            f"malformed storage URL '{url}'; use e.g. postgresql://user:password@host:5432/dbname or "
            "sqlite:///path/study.db (or leave --storage out for a journal file under --out)"
        ) from None
    safe = u.render_as_string(hide_password=True)
    kwargs: dict[str, Any] = {}
    if u.get_backend_name() == "postgresql":
        kwargs = {"connect_args": {"connect_timeout": 10}, "pool_pre_ping": True}
    try:
        storage = optuna.storages.RDBStorage(
            url, engine_kwargs=kwargs or None, heartbeat_interval=60, grace_period=120,
            failed_trial_callback=None,
        )
    except ModuleNotFoundError as exc:
        raise SearchError(
            f"storage {safe} needs the database driver '{exc.name}'; pip install psycopg2-binary "
            "(or mr-sysid[postgres])"
        ) from None
    except Exception as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SearchError(
            f"cannot open storage {safe}: {msg}; check the host, port, database and credentials"
        ) from None
    return storage, safe


def _space_json(space: Mapping[str, Any]) -> str:
    return json.dumps(space, sort_keys=True)


def open_study(
    study_name: str,
    storage: Any,
    space: Mapping[str, Any],
    *,
    seed: int = 0,
    pruner: str = "median",
    direction: str = "minimize",
    worker: int = 0,
    extra_attrs: Mapping[str, Any] | None = None,
) -> optuna.Study:
    """Create or reopen a study; refuse to reopen one with a different search space.

    Parameters
    ----------
    study_name : str
    storage : optuna storage
    space : mapping
        Search space (see :func:`suggest`); stored in the study.
    seed : int
        TPE sampler seed; worker ``k`` uses ``seed + k`` so parallel workers do not propose the same points.
    pruner : {'median', 'halving', 'none'}
    """
    if pruner == "median":
        pr: optuna.pruners.BasePruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=3)
    elif pruner == "halving":
        pr = optuna.pruners.SuccessiveHalvingPruner(min_resource=3, reduction_factor=3)
    elif pruner == "none":
        pr = optuna.pruners.NopPruner()
    else:
        raise SearchError(f"unknown pruner '{pruner}'; use median, halving or none")
    sampler = optuna.samplers.TPESampler(seed=seed + worker, n_startup_trials=8, multivariate=True)
    existing = {s.study_name for s in optuna.study.get_all_study_summaries(storage, include_best_trial=False)}
    if study_name in existing:
        study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler, pruner=pr)
        old = study.user_attrs.get("search_space")
        if old is not None and old != _space_json(space):
            raise SearchError(
                f"study '{study_name}' already exists with another search space; choose a new --study name "
                "or a new --out folder (the existing study was left untouched)"
            )
        return study
    study = optuna.create_study(study_name=study_name, storage=storage, sampler=sampler, pruner=pr,
                                direction=direction, load_if_exists=True)
    study.set_user_attr("search_space", _space_json(space))
    for k, v in (extra_attrs or {}).items():
        study.set_user_attr(k, v)
    return study


def suggest(trial: optuna.Trial, space: Mapping[str, Any]) -> dict[str, Any]:
    """Draw parameters from a search-space spec.

    Spec entries: ``{"type": "int", "low", "high", "step"?, "log"?}``, ``{"type": "float", "low", "high",
    "log"?}``, ``{"type": "categorical", "choices": [...]}``. Names may depend on others through
    ``"when": {"name": value}`` or ``"when_ge": {"name": k}`` (drawn only if the condition holds).
    """
    out: dict[str, Any] = {}
    for name, spec in space.items():
        cond = spec.get("when", {})
        if any(out.get(k) != v for k, v in cond.items()):
            continue
        cond_ge = spec.get("when_ge", {})
        if any(out.get(k, -math.inf) < v for k, v in cond_ge.items()):
            continue
        t = spec["type"]
        if t == "int":
            out[name] = trial.suggest_int(name, spec["low"], spec["high"], step=spec.get("step", 1),
                                          log=spec.get("log", False))
        elif t == "float":
            out[name] = trial.suggest_float(name, spec["low"], spec["high"], log=spec.get("log", False))
        elif t == "categorical":
            out[name] = trial.suggest_categorical(name, spec["choices"])
        else:
            raise SearchError(f"unknown parameter type '{t}' for '{name}'")
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover_stale_trials(study: optuna.Study) -> int:
    """Mark RUNNING trials of dead processes on this host as FAIL (reason in ``fail_reason``).

    Needed for the journal storage, which has no heartbeat. Returns the number of trials recovered.
    """
    host = socket.gethostname()
    n = 0
    storage = study._storage
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if t.user_attrs.get("host") == host and not _alive(int(t.user_attrs.get("pid", -1))):
            storage.set_trial_user_attr(t._trial_id, "fail_reason", "interrupted: its worker process died")
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            n += 1
    return n


def study_summary(study: optuna.Study, storage_desc: str) -> dict[str, Any]:
    """The ``search`` block of card.json."""
    trials = study.get_trials(deepcopy=False)
    states = [t.state for t in trials]
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    best = min(complete, key=lambda t: t.value) if complete else None
    return {
        "study": study.study_name,
        "storage": storage_desc,
        "n_trials": len(trials),
        "n_complete": states.count(TrialState.COMPLETE),
        "n_pruned": states.count(TrialState.PRUNED),
        "n_failed": states.count(TrialState.FAIL),
        "best_params": dict(best.params) if best else None,
        "best_value": best.value if best else None,
        "best_trial": best.number if best else None,
        "fail_reasons": {t.number: t.user_attrs.get("fail_reason", "") for t in trials if t.state == TrialState.FAIL},
    }


def optimize(
    study: optuna.Study,
    objective: Callable[[optuna.Trial], float],
    n_trials: int,
    *,
    timeout: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> None:
    """Run trials until the study holds ``n_trials`` finished trials (all workers together) or timeout.

    Exceptions and non-finite values inside ``objective`` make the trial FAIL with the reason stored in
    the trial's ``fail_reason`` attribute; they never stop the study.
    """
    if n_trials < 1:
        raise SearchError(f"--trials must be at least 1, got {n_trials}")
    host, pid = socket.gethostname(), os.getpid()

    def wrapped(trial: optuna.Trial) -> float:
        trial.set_user_attr("host", host)
        trial.set_user_attr("pid", pid)
        try:
            value = float(objective(trial))
        except optuna.TrialPruned:
            raise
        except Exception as exc:  # a failed trial, never a crashed study
            trial.set_user_attr("fail_reason", f"{type(exc).__name__}: {exc}"[:500])
            return float("nan")
        if not math.isfinite(value):
            trial.set_user_attr("fail_reason", f"objective returned {value} (diverged)")
        return value

    def stop_when_done(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        done = len(study.get_trials(deepcopy=False, states=FINISHED))
        if progress is not None:
            v = "-" if trial.value is None else f"{trial.value:.4g}"
            best = "-"
            try:
                best = f"{study.best_value:.4g}"
            except ValueError:
                pass
            progress(f"trial {trial.number} {trial.state.name.lower()} value {v}; {done}/{n_trials} done, best {best}")
        if done >= n_trials:
            study.stop()

    remaining = n_trials - len(study.get_trials(deepcopy=False, states=FINISHED))
    if remaining <= 0:
        return
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study.optimize(wrapped, n_trials=remaining, timeout=timeout, callbacks=[stop_when_done],
                   gc_after_trial=False)
