"""Layers import one way: the numerical core loads none of matplotlib, click, YAML, Parquet,
pandas or python-control, so every pool worker stays light."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

CORE = ["bikepark", "bikepark.law", "bikepark.model", "bikepark.simulate", "bikepark.engines",
        "bikepark.metrics", "bikepark.errors"]
FORBIDDEN = ["matplotlib", "click", "yaml", "pyarrow", "pandas", "control", "dask"]


def _loaded_after_import(modules: list[str]) -> set[str]:
    code = (
        "import json, sys\n"
        f"for m in {modules!r}: __import__(m)\n"
        "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    return set(json.loads(out))


def test_core_imports_nothing_heavy():
    loaded = _loaded_after_import(CORE)
    assert not loaded & set(FORBIDDEN), loaded & set(FORBIDDEN)


def test_numba_engine_loads_no_plotting_storage_or_cli():
    """numba itself imports yaml (its config file), so that one is allowed here."""
    loaded = _loaded_after_import(["bikepark.engine_numba"])
    assert not loaded & (set(FORBIDDEN) - {"yaml"}), loaded & set(FORBIDDEN)


def test_the_check_can_fail():
    """Sanity of the probe itself: importing the CLI does load click."""
    assert "click" in _loaded_after_import(["bikepark.cli"])


@pytest.mark.parametrize("module", ["bikepark.spec", "bikepark.store", "bikepark.runner"])
def test_middle_layer_does_not_load_plotting_or_cli(module):
    loaded = _loaded_after_import([module])
    assert not loaded & {"matplotlib", "click", "control", "dask"}


def test_no_library_module_imports_click():
    """Only bikepark/cli.py may import click (even lazily, inside a function)."""
    root = Path(__file__).resolve().parents[1] / "bikepark"
    offenders = [p.name for p in root.glob("*.py")
                 if p.name != "cli.py" and re.search(r"^\s*(import click|from click)",
                                                      p.read_text(), re.M)]
    assert offenders == []
