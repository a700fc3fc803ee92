"""Models: Bouc-Wen damper simulators, the F+NS reference law, LM-trained MLP and NARX regressors."""

from sysid.models.bouc_wen import ClassicBoucWen, DamperResponse, SpencerBoucWen, simulate_batch

__all__ = ["ClassicBoucWen", "DamperResponse", "SpencerBoucWen", "simulate_batch"]
