"""The examples in the public API's docstrings run, and say what they show."""

from __future__ import annotations

import doctest
import importlib

import numpy as np
import pytest

#: Modules whose docstrings hold examples (the API reference shows them).
MODULES = (
    "useek.detector",
    "useek.geometry.transforms",
    "useek.geometry.sampling",
    "useek.manipulation.frames",
    "useek.manipulation.correction",
    "useek.perception.fusion",
    "useek.robot.poses",
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    with np.printoptions(legacy=False):
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, report=True)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0


def test_there_are_at_least_six_examples():
    finder = doctest.DocTestFinder()
    examples = [t for name in MODULES for t in finder.find(importlib.import_module(name)) if t.examples]
    assert len(examples) >= 6
