"""The top-level package names are ours: `import agents` (a name other distributions use too)
and its siblings resolve to this checkout, and no other installed distribution provides one of
them (docs/design.md, "Processes and packages")."""

from __future__ import annotations

import importlib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("agents", "comms", "experiments", "viz", "world")


@pytest.mark.parametrize("name", PACKAGES)
def test_the_package_imported_is_this_checkouts(name: str) -> None:
    module = importlib.import_module(name)
    assert module.__file__ is not None
    assert Path(module.__file__).resolve().parent == ROOT / name


def test_no_other_installed_distribution_provides_our_package_names() -> None:
    owners = packages_distributions()
    others = {name: sorted(set(owners.get(name, [])) - {"rasteirinho"}) for name in PACKAGES}
    assert not any(others.values()), others
