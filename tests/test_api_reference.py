"""The API reference covers the public API: every function and class that ``useek.__all__`` and
its subpackages' ``__all__`` export has a docstring and is rendered on a page of
``docs/reference/api`` (a ``::: dotted.path`` directive of mkdocstrings, for the object itself or
for a module that exports it)."""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
API_PAGES = ROOT / "docs" / "reference" / "api"
DIRECTIVE = re.compile(r"^::: ([\w.]+)\s*$", re.M)

#: The packages whose ``__all__`` is the public API (the CLI has its own generated reference).
PUBLIC_PACKAGES = ("useek", "useek.data", "useek.evaluation", "useek.geometry", "useek.manipulation", "useek.models", "useek.perception")


def directives() -> set[str]:
    """Every ``::: target`` of the API pages."""
    return {m.group(1) for page in API_PAGES.glob("*.md") for m in DIRECTIVE.finditer(page.read_text())}


def missing_from_reference(package: str, targets: set[str]) -> list[str]:
    """The names of ``package.__all__`` that are functions or classes and that no directive renders:
    neither the object (by its package or defining module path) nor a module that exports it."""
    module = importlib.import_module(package)
    missing = []
    for name in module.__all__:
        obj = getattr(module, name)
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        defining = getattr(obj, "__module__", "")
        exported_by_defining = name in getattr(importlib.import_module(defining), "__all__", ()) if defining else False
        covered = {f"{package}.{name}", f"{defining}.{name}"} & targets or package in targets or (defining in targets and exported_by_defining)
        if not covered:
            missing.append(f"{package}.{name}")
    return missing


def undocumented(package: str) -> list[str]:
    module = importlib.import_module(package)
    return [
        f"{package}.{name}"
        for name in module.__all__
        if (inspect.isclass(getattr(module, name)) or inspect.isfunction(getattr(module, name))) and not inspect.getdoc(getattr(module, name))
    ]


@pytest.mark.parametrize("package", PUBLIC_PACKAGES)
def test_every_public_name_is_in_the_api_reference(package):
    assert missing_from_reference(package, directives()) == []


@pytest.mark.parametrize("package", PUBLIC_PACKAGES)
def test_every_public_function_and_class_has_a_docstring(package):
    assert undocumented(package) == []


def test_every_directive_names_an_importable_object():
    """A ``:::`` target that does not import would fail the docs build; say which here."""
    bad = []
    for target in sorted(directives()):
        module_name, _, attr = target.rpartition(".")
        try:
            importlib.import_module(target)
        except ImportError:
            try:
                getattr(importlib.import_module(module_name), attr)
            except (ImportError, AttributeError):
                bad.append(target)
    assert bad == []


def test_the_coverage_check_sees_a_missing_page():
    """Negative control: without the page of ``useek.geometry``, its names are reported missing."""
    targets = directives() - {"useek.geometry"}
    assert "useek.geometry.as_transform" in missing_from_reference("useek.geometry", targets)
