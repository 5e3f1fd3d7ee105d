"""The parameter records (bikepark.params): every configuration dataclass has one field per
record (names, order, defaults) and a numpydoc "Parameters" section naming each record
with its unit; the dataclasses' checks and the spec validator report the records' rules;
a controller written against the documented interface keeps working."""

from __future__ import annotations

import inspect
import math
from dataclasses import MISSING, dataclass, fields
from typing import ClassVar

import pytest

from bikepark.controllers import (
    CONTROLLERS,
    DEFAULT_CONTROLLER,
    ControllerParams,
    ControllerType,
    Parameter,
)
from bikepark.controllers.optimal import Optimal
from bikepark.errors import ParameterError
from bikepark.experiment.spec import SpecError, parse_spec
from bikepark.params import ParameterSet, by_name
from bikepark.planning.limits import LIMITS_PARAMETERS, Limits
from bikepark.plant import PLANT_FIELDS, PLANT_PARAMETERS, Plant
from bikepark.plant.body import BODY_PARAMETERS, Body
from bikepark.plant.scene import RECTANGLE_PARAMETERS, SLOT_PARAMETERS, Rectangle, Slot
from bikepark.sim.case import (
    NOISE_PARAMETERS,
    PAPER_GAINS,
    PARK_TOLERANCE_PARAMETERS,
    SAMPLE_TIME,
    SEED,
    ParkTolerance,
    Sensing,
)

#: Every dataclass declared by records, with its records.
DECLARED = [(Plant, PLANT_PARAMETERS), (ParkTolerance, PARK_TOLERANCE_PARAMETERS),
            (Limits, LIMITS_PARAMETERS), (Body, BODY_PARAMETERS), (Slot, SLOT_PARAMETERS),
            (Rectangle, RECTANGLE_PARAMETERS),
            *((c.params, c.parameters) for c in CONTROLLERS.values())]
IDS = [cls.__name__ for cls, _ in DECLARED]


def numpydoc_entries(doc: str) -> dict[str, str]:
    """``{name: description}`` of the "Parameters" section of a numpydoc docstring (an
    entry ``a, b : float`` names both)."""
    lines = inspect.cleandoc(doc).splitlines()
    entries, names = {}, []
    for k in range(lines.index("Parameters") + 2, len(lines)):
        line = lines[k]
        if k + 1 < len(lines) and lines[k + 1] and set(lines[k + 1]) == {"-"}:
            break  # the title of the next section
        if line and not line.startswith(" "):
            names = [n.strip() for n in line.split(" : ")[0].split(",")]
            entries.update(dict.fromkeys(names, ""))
        elif line.strip():
            for n in names:
                entries[n] += " " + line.strip()
    return entries


@pytest.mark.parametrize("cls, records", DECLARED, ids=IDS)
def test_fields_are_the_records_in_order_with_their_defaults(cls, records):
    """A controller's fields may leave the defaults to its records (the spec and
    ``ControllerType.make`` fill them in); every other set states them."""
    assert tuple(f.name for f in fields(cls)) == tuple(p.name for p in records)
    controller = issubclass(cls, ControllerParams)
    for f, p in zip(fields(cls), records, strict=True):
        if p.required or (controller and f.default is MISSING):
            assert f.default is MISSING, f.name
        else:
            assert f.default == p.default, f.name


@pytest.mark.parametrize("cls, records", DECLARED, ids=IDS)
def test_numpydoc_names_every_record_with_its_unit(cls, records):
    entries = numpydoc_entries(cls.__doc__)
    assert set(entries) == {p.name for p in records}
    for p in records:
        assert f"[{p.unit}]" in entries[p.name], (p.name, entries[p.name])


def test_sensing_follows_its_records():
    assert [f.name for f in fields(Sensing)] == ["sample_time", "noise", "seed"]
    defaults = {f.name: f.default for f in fields(Sensing)}
    assert defaults["sample_time"] == SAMPLE_TIME.default
    assert defaults["seed"] == SEED.default
    assert defaults["noise"] == tuple(p.default for p in NOISE_PARAMETERS)
    entries = numpydoc_entries(Sensing.__doc__)
    assert set(entries) == {"sample_time", "noise", "seed"}
    assert f"[{SAMPLE_TIME.unit}]" in entries["sample_time"]
    assert f"[{SEED.unit}]" in entries["seed"]
    for p in NOISE_PARAMETERS:
        assert f"[{p.unit}]" in entries["noise"] and f"``{p.name}" in entries["noise"]


