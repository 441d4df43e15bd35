"""``tamp pack --policy learned``: the shipped checkpoint packs one sequence as ``tamp eval policy`` does."""
from __future__ import annotations

import json

from tamp.cli import main
from tamp.packing.sequences import TEST_SEED


def test_learned_pack_of_a_test_sequence_equals_its_evaluation(tmp_path):
    pack, evaluation = tmp_path / "pack.json", tmp_path / "eval.json"
    assert main(["pack", "--policy", "learned", "--seed", str(TEST_SEED + 3), "--out", str(pack)]) == 0
    assert main(["eval", "policy", "--policy", "learned", "--sequences", "4", "--out", str(evaluation)]) == 0
    journal = [json.loads(line) for line in evaluation.with_name("eval.learned-k1.jsonl").read_text().splitlines()]
    seq3 = next(row["result"] for row in journal if row["key"] == "3")
    packed = json.loads(pack.read_text())
    assert packed["policy"] == "learned"
    assert (packed["items_packed"], packed["utilization"]) == (seq3["items"], round(seq3["utilization"], 4))


def test_learned_pack_names_a_missing_checkpoint(tmp_path, capsys):
    missing = tmp_path / "nothing"
    assert main(["pack", "--policy", "learned", "--checkpoint", str(missing)]) == 2
    assert f"{missing}.safetensors does not exist" in capsys.readouterr().err
