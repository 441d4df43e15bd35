"""One cell episode end to end into a run folder.

``run_cell_episode(preset, items, out_dir, ...)`` builds the cell, plays the episode and writes::

    out_dir/summary.json        exactly SUMMARY_KEYS (the issue's contract)
    out_dir/details.json        per-op records, perception, tracking, stop reason, settings
    out_dir/states/NNN_<kind>_<item>.json   the bin state after every op
    out_dir/replay.html         self-contained meshcat recording of the whole episode
    out_dir/utilization.png, out_dir/timeline.png

``details.json`` also holds the stack measured in the world at the episode's end
(:func:`stack_density`): the cartons whose true centre lies over the bin's footprint, their
real volume, the stack's height (the highest true corner above the bin floor) and the stack
density, real volume over footprint x stack height.

Policy: ``"auto"`` takes the learned checkpoint ``policies/gopt_<preset>`` when it exists and
loads, else the preset's best policy by measurement (``PRESET_FALLBACK``: dbl on the pallet,
the shared checkpoint on lab), else HM; ``"learned"`` the checkpoint of ``tamp.policy.registry.checkpoint_for``; any
heuristic name may be given.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tamp.packing.policies import heuristic

REPO = Path(__file__).resolve().parents[2]
FALLBACK_HEURISTIC = "hm"
# the best policy by measurement where a preset has no checkpoint of its own: a heuristic, or "learned"
# (the shared checkpoint, tamp.policy.registry). docs/results/pallet.md: in 20 world episodes of the
# pallet's orders dbl packs the most and its ops ground the most often; docs/results/cell.md: on the lab
# pallet the rs64 checkpoint with SRP packs more than hm (200 sequences)
PRESET_FALLBACK = {"pallet": "dbl", "lab": "learned"}


def resolve_policy(name: str, preset: str, seed: int = 0):
    """``(policy, description)`` for ``auto``, ``learned`` or a heuristic name: ``learned`` runs
    ``tamp.policy.registry.checkpoint_for(preset)`` (the rule of every command), ``auto`` the
    preset's own checkpoint where it has one, else the preset's best heuristic by measurement."""
    if name not in ("auto", "learned"):
        return heuristic(name, seed), name
    from tamp.policy.registry import checkpoint_for, describe, own_checkpoint

    policies = REPO / "policies"
    checkpoint = checkpoint_for(preset, policies) if name == "learned" else own_checkpoint(preset, policies)
    if checkpoint is not None:
        try:
            from tamp.policy import LearnedPolicy

            return LearnedPolicy.load(str(checkpoint)), describe(checkpoint)
        except (ImportError, ValueError) as e:
            if name == "learned":
                raise ValueError(f"--policy learned: checkpoint {checkpoint} does not load: {e}") from None
    fallback = PRESET_FALLBACK.get(preset, FALLBACK_HEURISTIC)
    if fallback == "learned" and name == "auto":
        return resolve_policy("learned", preset, seed)
    return heuristic(fallback, seed), f"{fallback} (no learned checkpoint for {preset})"


def stack_density(boxes: dict, X_WBin, footprint_m) -> dict:
    """The stack on the bin as the world has it.

    ``boxes``: ``{id: (size_m (3,), X_WC)}`` true carton poses (``PhysicalWorld.boxes()``);
    ``X_WBin``: the bin frame (corner of the floor, x along L, y along W); ``footprint_m``:
    (L, W) in metres. Cartons whose centre lies over the footprint count; the height is their
    highest corner above the bin floor. Returns ``{"cartons", "volume_m3", "height_m",
    "density"}`` (density 0.0 for an empty bin).
    """
    L, W = (float(v) for v in footprint_m)
    if not (np.isfinite([L, W]).all() and L > 0 and W > 0):
        raise ValueError(f"stack_density: footprint must be two positive lengths in m, got {footprint_m!r}")
    X_BinW = X_WBin.inverse()
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    count, volume, height = 0, 0.0, 0.0
    for size, X_WC in boxes.values():
        X_BC = X_BinW @ X_WC
        centre = X_BC.translation()
        if not (0.0 <= centre[0] <= L and 0.0 <= centre[1] <= W and centre[2] > 0.0):
            continue
        corners = (X_BC.rotation().matrix() @ (signs * (np.asarray(size, float) / 2)).T).T + centre
        count += 1
        volume += float(np.prod(size))
        height = max(height, float(corners[:, 2].max()))
    density = volume / (L * W * height) if height > 0 else 0.0
    return {"cartons": count, "volume_m3": round(volume, 6), "height_m": round(height, 4),
            "density": round(density, 4)}


def run_cell_episode(preset: str, items, out_dir: Path, *, policy: str = "auto", config=None, meshcat=None,
                     progress: bool = True) -> dict:
    """Play one episode and write its run folder; returns the summary dict."""
    from tqdm import tqdm

    from tamp.motion.cell import load_cell

    from .cell_episode import CellEpisode, EpisodeConfig
    from tamp.viz.episode_plots import plot_timeline, plot_utilization

    config = config or EpisodeConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cell = load_cell(preset)
    chosen, description = resolve_policy(policy, preset, config.seed)
    print(f"policy: {description}")
    bar = tqdm(total=len(items), desc="cell episode", unit="carton", disable=not progress)
    episode = CellEpisode(cell, chosen, config, meshcat=meshcat, states_dir=out_dir / "states", progress=bar)
    for old in (out_dir / "states").glob("*.json"):
        old.unlink()
    result = episode.run(items)
    bar.close()
    summary = result.summary()
    details = result.details()
    spec = cell.spec
    details["stack"] = stack_density(episode.world.boxes(), cell.X_WBin,
                                     (spec.size_cells[0] * spec.cell_m, spec.size_cells[1] * spec.cell_m))
    details["settings"] = {"policy": description, "items_in_sequence": len(items),
                           **{k: getattr(config, k) for k in config.__dataclass_fields__}}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "details.json").write_text(json.dumps(details, indent=2))
    if result.html is not None:
        (out_dir / "replay.html").write_text(result.html)
    plot_utilization(details["ops"], out_dir / "utilization.png",
                     f"{preset}: {summary['items_packed']} cartons, U = {summary['utilization']:.3f}")
    plot_timeline(details["ops"], out_dir / "timeline.png")
    return summary
