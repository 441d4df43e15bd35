"""Tianshou is an optional extra: ``tamp`` imports without it, and its one user says which extra to install."""
from __future__ import annotations

import importlib
import sys

import pytest


def test_the_tianshou_comparison_without_tianshou_names_the_extra(monkeypatch):
    for name in [m for m in sys.modules if m == "tianshou" or m.startswith("tianshou.")] + ["tianshou"]:
        monkeypatch.setitem(sys.modules, name, None)  # import of any of them now fails, as if not installed
    monkeypatch.delitem(sys.modules, "tamp.policy.tianshou_baseline", raising=False)
    baseline = importlib.import_module("tamp.policy.tianshou_baseline")
    with pytest.raises(ImportError, match=r'tianshou extra: pip install -e "\.\[tianshou\]"'):
        baseline.main(rounds=0)
