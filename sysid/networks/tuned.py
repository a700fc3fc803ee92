"""Loop-tuned NN-MRC network pairs written as policy folders with their cards.

:func:`write_tuned` writes, for the pairs :class:`sysid.design.loop_tuning.LoopTuning` tuned::

    OUT/inverse/model, OUT/inverse/model-seed{k}      tuned inverse networks (policy.json, card.json)
    OUT/reference/model, OUT/reference/model-seed{k}  tuned reference networks, same order
    OUT/card.json, OUT/model_card.md                  what was optimised, on which excitations, the loss per
                                                      iteration, the validation scores and the law deviation

The networks keep the architecture, inputs and normalisation of the loop-trained ones (the export and the C
controller take them unchanged); ``python -m sysid.evaluate --tuned-inverse OUT/inverse/model ...
--tuned-reference OUT/reference/model ...`` evaluates them as ``nn_mrc_tuned``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sysid._io import atomic_dir
from sysid.report import md_table, provenance, write_card

__all__ = ["OBJECTIVE_TEXT", "write_tuned"]

OBJECTIVE_TEXT = ("Levenberg-Marquardt on the closed-loop response: residuals are the top-floor displacement at "
                  "every {every}th controller sample of each tuning excitation's window, over the exact inverse "
                  "F+NS's RMS on that excitation and the square root of the window's sample count (so the loss is "
                  "the sum over the excitations of the squared RMS ratio to the model-based controller), plus the "
                  "command's increments between those samples over the command range times sqrt({chatter} / N); "
                  "the Jacobian by forward sensitivities through the loop (frame, damper model, current filter, "
                  "both networks, the command clip and the passivity switch), restarted every {horizon}; the weights "
                  "of the lowest validation loop score kept")


def write_tuned(out: str | Path, results: Sequence[tuple[str, Any, Any]], *, source: str, seed: int,
                plant_desc: dict[str, Any], frame_desc: dict[str, Any], fs_hz: float,
                argv: str | None = None, other_plant: str | None = None) -> dict[str, Any]:
    """Write the tuned pairs and the card (module docstring).

    Parameters
    ----------
    out : path
        Output folder (replaced atomically).
    results : sequence of (name, LoopTuning, LoopTuningResult)
        One entry per pair, ``name`` its folder name (``model``, ``model-seed1``...).
    source : str
        The loop-trained networks' folder.
    seed : int
        The run's seed (recorded).
    plant_desc, frame_desc : dict
        The plant card and the frame.
    fs_hz : float
        Controller rate [Hz].
    argv : str, optional
        The command line (default: this process's).
    other_plant : str, optional
        How the plant or frame differs from the one the networks were loop-trained for, when the user asked for
        that on purpose (``tune-loop --other-plant``); recorded in the card.

    Returns
    -------
    dict
        The card (``OUT/card.json``).
    """
    tuning0 = results[0][1]
    cfg = tuning0.config()
    hz = cfg["harmonic_horizon"]
    objective = OBJECTIVE_TEXT.format(every=cfg["every"], chatter=cfg["chatter"],
                                      horizon="never" if hz is None else f"{hz:g} periods of the first mode")
    pairs = []
    for name, _, res in results:
        pairs.append({
            "pair": name, "kept_iteration": res.kept_iteration, "iterations_run": len(res.iterations),
            "stop_reason": res.stop_reason, "loss_before": res.initial["loss"], "loss_after": res.final["loss"],
            "validation_before": res.initial["validation"]["score"],
            "validation_after": res.final["validation"]["score"],
            "validation_records_after": res.final["validation"]["records"],
            "validation_harmonics_after": res.final["validation"]["harmonics"],
            "ratios_before": res.initial["ratios"], "ratios_after": res.final["ratios"],
            "chatter_before": res.initial["chatter"], "chatter_after": res.final["chatter"],
            "law_deviation_before": res.law_deviation["before"], "law_deviation_after": res.law_deviation["after"],
            "seconds": res.seconds, "iterations": res.iterations,
        })
    card = {
        "model_type": "nn_mrc_tuned", "objective": objective, "source_networks": source, "plant": plant_desc,
        "frame": frame_desc, "fs_hz": fs_hz, "settings": cfg,
        "tuning_excitations": tuning0.excitation_labels(),
        "validation": {"measure": "the larger of the mean x5(NN-MRC) / x5(exact inverse F+NS) over the validation "
                                  "records and over the validation harmonics",
                       "cases": list(tuning0.validation.labels)
                       + [f"harmonic {r:g} f1 at {cfg['validation_harmonic_accel']:g}x"
                          for r in cfg["validation_harmonic_ratios"]]},
        "pairs": pairs, "provenance": provenance(seed, [], argv),
    }
    if other_plant:
        card["other_plant"] = other_plant
    with atomic_dir(out) as tmp:
        for name, _, res in results:
            ctl = res.controller
            for role, pol in (("inverse", ctl.inverse_policy), ("reference", ctl.reference_policy)):
                d = Path(tmp) / role / name
                d.mkdir(parents=True, exist_ok=True)
                pol.save(d)
                ncard = {"model_type": "policy", "role": role, "fs_hz": fs_hz, "tuned_from": f"{source}/{role}/{name}",
                         "objective": objective, "kept_iteration": res.kept_iteration, "plant": plant_desc,
                         "frame": frame_desc, "provenance": provenance(seed, [], argv)}
                write_card(d, ncard, f"{role.capitalize()} network of loop-tuned NN-MRC ({name})",
                           [("Network", pol.describe()), ("Tuning", objective + ".")])
        body = [
            ("What was optimised", objective + "."
             + (f"\n\n**Tuned for another plant or frame than the loop training's**: {other_plant}."
                if other_plant else "")),
            ("Tuning excitations", "\n".join(f"- {e}" for e in card["tuning_excitations"])
             + "\n\nValidation (early stopping): " + ", ".join(card["validation"]["cases"]) + "; "
             + card["validation"]["measure"] + "."),
            ("Pairs", md_table(
                ["pair", "loss before", "loss after", "validation before", "validation after", "law deviation before",
                 "law deviation after", "kept iteration", "stop", "s"],
                [(p["pair"], p["loss_before"], p["loss_after"], p["validation_before"], p["validation_after"],
                  p["law_deviation_before"], p["law_deviation_after"], p["kept_iteration"], p["stop_reason"],
                  p["seconds"]) for p in pairs])
             + "\n\nThe law deviation is the relative RMS of g NN_ref against the F+NS law on the tuning harmonics' "
               "trajectories: how far the tuned reference network left the law it was trained on."),
        ]
        for p in pairs:
            body.append((f"Iterations, pair {p['pair']}", md_table(
                ["iteration", "loss", "loss after step", "mu", "tries", "accepted", "relative step", "validation",
                 "s"],
                [(r["iteration"], r["loss"], r.get("loss_new"), r["mu"], r["tries"], "yes" if r["accepted"] else "no",
                  r["step_norm"], r.get("validation_score"), r["seconds"]) for r in p["iterations"]])
                or "no iteration"))
            body.append((f"Per excitation, pair {p['pair']}", md_table(
                ["excitation", "RMS ratio before", "RMS ratio after", "command increments before", "after"],
                [(lab, a, b, c, d) for lab, a, b, c, d in zip(card["tuning_excitations"], p["ratios_before"],
                                                             p["ratios_after"], p["chatter_before"],
                                                             p["chatter_after"], strict=True)])))
        write_card(tmp, card, "Loop-tuned NN-MRC networks", body)
    return card
