"""constraints.txt, the versions make installs: every distribution pyproject.toml asks
for is pinned there, to a version its range admits (else pip refuses the pair, or a
dependency goes unpinned and the committed reports stop being reproducible)."""

from __future__ import annotations

import tomllib

from conftest import ROOT
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version


def _pins() -> dict[str, Version]:
    pins = {}
    for row in (ROOT / "constraints.txt").read_text().splitlines():
        row = row.strip()
        if not row or row.startswith("#"):
            continue
        name, _, pinned = row.partition("==")
        assert pinned, f"constraints.txt: {row!r} is not an exact pin (name==version)"
        pins[canonicalize_name(name)] = Version(pinned)
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    rows = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        rows += extra
    return [Requirement(row) for row in rows]


def _violations(requirements, pins) -> list[str]:
    out = []
    for req in requirements:
        name = canonicalize_name(req.name)
        if name not in pins:
            out.append(f"constraints.txt does not pin {req.name} ({req})")
        elif not req.specifier.contains(pins[name], prereleases=True):
            out.append(f"constraints.txt pins {req.name}=={pins[name]}, outside {req}")
    return out


def test_every_requirement_is_pinned_within_its_range():
    requirements = _requirements()
    assert len(requirements) >= 10  # the parse found pyproject's lists
    assert _violations(requirements, _pins()) == []


def test_the_check_names_an_unpinned_and_an_out_of_range_requirement():
    pins = {"numpy": Version("2.4.6")}
    found = _violations([Requirement("numpy>=3"), Requirement("Not_Pinned>=1")], pins)
    assert found == ["constraints.txt pins numpy==2.4.6, outside numpy>=3",
                     "constraints.txt does not pin Not_Pinned (Not_Pinned>=1)"]