def test_rules_in_words():
    """Hand-written expectations of the rendering."""
    plant = by_name(PLANT_PARAMETERS)
    assert CONTROLLERS["polar_bicycle"].parameters[1].rule() == "k2 > 1 (Theorem 1)"
    assert plant["steer_limit"].rule() == \
        "steer_limit > 0 and steer_limit < pi/2 (eq. bicycle_cartesian; or none)"
    assert plant["steer_limit"].rule(degrees=True, null="null for none") == \
        "steer_limit > 0 and steer_limit < 90 degrees (eq. bicycle_cartesian; or null for none)"
    assert plant["steer_lag"].rule() == "steer_lag >= 0"
    assert SEED.rule() == "seed an integer in [0, 2**63)"
    assert NOISE_PARAMETERS[2].rule() == "noise std >= 0"
    assert by_name(LIMITS_PARAMETERS)["steer_limit"].rule() == \
        "steer_limit > 0 and steer_limit < pi/2 (eq. bicycle_cartesian)"


def test_values_none_and_integers():
    plant = by_name(PLANT_PARAMETERS)
    assert plant["accel_limit"].check(None) is None
    assert plant["accel_lag"].check(-0.0) == 0.0 and math.copysign(1, plant["accel_lag"]
                                                                    .check(-0.0)) == 1.0
    with pytest.raises(ParameterError, match="must be a real number"):
        plant["accel_lag"].check(None)
    big = 2**62 + 1  # not a float: it stays exact
    assert SEED.check(big) == big and isinstance(SEED.check(big), int)
    for bad in (1.0, True, -1, 2**63):
        with pytest.raises(ParameterError, match=r"seed an integer in \[0, 2\*\*63\)"):
            SEED.check(bad)
    assert Sensing(seed=big).seed == big


@pytest.mark.parametrize("cls, records", [(Plant, PLANT_PARAMETERS),
                                          (ParkTolerance, PARK_TOLERANCE_PARAMETERS),
                                          (Limits, LIMITS_PARAMETERS)], ids=str)
def test_construction_reports_the_records_rule(cls, records):
    valid = {"wheelbase": 2.7, "steer_limit": 0.5, "accel_limit": 2.0}
    for p in records:
        for bad in _violations(p):
            kw = {k: v for k, v in valid.items() if k in {q.name for q in records}}
            kw[p.name] = bad
            with pytest.raises(ParameterError) as info:
                cls(**kw)
            assert info.value.rule == p.rule() and info.value.name == \
                cls.ERROR_PREFIX + p.name


def _violations(p: Parameter) -> list[float]:
    out = []
    if p.greater_than is not None:
        out.append(p.greater_than)
    if p.at_least is not None:
        out.append(p.at_least - 1.0)
    if p.less_than is not None:
        out.append(p.less_than)
    if p.at_most is not None:
        out.append(p.at_most + 1.0)
    return out


#: A one-case run spec; a test adds its section.
SPEC = {"name": "records", "wheelbase": 2.7, "target": {"x": 0.0, "y": 0.0, "theta": 0.0},
        "horizon": 2.0, "dt": 0.1,
        "cases": {"g": {"gains": dict(zip(CONTROLLERS[DEFAULT_CONTROLLER].shorthand,
                                          PAPER_GAINS["forward"], strict=True)),
                        "initial": dict.fromkeys(("x", "theta", "v"), 0.0) | {"y": 1.0}}}}


def _spec(**sections):
    return parse_spec({**SPEC, **sections}, "r.yaml")


@pytest.mark.parametrize("section, records", [
    ("plant", PLANT_PARAMETERS), ("park_tolerance", PARK_TOLERANCE_PARAMETERS),
    ("sensing", (SAMPLE_TIME,)), ("sensing.noise", NOISE_PARAMETERS)])
