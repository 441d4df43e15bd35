"""``tamp bench world``: its options are checked before any simulation runs."""
import argparse

import pytest

from tamp.experiments import world_bench


def args(tmp_path, **kw):
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="rs64")
    p.add_argument("--seed", type=int, default=0)
    world_bench.configure(p)
    state = tmp_path / "state.json"
    state.write_text("{}")
    argv = ["--states", str(kw.pop("states", state))]
    for k, v in kw.items():
        argv += [f"--{k}", v]
    return p.parse_args(argv)


def test_overrides_become_a_world_config():
    config = world_bench._config(["min_settle_s=0.05", "subset=all", "check_every_steps=3"])
    assert config.min_settle_s == 0.05 and config.subset == "all" and config.check_every_steps == 3


def test_bad_options_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no field 'stiffness'"):
        world_bench._config(["stiffness=1"])
    with pytest.raises(ValueError, match="subset.*'some'"):
        world_bench._config(["subset=some"])
    with pytest.raises(ValueError, match="unknown part.*'judge'"):
        world_bench.run(args(tmp_path, parts="episode,judge"))
    with pytest.raises(ValueError, match="no such file .*missing.json"):
        world_bench.run(args(tmp_path, states=tmp_path / "missing.json"))
