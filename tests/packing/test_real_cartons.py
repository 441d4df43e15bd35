"""Real-sized cartons on the cell grid: conservative rounding both ways, units in files, user bins."""
import json
import math
from fractions import Fraction

import numpy as np
import pytest

from packing_builders import hand_spec, preset
from physical_reference import PhysicalReference
from tamp.packing import BinSpec, BinState, Item, candidates
from tamp.packing.lbcp import HEIGHT_Q, item_geometry
from tamp.packing.sequences import generate_order, generate_sequence, read_sequence, read_sequences, write_sequence, write_sequences


def _both(state, ref, item, x, y, rotated=False):
    """The grid's and the physical reference's verdicts."""
    return state.is_stable(item, x, y, rotated), ref.stable(item, x, y, rotated)


def _placed(spec, boxes):
    state = BinState(spec)
    ref = PhysicalReference(state)
    for item, x, y in boxes:
        state.place(item, x, y, False)
        ref.add(item, x, y, False)
    return state, ref


def test_item_of_size_rounds_up_and_keeps_whole_cells_exact():
    a = Item.of_size(0, ("20.1", 20, "20.9"))
    assert a.dims == (21, 20, 21) and a.size == (Fraction(201, 10), 20, Fraction(209, 10))
    assert a.volume == pytest.approx(20.1 * 20 * 20.9)
    assert Item.of_size(1, (20, 20, 20)) == Item(1, (20, 20, 20))  # whole cells: no real size kept
    with pytest.raises(ValueError, match="rounded up"):
        Item(2, (20, 20, 20), size=("20.1", 20, 20))
    with pytest.raises(ValueError, match="mass_kg.*-1"):
        Item(3, (1, 1, 1), mass_kg=-1)


def test_a_carton_occupies_every_cell_it_touches_but_is_supported_only_by_fully_covered_ones():
    # A is 20.1 cells long: window 21 cells, real x in [0.45, 20.55]; cells 1..19 fully covered
    a = Item.of_size(0, ("20.1", 20, 10))
    state, ref = _placed(hand_spec((40, 40, 40)), [(a, 0, 0)])
    assert (state.heightmap[:21, :20] == 10).all() and state.heightmap[21:, :].max() == 0
    assert state.feasible[1:20, 1:19].all()
    assert not state.feasible[0, :20].any() and not state.feasible[20, :20].any()
    b = Item(1, (10, 10, 5))  # CoG box x in [x + 4, x + 6]
    assert _both(state, ref, b, 14, 5) == (True, True)    # CoG edge at 20: on the grid's LBCP edge
    assert _both(state, ref, b, 15, 5) == (False, False)  # CoG edge at 21, past A's real edge 20.55
    # the reference accepts up to 20.55; the grid stops at 20 (conservative, never the other way)
    state2, ref2 = _placed(hand_spec((40, 40, 40), delta_cog=0.05), [(a, 0, 0)])
    assert _both(state2, ref2, b, 15, 5) == (False, True)  # CoG edge 20.5: inside A, not inside the grid's 20


def test_heights_that_round_to_the_same_cell_are_told_apart():
    spec = hand_spec((40, 40, 40))
    low = Item.of_size(0, (10, 20, "20.8"))
    high = Item(1, (10, 20, 21))
    state, ref = _placed(spec, [(low, 0, 0), (high, 10, 0)])
    assert state.heightmap[0, 0] == state.heightmap[10, 0] == 21  # the same whole cell
    lid = Item(2, (20, 20, 4))  # CoG box x in [8, 12]: needs both boxes
    assert _both(state, ref, lid, 0, 0) == (False, False)  # rests on the 21-cell box only
    level, ref_level = _placed(spec, [(low, 0, 0), (Item.of_size(1, (10, 20, "20.8")), 10, 0)])
    assert _both(level, ref_level, lid, 0, 0) == (True, True)
    rec = level.place(lid, 0, 0, False)
    assert (rec.z_q, rec.placement.z, rec.top_q) == (int(20.8 * HEIGHT_Q), 21, int(24.8 * HEIGHT_Q))
    assert level.supporters(2) == {0, 1}
    size, centre = level.box_pose_m(rec)
    assert centre[2] == pytest.approx((20.8 + 2) * 0.01) and size == pytest.approx([0.2, 0.2, 0.04])


def test_the_cog_box_comes_from_the_real_sides():
    spec = hand_spec()
    D = BinState(spec).cog_scale
    g = item_geometry(spec, Item.of_size(0, ("10.9", "5.2", 5)))
    # windows 11 x 6; contact insets ceil(0.05) = ceil(0.4) = 1; half-extents 0.1 * real side
    assert g[0, :4].tolist() == [11, 6, 1, 1] and g[1, :4].tolist() == [6, 11, 1, 1]
    assert g[0, 4] == round(Fraction(109, 100) * D) and g[0, 5] == round(Fraction(52, 100) * D)


