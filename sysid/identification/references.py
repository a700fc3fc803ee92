"""Reference models a bundled campaign ships beside its records, shown next to a fit in its card.

A campaign's ``manifest.json`` may hold a published fit (``thesis_parameters``: a 12-parameter Spencer vector in
the convention of :meth:`~sysid.models.bouc_wen.SpencerBoucWen.from_thesis_vector`) or the parameters its
synthetic records were generated with (``true_parameters``, with ``model``). Which field a manifest has, not its
name, decides what is compared.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["References", "dataset_references"]


@dataclass
class References:
    """Models to compare a fit with: label -> simulator, label -> note, and the true model (synthetic data)."""

    models: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    truth: Any = None


def _thesis_note(name: str) -> str:
    return ("the UTFSM thesis's own 12-parameter Spencer fit (M. Quiroz, 2022; A = 300, n = 2, beta = gamma, "
            f"no current filter), `SpencerBoucWen.from_thesis_vector(manifest('{name}')['thesis_parameters'])`, "
            "simulated on the same records with the same integrator. The thesis scored RMSE / max|F_measured| "
            "over the record; both figures are given.")


def dataset_references(dataset: str | None, model: str) -> References:
    """The reference models of a bundled campaign for a fit of ``model`` (``'classic'`` or ``'spencer'``).

    Parameters
    ----------
    dataset : str or None
        A bundled campaign (:func:`sysid.datasets.manifest`); None (a user's files): no references.
    model : {'classic', 'spencer'}
        The model being fitted: a true model of the same class becomes ``truth`` (recovered-vs-true table and
        noise floor), of another class a reference beside the fit.
    """
    if not dataset:
        return References()
    from sysid.datasets import manifest
    from sysid.models.bouc_wen import ClassicBoucWen, SpencerBoucWen

    man = manifest(dataset)
    if "thesis_parameters" in man:
        th = SpencerBoucWen.from_thesis_vector(man["thesis_parameters"])
        return References({"thesis": th}, {"thesis": _thesis_note(man.get("name", dataset))})
    if "true_parameters" in man:
        cls = {"ClassicBoucWen": ClassicBoucWen, "SpencerBoucWen": SpencerBoucWen}[man.get("model", "ClassicBoucWen")]
        truth = cls(**man["true_parameters"])
        note = {"true model": "the parameters the synthetic data were generated with, simulated from the noisy "
                              "measured motion: the noise floor"}
        if (model == "classic") == (cls is ClassicBoucWen):
            return References({}, note, truth)
        return References({"true model": truth}, note)
    return References()
