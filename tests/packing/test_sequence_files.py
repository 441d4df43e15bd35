"""Seeded item sequences and their JSON / CSV files."""
import json

import pytest

from packing_builders import preset
from tamp.packing import Item
from tamp.packing.sequences import generate_sequence, read_sequence, test_sequences as fixed_test_set, write_sequence


@pytest.mark.parametrize("name", ["rs64", "rs64-same-height", "pct125", "lab"])
def test_generator_is_seeded_and_uses_the_preset_types(name):
    spec = preset(name)
    a = generate_sequence(spec, 200, 7)
    assert a == generate_sequence(spec, 200, 7)
    assert a != generate_sequence(spec, 200, 8)
    types = set(spec.types())
    assert all(it.dims in types for it in a)
    assert [it.id for it in a] == list(range(200))
    assert len({it.dims for it in a}) >= min(len(types), 50) * 0.8


def test_preset_type_counts():
    assert len(preset("rs64").types()) == 64
    assert {t[2] for t in preset("rs64-same-height").types()} == {12}
    assert len(preset("pct125").types()) == 125
    assert len(preset("lab").types()) == 6


def test_fixed_test_set():
    spec = preset("rs64")
    seqs = fixed_test_set(spec, 3, 50)
    assert [len(s) for s in seqs] == [50, 50, 50]
    assert seqs == fixed_test_set(spec, 3, 50)
    assert seqs[0] != seqs[1]


@pytest.mark.parametrize("suffix", [".json", ".csv"])
def test_round_trip(tmp_path, suffix):
    items = generate_sequence(preset("rs64"), 40, 3, first_id=100)
    path = tmp_path / f"seq{suffix}"
    write_sequence(items, path)
    assert read_sequence(path, preset("rs64")) == items


def test_user_csv_with_integral_floats(tmp_path):
    path = tmp_path / "mine.csv"
    path.write_text("id,l,w,h\n1,12,18.0,24\n2,30,30,30\n")
    assert read_sequence(path) == [Item(1, (12, 18, 24)), Item(2, (30, 30, 30))]


@pytest.mark.parametrize("name, text, needle", [
    ("missing.json", None, "does not exist"),
    ("bad.json", "{not json", "bad.json"),
    ("wrong.json", json.dumps({"boxes": []}), "wrong.json"),
    ("nodims.json", json.dumps({"items": [{"id": 1}]}), "nodims.json"),
    ("zero.json", json.dumps({"items": [{"id": 1, "dims": [0, 12, 12]}]}), "zero.json item 0: l = 0"),
    ("nan.json", '{"items": [{"id": 1, "dims": [NaN, 12, 12]}]}', "NaN|nan"),
    ("dup.json", json.dumps({"items": [{"id": 1, "dims": [12, 12, 12]}, {"id": 1, "dims": [18, 12, 12]}]}), "unique"),
    ("big.json", json.dumps({"items": [{"id": 5, "dims": [61, 12, 12]}]}), "item 5"),
    ("tall.json", json.dumps({"items": [{"id": 6, "dims": [12, 12, 61]}]}), "height 61"),
    ("cols.csv", "id,l,w\n1,12,12\n", "row 1.*l_mm"),
    ("text.csv", "id,l,w,h\n1,12,twelve,12\n", "row 2"),
    ("neg.csv", "id,l,w,h\n1,12,12,12\n2,-3,12,12\n", "-3"),
])
def test_bad_sequence_files(tmp_path, name, text, needle):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError, match=needle):
        read_sequence(path, preset("rs64"))


def test_negative_length():
    with pytest.raises(ValueError, match="-1"):
        generate_sequence(preset("rs64"), -1, 0)
