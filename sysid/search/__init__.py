"""Hyperparameter search with optuna: studies on embedded or shared storage, NARX objectives."""

from sysid.search.study import SearchError, open_study, optimize, recover_stale_trials, storage_from_url, suggest

__all__ = ["SearchError", "open_study", "optimize", "recover_stale_trials", "storage_from_url", "suggest"]
