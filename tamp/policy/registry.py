"""Which learned checkpoint runs: one rule for every command (``tamp pack``, ``demo``, ``eval
policy``, ``eval srp``, the cell's episodes), without loading torch.

``checkpoint_for(preset)`` is ``policies/gopt_<preset>`` when that preset has a checkpoint of its
own, else ``policies/gopt_rs64``, the shipped one: its observations are fractions of the bin and
its heights, so it runs on any bin (``docs/results/pallet.md`` measures it on the pallet). A
``--checkpoint`` given to a command replaces the rule. ``ValueError`` when neither exists.
"""
from __future__ import annotations

from pathlib import Path

POLICIES = Path(__file__).resolve().parents[2] / "policies"
SHARED = "gopt_rs64"


def _exists(base: Path) -> bool:
    return base.with_suffix(".safetensors").exists()


def checkpoint_for(preset: str, policies: Path | None = None) -> Path:
    """The checkpoint (path without suffix) that ``learned`` runs on ``preset``."""
    root = POLICIES if policies is None else Path(policies)
    for name in (f"gopt_{preset}", SHARED):
        if _exists(root / name):
            return root / name
    raise ValueError(f"--policy learned: no checkpoint for preset {preset!r} in {root.name}/ "
                     f"(neither gopt_{preset} nor {SHARED}); train one with `tamp train --preset {preset}` "
                     f"or pass --checkpoint")


def own_checkpoint(preset: str, policies: Path | None = None) -> Path | None:
    """``policies/gopt_<preset>`` if the preset has a checkpoint of its own (what ``auto`` runs), else None."""
    base = (POLICIES if policies is None else Path(policies)) / f"gopt_{preset}"
    return base if _exists(base) else None


def describe(checkpoint) -> str:
    """How a command names the checkpoint it runs: ``learned (gopt_rs64)``."""
    return f"learned ({Path(checkpoint).name})"
