"""Shared by the catalog tests: load the example mesh items and put the catalog back after."""

from __future__ import annotations

from pathlib import Path

import pytest

from gentlegrasp.world import catalog

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples" / "meshes"


def reset_catalog() -> None:
    """Back to the shipped items; extras are loaded again on the next lookup."""
    for n in list(catalog.CATALOG):
        if n not in catalog._BUILTIN:
            del catalog.CATALOG[n]
    catalog._EXTRAS["loaded"] = False


@pytest.fixture
def isolated_catalog(monkeypatch, tmp_path):
    """No $GENTLEGRASP_ITEMS, an empty user folder, a private mesh cache."""
    monkeypatch.delenv("GENTLEGRASP_ITEMS", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("GENTLEGRASP_CACHE", str(tmp_path / "cache"))
    reset_catalog()
    yield tmp_path
    reset_catalog()


@pytest.fixture
def example_items(isolated_catalog, monkeypatch):
    """The three example mesh items of docs/examples/meshes/examples.yaml, loaded."""
    monkeypatch.setenv("GENTLEGRASP_ITEMS", str(EXAMPLES / "examples.yaml"))
    catalog.reload_items(plugins=False)
    yield isolated_catalog