def test_utilisation_is_on_real_volumes():
    spec = preset("pallet")
    state = BinState(spec)
    items = generate_sequence(spec, 30, 1)
    assert any(it.size is not None for it in items)
    for item in items:
        c = candidates(state, item)
        ok = np.flatnonzero(c.fits)
        m, _ = state.validate(item, c.x[ok], c.y[ok], c.rotated[ok])
        if m.any():
            a = ok[np.flatnonzero(m)[0]]
            state.place(item, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]))
    real = sum(float(np.prod([float(v) for v in rec.item.extent])) for rec in state.items.values())
    whole = sum(int(np.prod(rec.item.dims)) for rec in state.items.values())
    assert len(state.items) >= 5
    assert state.utilization == pytest.approx(real / (120 * 80 * 120))
    assert real < whole  # the rounded-up cells would overstate it


def test_pallet_preset_draws_case_pick_orders():
    spec = preset("pallet")
    assert spec.size_cells == (120, 80, 120) and spec.cell_m == 0.01 and spec.item_orders
    items = generate_sequence(spec, 300, 4)
    mm = np.array([[v * 10 for v in it.extent] for it in items], dtype=object)
    assert all(v.denominator == 1 and 100 <= v <= 600 for v in mm.ravel())
    assert all(l >= w and h <= 2 * w for l, w, h in mm)
    assert all(0.5 <= it.mass_kg <= 15.0 for it in items)
    assert generate_sequence(spec, 300, 4) == items
    # the cases of one SKU arrive in a run: as many runs as SKUs, at most 20 cases each
    runs = [1]
    for a, b in zip(items, items[1:]):
        if a.extent == b.extent:
            runs[-1] += 1
        else:
            runs.append(1)
    assert len(runs) == len({it.extent for it in items}) and max(runs) <= 20 and np.mean(runs) > 3
    order = generate_order(spec, 4)
    n = min(len(order), len(items))
    assert 5 <= len({it.extent for it in order}) <= 60 and items[:n] == order[:n]
    # a side of whole cells but not every side gets a cell more (the 2 mm gap); l and w only
    for it in items:
        if it.size is not None:
            gap = spec.gap_cells()
            assert it.dims == (math.ceil(it.size[0] + gap), math.ceil(it.size[1] + gap), math.ceil(it.size[2]))
    types = set(spec.types())  # every whole-cell size a generated carton can occupy
    assert len(types) == 52 * 52 * 51 and all(it.dims in types for it in items)  # 100-602 mm in l and w
    assert len({it.extent for it in generate_sequence(spec, 300, 5)} & {it.extent for it in items}) == 0


def test_millimetre_files_with_masses_and_several_sequences(tmp_path):
    spec = preset("pallet")
    path = tmp_path / "cartons.csv"
    path.write_text("sequence,id,l_mm,w_mm,h_mm,mass_kg\n"
                    "a,0,335,203,208,6.3\na,1,600,400,150,\nb,0,150,150,150,0.5\n")
    seqs = read_sequences(path, spec)
    assert [len(s) for s in seqs] == [2, 1]
    first = seqs[0][0]
    assert first.size == (Fraction(67, 2), Fraction(203, 10), Fraction(104, 5)) and first.dims == (34, 21, 21)
    assert first.mass_kg == 6.3 and seqs[0][1].mass_kg is None and seqs[0][1].size is None
    for suffix in (".json", ".csv"):
        for unit in ("mm", "m", "cells"):
            out = tmp_path / f"again_{unit}{suffix}"
            write_sequences(seqs, out, spec, unit)
            assert read_sequences(out, spec) == seqs, (unit, suffix)
        single = tmp_path / f"one{suffix}"
        write_sequence(seqs[0], single, spec, "mm")
        assert read_sequence(single, spec) == seqs[0]
    js = tmp_path / "mm.json"
    js.write_text(json.dumps({"unit": "mm", "items": [{"id": 7, "dims": [335, 203, 208], "mass_kg": 6.3}]}))
    assert read_sequence(js, spec) == [Item(7, (34, 21, 21), 6.3, ("33.5", "20.3", "20.8"))]


@pytest.mark.parametrize("name, text, needle", [
    ("unit.json", {"unit": "inch", "items": [{"id": 0, "dims": [1, 1, 1]}]}, "unknown unit 'inch'"),
    ("big.json", {"unit": "mm", "items": [{"id": 0, "dims": [300, 300, 300]}, {"id": 9, "dims": [1300, 300, 300]}]},
     "item 1: item 9: footprint 130x30"),
    ("inf.json", '{"unit": "mm", "items": [{"id": 0, "dims": [Infinity, 300, 300]}]}', "l = inf"),
    ("zero.csv", "id,l_mm,w_mm,h_mm\n0,300,300,300\n1,300,0,300\n", "row 3: w = '0' must be positive"),
    ("mixed.csv", "id,l_mm,w,h_mm\n0,300,300,300\n", "row 1: size columns"),
    ("mass.csv", "id,l_mm,w_mm,h_mm,mass_kg\n0,300,300,300,heavy\n", "row 2: mass_kg = 'heavy'"),
    ("negmass.csv", "id,l_mm,w_mm,h_mm,mass_kg\n0,300,300,300,-2\n", "row 2: item 0: mass_kg.*-2"),
    ("tall.csv", "id,l_m,w_m,h_m\n0,0.3,0.3,1.25\n", "row 2: item 0: height 125"),
])
def test_bad_real_carton_files_name_the_row_and_the_value(tmp_path, name, text, needle):
    path = tmp_path / name
    path.write_text(text if isinstance(text, str) else json.dumps(text))
    with pytest.raises(ValueError, match=needle):
        read_sequences(path, preset("pallet"))