def test_the_spec_reports_the_records_rule(section, records):
    """Every bound of every record, violated in a spec, is one line naming the key and
    the record's rule (an angle's bounds in degrees, null for none)."""
    full = {"park_tolerance": {"rho": 0.1, "theta": 0.1, "v": 0.1}}
    for p in records:
        for bad in _violations(p):
            values = dict(full.get(section, {}), **{p.name: bad})
            given = ({"sensing": {"sample_time": 0.02, "noise": values}}
                     if section == "sensing.noise" else {section: values})
            with pytest.raises(SpecError) as info:
                _spec(**given)
            rule = p.rule(degrees=True, null="null for none")
            assert str(info.value).startswith(f"r.yaml: {section}.{p.name} = ")
            assert str(info.value).endswith(f": must satisfy {rule}"), str(info.value)


def test_the_spec_plant_keys_are_the_records():
    with pytest.raises(SpecError) as info:
        _spec(plant={"steer_limt": 0.5})
    allowed = ", ".join([*(p.name for p in PLANT_PARAMETERS), "body"])
    assert f"(allowed: {allowed})" in str(info.value)
    assert "did you mean 'steer_limit'" in str(info.value)
    assert PLANT_FIELDS == tuple(p.name for p in PLANT_PARAMETERS)
    s = _spec(plant={"steer_limit": {"degrees": [30, None]}})
    assert [c.case.plant.steer_limit for c in s.iter_cases()] == [math.radians(30), None]


def test_the_planners_limits_share_the_plants_rules():
    plant = by_name(PLANT_PARAMETERS)
    for p in LIMITS_PARAMETERS:
        if p.name in plant:
            q = plant[p.name]
            assert (p.unit, p.greater_than, p.at_least, p.less_than, p.angle, p.source) == \
                (q.unit, q.greater_than, q.at_least, q.less_than, q.angle, q.source)


def test_limits_from_a_plant_follow_eq_opt_limits():
    """docs/controllers.md, eq. opt_limits, by hand: f = limit_factor times the plant's
    steering, steering-rate and acceleration limits, accel where none, no jerk limit."""
    car = Plant(2.7, steer_limit=0.6, steer_rate_limit=0.4, accel_limit=3.0,
                accel_rate_limit=5.0)
    opt = Optimal(0.5, 1.5, 2.0, 1.0, 2.5, 1.5, 1.0, 0.5, 0.9, 0.0, 60.0, 0.02)
    assert opt.limits(car) == Limits(2.5, 0.9 * 0.6, 1.0, steer_rate_limit=0.9 * 0.4,
                                     speed_limit=1.5)
    assert opt.limits(Plant(2.7, accel_limit=1.0)) == Limits(2.5, 0.9 * 0.5, 0.9,
                                                             speed_limit=1.5)
    assert Limits.from_plant(car) == Limits(2.7, 0.6, 3.0, steer_rate_limit=0.4)
    with pytest.raises(ParameterError, match="steer_limit"):
        Limits.from_plant(Plant(2.7, accel_limit=1.0))  # no steering limit anywhere


# -- a controller written against the documented interface ------------------------------


@dataclass(frozen=True)
class Crawl(ControllerParams):
    """A hand-documented controller parameter set.

    Parameters
    ----------
    speed : float
        Crawl speed [m/s].
    wheelbase : float
        The controller's L [m].
    """

    TYPE: ClassVar[str] = "crawl"
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = (
        Parameter("speed", "m/s", "crawl speed", default=0.3, greater_than=0.0),
        Parameter("wheelbase", "m", "the controller's L", greater_than=0.0),
    )

    speed: float
    wheelbase: float


class _Undocumented(ParameterSet):
    """A set without a Parameters section.

    Notes
    -----
    Kept after the written section.
    """

    PARAMETERS = (Parameter("gain", "1/s", "a gain", default=1.0, greater_than=0.0),)


def test_a_controller_written_against_the_interface_keeps_working():
    ctype = ControllerType("crawl", Crawl, None, "a test controller")
    c = ctype.make(wheelbase=2.0)
    assert (c.speed, c.canonical(), list(c.as_array())) == \
        (0.3, {"type": "crawl", "speed": 0.3, "wheelbase": 2.0}, [0.3, 2.0])
    with pytest.raises(ParameterError, match=r"speed = -1 violates speed > 0"):
        Crawl(-1.0, 2.0)
    assert "Crawl speed [m/s]." in Crawl.__doc__  # its own docs are kept
    doc = _Undocumented.__doc__
    assert doc.index("Parameters") < doc.index("Notes") and "a gain [1/s]" in doc.lower()
    assert numpydoc_entries(doc) == {"gain": " A gain [1/s]; gain > 0; default 1."}
