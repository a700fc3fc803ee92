"""Loop-trained NN-MRC network pairs written as model folders with their cards.

:func:`train_nn_mrc` runs :class:`sysid.design.loop_training.LoopTraining` for each seed and writes::

    OUT/inverse/model, OUT/inverse/model-seed{k}      inverse networks (first seed: model)
    OUT/reference/model, OUT/reference/model-seed{k}  reference (F+NS) networks, same order
    OUT/card.json, OUT/model_card.md                  the recipe: rounds, scores, stop reasons, spread over seeds

Every network folder holds ``config.json`` + ``weights.npz`` (no pickle), ``card.json`` (its rate ``fs_hz``,
the force history it reads in the loop, its training per round) and ``model_card.md``; the evaluation
(``python -m sysid.evaluate --inverse OUT/inverse/model ... --reference OUT/reference/model ...``) takes them
pair by pair.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._io import atomic_dir
from sysid.metrics import regression_metrics
from sysid.report import md_table, provenance, write_card

__all__ = ["RECIPE_TEXT", "train_nn_mrc"]

RECIPE_TEXT = ("loop-trained (DAgger): round 0 on the states of the exact Bouc-Wen inverse tracking the F+NS law, "
               "then rounds on the states NN-MRC itself visits, labelled by the F+NS law (reference network) and by "
               "the exact inverse of the plant card (inverse network), aggregated and retrained while the round's "
               "loop score (validation records and training harmonics) improves; in each round several inverse "
               "networks are trained from different initialisations and the one of the lowest loop score with the "
               "round's reference network is kept")


def _folder(root: Path, role: str, k: int) -> Path:
    return root / role / ("model" if k == 0 else f"model-seed{k}")


def _rounds_table(rows: Sequence[dict[str, Any]], best: int) -> str:
    return md_table(
        ["round", "states from", "samples (total)", "round score", "validation score", "worst case",
         "training harmonics", "worst harmonic", "law deviation", "force-tracking error", "reference stop",
         "inverse stop", "inverse candidates: seed score", "kept"],
        [(r["round"], r["states_from"], r["total_inv_samples"], r["score"], r["validation_score"],
          r["max_ratio"], r["band_score"], r["band_max_ratio"], r["law_deviation"],
          r["force_tracking_error"],
          f"{r['reference_training']['stop_reason']} (best {r['reference_training']['best_epoch']} of "
          f"{r['reference_training']['epochs']})",
          f"{r['inverse_training']['stop_reason']} (best {r['inverse_training']['best_epoch']} of "
          f"{r['inverse_training']['epochs']})", _candidates_text(r.get("inverse_candidates") or []),
          "yes" if r["round"] == best else "")
         for r in rows])


def _candidates_text(cands: Sequence[dict[str, Any]]) -> str:
    """The round's inverse candidates: seed and round score, the chosen one starred."""
    if len(cands) < 2:
        return "-"
    return "; ".join(f"{c['seed']}: {c['score']:.4g}{'*' if c['chosen'] else ''}" for c in cands)


def _fit_metrics(model: Any, data: Sequence[dict[str, np.ndarray]]) -> dict[str, Any]:
    recs = [{k: d[k] for k in [*model.inputs, model.output]} for d in data]
    pred = model.predict(recs, mode="one-step")
    pred = pred if isinstance(pred, list) else [pred]
    m = regression_metrics([r[model.output] for r in recs], pred)
    m["mode"] = "one-step on the aggregated loop states (the training data)"
    return m