def test_sizes_in_mm_need_a_bin(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"unit": "mm", "items": [{"id": 0, "dims": [300, 300, 300]}]}))
    with pytest.raises(ValueError, match="x.json item 0: sizes in mm need a bin"):
        read_sequence(path)


def test_user_bin_specs_round_trip_and_read_millimetres(tmp_path):
    d = {"name": "my-pallet", "size_mm": [1200, 800, 1200], "cell_mm": 10, "delta_cog": 0.1,
         "staging_capacity": 6, "buffer_mm": 10, "shrink_mm": 10}
    spec = BinSpec.from_dict(d)
    assert spec.size_cells == (120, 80, 120) and spec.cell_m == 0.01
    assert spec.buffer_cells == 1 and spec.shrink_cells == 1
    assert BinSpec.from_dict(spec.to_dict()) == spec
    assert BinSpec.from_dict(preset("pallet").to_dict()) == preset("pallet")
    (tmp_path / "bin.yaml").write_text("name: my-pallet\nsize_mm: [1200, 800, 1200]\ncell_mm: 10\n"
                                       "buffer_mm: 10\nshrink_mm: 10\n")
    assert BinSpec.from_file(tmp_path / "bin.yaml") == spec
    spec.save(tmp_path / "bin.json")
    assert BinSpec.from_file(tmp_path / "bin.json") == spec


@pytest.mark.parametrize("d, needle", [
    ({"name": "p", "size_mm": [1200, 805, 1200], "cell_mm": 10}, r"size_mm\[1\] = 805 is not a whole number"),
    ({"name": "p", "size_mm": [1200, 800], "cell_mm": 10}, "size_mm must be a triple"),
    ({"name": "p", "size_mm": [1200, 800, 1200]}, "'cell_mm' is missing"),
    ({"name": "p", "size_mm": [1200, 800, 1200], "cell_mm": 10, "buffer_mm": 5}, "buffer_mm = 5"),
    ({"name": "p", "size_mm": [1200, 800, 1200], "cell_mm": 10, "colour": "red"}, "unknown field.*colour"),
    ({"name": "p", "size_mm": [1200, 800, 1200], "cell_mm": -10}, "cell_mm must be positive"),
    ({"name": "p", "size_mm": [1200, 800, 1200], "cell_mm": 10, "size_cells": [1, 1, 1]}, "not both"),
    ({"size_mm": [1200, 800, 1200], "cell_mm": 10}, "'name'"),
    ({"name": "p", "size_mm": [1200, 800, 1200], "cell_mm": 10, "item_range_mm": [150, 900]}, "larger than the bin"),
])
def test_bad_user_bin_specs(d, needle):
    with pytest.raises(ValueError, match=needle):
        BinSpec.from_dict(d)


def test_bad_bin_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        BinSpec.from_file(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("name: [unclosed\n")
    with pytest.raises(ValueError, match="bad.yaml: cannot parse"):
        BinSpec.from_file(tmp_path / "bad.yaml")


def test_order_figures_count_only_the_orders_that_fit():
    from tamp.packing.sequences import ORDER_FITS, order_figures, order_volume

    spec = preset("pallet")
    order = generate_order(spec, 3)
    assert order_volume(order, spec) == pytest.approx(sum(it.volume for it in order) / spec.volume)
    rows = [{"items_packed": 10, "items_total": 10, "order_volume": 0.5},
            {"items_packed": 9, "items_total": 10, "order_volume": ORDER_FITS},
            {"items_packed": 30, "items_total": 300, "order_volume": 6.0}]
    fig = order_figures(rows)
    assert fig["orders_fitting"] == 2 and fig["orders_completed"] == 0.5
    assert fig["cases_packed_fraction"] == pytest.approx(49 / 320)


def test_eval_policy_on_whole_orders_reports_the_orders(tmp_path):
    from tamp.cli import main

    out = tmp_path / "orders.json"
    assert main(["eval", "policy", "--preset", "pallet", "--orders", "--sequences", "2", "--policy", "dbl",
                 "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["orders"] == 2 and 0.0 < res["cases_packed_fraction"] < 1.0
    assert res["orders_fitting"] == 0 and res["orders_completed"] is None  # these two are several pallets each
