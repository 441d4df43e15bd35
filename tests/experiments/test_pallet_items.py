"""A warehouse's own cartons (millimetres, masses) on the pallet: `tamp pack` and `tamp eval srp`."""
import csv
import itertools
import json
import sys
from pathlib import Path

import numpy as np

from tamp.cli import main
from tamp.packing import BinState

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "packing"))
from physical_reference import PhysicalReference  # noqa: E402  (the packing tests' exact reference)


def _cartons_csv(path: Path, n: int = 200, seed: int = 0) -> None:
    """``n`` cartons of whole-millimetre sides (such as 335 x 203 x 208 mm) and 0.5-15 kg."""
    rng = np.random.default_rng(seed)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", "l_mm", "w_mm", "h_mm", "mass_kg"])
        w.writerow([0, 335, 203, 208, 6.3])
        for i in range(1, n):
            w.writerow([i, *rng.integers(150, 451, 3), round(float(rng.uniform(0.5, 15.0)), 2)])


def _real_boxes_disjoint(state: BinState) -> bool:
    boxes = [state.box_pose_m(rec) for rec in state.items.values()]
    for (s1, c1), (s2, c2) in itertools.combinations(boxes, 2):
        gaps = [abs(c1[k] - c2[k]) - (s1[k] + s2[k]) / 2 for k in range(3)]
        if max(gaps) < -1e-9:
            return False
    return True


def test_pack_and_srp_on_a_pallet_of_millimetre_cartons(tmp_path):
    items = tmp_path / "cartons.csv"
    _cartons_csv(items)
    state_file = tmp_path / "state.json"
    assert main(["pack", "--preset", "pallet", "--items", str(items), "--state-out", str(state_file),
                 "--out", str(tmp_path / "pack.json")]) == 0
    packed = json.loads((tmp_path / "pack.json").read_text())
    assert packed["items_arrived"] == 200 and packed["items_packed"] >= 15
    state = BinState.load(state_file)
    first = state.items[0].item
    assert first.mass_kg == 6.3 and [str(v) for v in first.size] == ["67/2", "203/10", "104/5"]
    # every placement, replayed on the real boxes, is stable in the exact reference
    ref = PhysicalReference(BinState(state.spec))
    for rec in state.items.values():
        p = rec.placement
        assert ref.stable(rec.item, p.x, p.y, p.rotated), rec.item
        ref.add(rec.item, p.x, p.y, p.rotated)
    assert _real_boxes_disjoint(state)
    real = sum(float(np.prod([float(v) for v in rec.item.extent])) for rec in state.items.values())
    assert packed["utilization"] == round(real / (120 * 80 * 120), 4)

    out = tmp_path / "srp.json"
    assert main(["eval", "srp", "--preset", "pallet", "--items", str(items), "--policy", "dbl",
                 "--arms", "none,srp", "--max-nodes", "40", "--out", str(out)]) == 0
    srp = json.loads(out.read_text())
    assert srp["stability_violations"] == 0
    assert round(srp["arms"]["none"]["utilization_mean"], 4) == packed["utilization"]
    assert srp["arms"]["srp"]["utilization_mean"] > srp["arms"]["none"]["utilization_mean"]