def train_nn_mrc(out: str | Path, training: Any, seeds: Sequence[int], *, plant_desc: dict[str, Any],
                 frame_desc: dict[str, Any], argv: str | None = None) -> dict[str, Any]:
    """Loop-train one NN-MRC pair per seed and write the folders of the module docstring.

    Parameters
    ----------
    out : path
        Output folder (replaced atomically).
    training : callable
        ``training(seed)`` returns a :class:`~sysid.design.loop_training.LoopTraining` for that seed.
    seeds : sequence of int
        One network pair per seed (the first one is ``model``).
    plant_desc, frame_desc : dict
        The plant card and the frame, as recorded in the card.
    argv : str, optional
        The command line (default: this process's).

    Returns
    -------
    dict
        The recipe card (``OUT/card.json``).
    """
    from sysid.networks.cards import network_card, network_sections
    from sysid.networks.reference import FREQUENCY_TEXT, frequency_table, reference_frequency_response

    seeds = [int(s) for s in seeds]
    results, configs = [], []
    for s in seeds:
        lt = training(s)
        results.append(lt.fit())
        configs.append(lt)
    lt0 = configs[0]
    summary = []
    for s, res in zip(seeds, results, strict=True):
        best = res.rounds[res.best_round]
        summary.append({"seed": s, "best_round": res.best_round, "rounds": len(res.rounds),
                        "round_score": best["score"], "validation_score": best["validation_score"],
                        "training_harmonics_score": best["band_score"], "worst_case": best["max_ratio"],
                        "stop_reason": res.stop_reason, "seconds": res.rounds[-1]["seconds"]})
    scores = np.array([r["validation_score"] for r in summary])
    card = {
        "model_type": "nn_mrc_recipe", "recipe": RECIPE_TEXT, "plant": plant_desc, "frame": frame_desc,
        "seeds": seeds, "settings": lt0.config(), "training_excitations": lt0.excitation_labels(),
        "validation": {"measure": "mean over the validation cases of x5(NN-MRC) / x5(exact inverse F+NS)",
                       "cases": list(lt0.validation.labels)},
        "round_selection": lt0.selection_text(),
        "pairs": summary,
        "spread": {"validation_score_min": float(scores.min()), "validation_score_max": float(scores.max()),
                   "relative_to_mean": float((scores.max() - scores.min()) / scores.mean())},
        "rounds": {str(s): res.rounds for s, res in zip(seeds, results, strict=True)},
        "provenance": provenance(seeds[0], [], argv),
    }
    with atomic_dir(out) as tmp:
        for k, (s, res, lt) in enumerate(zip(seeds, results, configs, strict=True)):
            for role, model in (("inverse", res.inverse), ("reference", res.reference)):
                d = _folder(tmp, role, k)
                d.mkdir(parents=True, exist_ok=True)
                model.save(d)
                data = lt.data_[role]
                extra = {"fs_hz": round(1.0 / lt.loop.dt, 6), "recipe": RECIPE_TEXT, "seed": s,
                         "loop_training": {"best_round": res.best_round, "stop_reason": res.stop_reason,
                                           "rounds": res.rounds},
                         "plant": plant_desc, "frame": frame_desc}
                if role == "inverse":
                    extra["closed_loop"] = {"force_history": lt.force_history(res.inverse),
                                            "validation": res.rounds[res.best_round]["validation"]}
                    intended = ("Inverse MR damper model of loop-trained NN-MRC: the command that makes the plant "
                                "card's damper produce the desired force, learned from the exact Bouc-Wen inverse "
                                "at the states the loop visits (inputs: "
                                + ", ".join(f"{n} lags {v}" for n, v in model.lags.items()) + ").")
                else:
                    extra["target"] = ("f_ref / g = (Ahat sgn(xdot) - x) / 2 [m] with the energy amplitude Ahat = "
                                       "sqrt(x^2 + (xdot / omega1)^2), omega1 the frame's first mode")
                    extra["f1_hz"] = lt.loop.omega1 / (2 * np.pi)
                    extra["frequency_response"] = reference_frequency_response(model, extra["f1_hz"],
                                                                               fs=1.0 / lt.loop.dt)
                    intended = ("Reference controller of loop-trained NN-MRC: the F+NS force over the gain, "
                                "(Ahat sgn(xdot) - x) / 2 with the energy amplitude at the frame's first mode, "
                                "learned at the states the loop visits.")
                ncard = network_card(model, role, {"train": _fit_metrics(model, data)}, extra=extra,
                                     provenance=provenance(s, [], argv))
                sections = [("Rounds", _rounds_table(res.rounds, res.best_round))]
                if role == "reference":
                    sections.append(("Behaviour across frequency", FREQUENCY_TEXT + "\n\n"
                                     + frequency_table(extra["frequency_response"])))
                write_card(d, ncard, f"{role.capitalize()} network of loop-trained NN-MRC (seed {s})",
                           network_sections(model, ncard, [], intended=intended, extra_sections=sections))
        body = [
            ("Recipe", RECIPE_TEXT + ".\n\nPlant: " + str(plant_desc.get("description", plant_desc)) + ". Frame: "
             + str(frame_desc.get("rule", frame_desc)) + "."),
            ("Training excitations", "\n".join(f"- {e}" for e in lt0.excitation_labels())
             + "\n\nValidation: " + ", ".join(lt0.validation.labels) + ".\n\nRound selection: "
             + lt0.selection_text() + "."),
            ("Pairs", md_table(["seed", "kept round", "rounds run", "round score", "validation score", "worst case",
                                "training harmonics", "stop", "s"],
                               [(r["seed"], r["best_round"], r["rounds"], r["round_score"], r["validation_score"],
                                 r["worst_case"], r["training_harmonics_score"], r["stop_reason"], r["seconds"])
                                for r in summary])
             + f"\n\nSpread of the validation score over the pairs: {100 * card['spread']['relative_to_mean']:.1f}% "
               "of their mean."),
        ] + [(f"Rounds, seed {s}", _rounds_table(res.rounds, res.best_round))
             for s, res in zip(seeds, results, strict=True)]
        write_card(tmp, card, "Loop-trained NN-MRC networks", body)
    return card
