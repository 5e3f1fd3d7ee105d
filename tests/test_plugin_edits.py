"""Plugins edited and broken: an edit of the tutorial's plugin recompiles and changes the
next run, and broken plugins are refused in one line, exit 2, before any work.

Its own module (beside tests/test_plugins.py) so that the two plugin versions it compiles
(the tutorial's, which the compile lock shares with tests/test_plugins.py, and its edit)
compile on the other pytest-xdist worker.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from conftest import (
    PLUGIN_SPEC,
    broken_plugin,
    invoke,
    one_error_line,
    read_run,
    run_cli,
    write_tutorial,
)

from bikepark.controllers import lookup
from bikepark.errors import PluginError


def test_an_edit_of_the_plugin_changes_the_next_run(tmp_path):
    folder = write_tutorial(tmp_path / "edit")
    doc = yaml.safe_load((folder / "spec.yaml").read_text())
    doc["cases"] = {"mine": doc["cases"]["mine"]}
    (folder / "spec.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    run_cli(folder, "run", "spec.yaml", "--out", "before", "--workers", 1)
    law = folder / "my_law.py"
    code = law.read_text()
    assert "return a, clip(phi, p[I_PHI_MAX])" in code
    law.write_text(code.replace("return a, clip(phi, p[I_PHI_MAX])",
                                "return a, clip(phi, 0.5 * p[I_PHI_MAX])"))
    run_cli(folder, "run", "spec.yaml", "--out", "after", "--workers", 1)
    before, _ = read_run(folder / "before")
    after, _ = read_run(folder / "after")
    assert list(before.case_id) == list(after.case_id)  # same spec, same cases
    assert np.isclose(before.peak_abs_steer, math.radians(60.0)).all()
    assert np.isclose(after.peak_abs_steer, math.radians(30.0)).all()


@pytest.mark.parametrize("kind", ["missing module", "missing attribute", "syntax error",
                                  "dict in output"])
def test_a_broken_plugin_is_one_line_and_exit_2(kind, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    if kind == "missing module":
        ref, needles = "no_such_law:CONTROLLER", ["no_such_law", "no module"]
    elif kind == "missing attribute":
        broken_plugin(tmp_path, "attr_law", lambda c: c)
        ref, needles = "attr_law:NO_SUCH", ["attr_law", "no attribute 'NO_SUCH'"]
    elif kind == "syntax error":
        broken_plugin(tmp_path, "syntax_law", lambda c: c.replace("def clip(phi, limit):",
                                                           "def clip(phi, limit)"))
        ref, needles = "syntax_law:CONTROLLER", ["syntax_law.py", "syntax error", "line"]
    else:
        broken_plugin(tmp_path, "dict_law", lambda c: c.replace(
            "    return a, clip(phi, p[I_PHI_MAX])",
            "    return {'a': a, 'phi': clip(phi, p[I_PHI_MAX])}"))
        ref, needles = "dict_law:CONTROLLER", ["dict_law", "dict_law.output", "Dict",
                                               "not a tuple of 2 numbers"]
    spec = tmp_path / "spec.yaml"
    spec.write_text(PLUGIN_SPEC.replace("TYPE", ref))
    for command in (("validate", spec), ("run", spec, "--out", tmp_path / "out")):
        line = one_error_line(invoke(*command), "cases.g.controller.type", *needles)
        assert "Traceback" not in line
    assert not (tmp_path / "out").exists()  # refused before any work


def test_a_wrong_signature_and_a_wrong_object_name_the_function(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    broken_plugin(tmp_path, "sig_law", lambda c: c.replace("def output(t, xc, meas, target, p):",
                                                    "def output(t, xc, meas, p):"))
    with pytest.raises(PluginError,
                       match=r"'sig_law:CONTROLLER': sig_law\.output takes \(t, xc, meas, p\)"):
        lookup("sig_law:CONTROLLER")
    with pytest.raises(PluginError, match="is a tuple, not a"):
        lookup("sig_law:PARAMETERS")


