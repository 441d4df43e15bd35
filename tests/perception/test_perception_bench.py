"""``tamp bench perception`` end to end on a small run, and the heightmap tracker."""
import numpy as np
import pytest

from tamp.cli import build_parser
from tamp.experiments import perception_bench
from tamp.perception.heightmap import HeightmapTracker


def test_bench_measures_arriving_cartons_and_settled_stacks(tmp_path):
    args = build_parser().parse_args(["bench", "perception", "--poses", "1", "--bins", "1", "--length", "5",
                                      "--out", str(tmp_path / "p.json")])
    out = perception_bench.run(args)
    a, s = out["arriving"], out["stacks"]
    assert a["cartons"] == 64 and a["l_lt_w"] == 24
    assert a["exact_rate"] == 1.0 and a["pose_error_mm"]["p95"] < 3.0 and a["yaw_error_deg"]["p95"] < 1.0
    assert s["frames"] == 5 and s["heightmap_within_one_cell"] >= 0.97
    assert s["seen_fraction"] > 0.5 and s["pose_error_mm"]["p95"] < 4.0


def test_bench_refuses_bad_counts():
    args = build_parser().parse_args(["bench", "perception", "--bins", "0"])
    with pytest.raises(ValueError, match="--bins"):
        perception_bench.run(args)


def test_tracker_keeps_shadowed_cells_and_forgets_on_request():
    t = HeightmapTracker((4, 4))
    first = np.full((4, 4), 3, np.int32)
    t.update(first, np.ones((4, 4), bool))
    hidden = np.zeros((4, 4), bool)
    hidden[0, :] = True
    frame = np.full((4, 4), 5, np.int32)
    fused = t.update(frame, ~hidden)
    assert (fused[0] == 3).all() and (fused[1:] == 5).all()
    t.forget((0, 0, 1, 2))
    fused = t.update(np.full((4, 4), 7, np.int32), ~hidden)
    assert (fused[0, :2] == 7).all() and (fused[0, 2:] == 3).all()
