"""Spec parsing and validation: every class of bad input, expansion counts, hashing."""

from __future__ import annotations

import math
import textwrap

import pytest
from conftest import FORWARD, REVERSE, ROOT
from conftest import SMALL_SPEC as BASE

from bikepark.controllers import PolarBicycle
from bikepark.experiment import spec
from bikepark.experiment.spec import SpecError, expand, load_spec, loads_spec
from bikepark.sim import engines
from bikepark.sim.case import ParkTolerance

X = "initial: {x: "
X0 = X + "0.0"
I = "cases.forward.initial."  # noqa: E741


def with_line(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def error_of(text: str, source: str = "s.yaml") -> str:
    with pytest.raises(SpecError) as info:
        loads_spec(text, source)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(source)
    return msg


# ---------------------------------------------------------------------------
# Good specs
# ---------------------------------------------------------------------------


def test_paper_spec_is_the_papers_benchmark():
    s = load_spec(ROOT / "experiments" / "paper.yaml")
    cases = expand(s)
    assert len(cases) == 4
    got = {(c.group, c.case.y0): c.case for c in cases}
    # Sec. V of the paper: the four benchmark cases (independent hand transcription)
    fwd, rev = PolarBicycle(*FORWARD, 4.5), PolarBicycle(*REVERSE, 4.5)
    for (group, _y0), case in got.items():
        assert case.controller == (fwd if group == "forward" else rev)
        assert case.v0 == (0.0 if group == "forward" else -1.6)
        assert (case.x0, case.theta0, case.plant.wheelbase) == (0.0, 0.0, 4.5)
        assert case.plant.ideal and not case.sensing.sampled and case.loop == "normalized"
        assert (case.horizon, case.dt, case.target) == (20.0, 0.01, (0.0, 0.0, 0.0))
    assert sorted(got) == [("forward", -1.0), ("forward", 1.0), ("reverse", -1.0),
                           ("reverse", 1.0)]


def test_grid_spec_has_at_least_2000_cases():
    s = load_spec(ROOT / "experiments" / "grid.yaml")
    assert s.n_cases == len(expand(s)) == 13 * 13 * 8 * 2
    assert s.n_cases >= 2000
    assert {g.name for g in s.groups} == {"forward", "reverse"}


def test_cartesian_product_over_gains_and_initial():
    text = with_line("k1: 0.6", "k1: [0.6, 0.8]", with_line(
        X0, X + "{linspace: [-1.0, 1.0, 3]}"))
    s = loads_spec(text)
    cases = expand(s)
    assert len(cases) == 2 * 3 * 2 == len(s.groups[0])
    combos = [(c.case.controller.k1, c.case.x0, c.case.y0) for c in cases]
    # product order: gains slowest, then x, then y
    assert combos == [(k, x, y) for k in (0.6, 0.8) for x in (-1.0, 0.0, 1.0)
                      for y in (1.0, -1.0)]
    assert s.groups[0].values("controller")["k1"] == (0.6, 0.8)


def test_linspace_matches_numpy_and_num_one():
    import numpy as np

    s = loads_spec(with_line(X0, X + "{linspace: [-3.0, 7.0, 11]}"))
    np.testing.assert_allclose(s.groups[0].values("initial")["x"], np.linspace(-3, 7, 11),
                               rtol=0, atol=1e-15)
    s = loads_spec(with_line(X0, X + "{linspace: [2.5, 9.0, 1]}"))
    assert s.groups[0].values("initial")["x"] == (2.5,)


def test_degrees_and_yaml12_floats():
    text = with_line("theta: 0.0, v", "theta: {degrees: [-90, 180]}, v")
    text = with_line("dt: 0.1", "dt: 1e-1", text)
    s = loads_spec(text)
    assert s.groups[0].values("initial")["theta"] == (-math.pi / 2, math.pi)
    assert s.groups[0].dt == 0.1


def test_group_overrides():
    text = BASE + textwrap.indent(textwrap.dedent("""\
        other:
          wheelbase: 2.5
          horizon: 4.0
          dt: 0.2
          target: {x: 1.0, y: 2.0, theta: {degrees: 90}}
          gains: {k1: 1.0, k2: 2.0, k3: 1.0, k4: 1.0}
          initial: {x: 3.0, y: 0.0, theta: 0.0, v: 0.0}
    """), "  ")
    s = loads_spec(text)
    other = s.groups[1]
    assert (other.values("controller")["wheelbase"], other.horizon, other.dt) == ((2.5,), 4.0,
                                                                                 0.2)
    assert other.target == (1.0, 2.0, math.pi / 2)
    assert s.groups[0].values("controller")["wheelbase"] == (4.5,)
    assert other.case_at(0).plant.wheelbase == 2.5  # the plant follows the law's L


def test_options_defaults_and_values():
    s = loads_spec(BASE)
    assert s.options.engine == engines.DEFAULT_ENGINE
    assert (s.options.rtol, s.options.atol) == (None, None)
    assert s.options.chunk_size == spec.DEFAULT_CHUNK_SIZE
    s = loads_spec(BASE + "options: {engine: scipy, rtol: 1e-8, atol: 1.0e-9, chunk_size: 3}\n")
    assert (s.options.engine, s.options.rtol, s.options.atol, s.options.chunk_size) == (
        "scipy", 1e-8, 1e-9, 3)


def test_trajectory_columns_option():
    s = loads_spec(BASE + "options: {trajectory_columns: [v, x, theta, y]}\n")
    assert s.options.trajectory_columns == ("x", "y", "theta", "v")  # canonical order
    assert s.canonical()["options"]["trajectory_columns"] == ["x", "y", "theta", "v"]
    default = loads_spec(BASE)
    assert default.options.trajectory_columns is None
    # absent means every column, and leaves the canonical spec (and its hash) as before
    assert "trajectory_columns" not in default.canonical()["options"]
    assert s.hash != default.hash


@pytest.mark.parametrize("value,path,rule", [
    ("[x, yy]", "options.trajectory_columns[1]", "did you mean 'y'"),
    ("[t, x]", "options.trajectory_columns[0]", "t is always stored"),
    ("[]", "options.trajectory_columns", "non-empty list"),
    ("x", "options.trajectory_columns", "non-empty list"),
    ("[x, x]", "options.trajectory_columns", "duplicate"),
    ("[x, 3]", "options.trajectory_columns[1]", "unknown column"),
])
def test_trajectory_columns_errors(value, path, rule):
    msg = error_of(BASE + f"options: {{trajectory_columns: {value}}}\n")
    assert f": {path}" in msg and rule in msg, msg


def test_case_ids_deterministic_and_notation_independent():
    a = loads_spec(with_line(X0, X + "[0.0, 1.0]"))
    b = loads_spec(with_line(X0, X + "{linspace: [0, 1, 2]}"))
    assert [c.case_id for c in expand(a)] == [c.case_id for c in expand(b)]
    assert a.hash == b.hash
    ids = [c.case_id for c in expand(a)]
    assert len(set(ids)) == len(ids)
    c = loads_spec(with_line(X0, X + "[0.0, 1.5]"))
    assert c.hash != a.hash
    assert set(ids) & {x.case_id for x in expand(c)}  # the shared x0 = 0 cases keep their id
    d = loads_spec(with_line("name: t", "name: t\ndescription: reworded", a_text := with_line(
        X0, X + "[0.0, 1.0]")))
    assert d.hash == loads_spec(a_text).hash


def test_with_options_engine_override():
    s = loads_spec(BASE)
    assert s.with_options(engine="scipy").options.engine == "scipy"
    with pytest.raises(SpecError, match="options.engine"):
        s.with_options(engine="nope")


# ---------------------------------------------------------------------------
# Bad specs: one line, file, key path, value, rule
# ---------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(SpecError, match=r"nope\.yaml: no such file"):
        load_spec(tmp_path / "nope.yaml")


def test_yaml_syntax_error_names_file_and_line():
    text = BASE.replace("  forward:\n", "  forward:\n   bad: [1, 2\n", 1)
    msg = error_of(text)
    assert "YAML syntax error" in msg
    assert msg.startswith("s.yaml:")
    line = int(msg.split(":")[1])
    assert 8 <= line <= 11


def test_yaml_syntax_error_line_exact():
    text = "name: t\ncases: {a: 1}\nhorizon: [1, 2\n"
    msg = error_of(text)
    assert msg.startswith("s.yaml:4:") or msg.startswith("s.yaml:3:"), msg


def test_duplicate_key_rejected():
    text = with_line("horizon: 2.0", "horizon: 2.0\nhorizon: 3.0")
    msg = error_of(text)
    assert 'duplicate key "horizon"' in msg and "s.yaml:5:" in msg


@pytest.mark.parametrize("old,new,path,hint", [
    ("gains:", "gians:", "cases.forward.gians", "did you mean 'gains'"),
    ("k2: 1.4", "kk2: 1.4", "cases.forward.gains.kk2", "did you mean 'k2'"),
    ("gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}", "controller: {type: polar_bicycl, k1: 0.6}",
     "cases.forward.controller.type", "did you mean 'polar_bicycle'"),
    ("gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}",
     "controller: {type: polar_bicycle, k1: 0.6, k2: 1.4, k3: 1.0, kk4: 2.0}",
     "cases.forward.controller.kk4", "did you mean 'k4'"),
    ("horizon: 2.0", "horizon: 2.0\nplant: {steer_limt: 0.5}", "plant.steer_limt",
     "did you mean 'steer_limit'"),
    ("horizon: 2.0", "horizon: 2.0\nsensing: {noise: {xx: 0.1}}", "sensing.noise.xx",
     "did you mean 'x'"),
    ("horizon: 2.0", "horizn: 2.0", "horizn", "did you mean 'horizon'"),
    ("theta: 0.0, v", "theta: 0.0, vv: 0.0, v", I + "vv", "did you mean 'v'"),
    (X0, X + "{linspce: [0, 1, 2]}", I + "x.linspce",
     "did you mean 'linspace'"),
])
def test_unknown_key_did_you_mean(old, new, path, hint):
    msg = error_of(with_line(old, new))
    assert f": {path}" in msg and "unknown" in msg and hint in msg, msg


@pytest.mark.parametrize("old,new,path,rule", [
    ("k2: 1.4", "k2: 1.0", "cases.forward.gains.k2", "k2 > 1"),
    ("k2: 1.4", "k2: [1.4, 0.9]", "cases.forward.gains.k2", "k2 > 1"),
    ("k1: 0.6", "k1: 0.0", "cases.forward.gains.k1", "k1 > 0"),
    ("k3: 1.0", "k3: -1.0", "cases.forward.gains.k3", "k3 > 0"),
    ("k4: 2.0", "k4: {linspace: [-1, 1, 3]}", "cases.forward.gains.k4", "k4 > 0"),
    ("wheelbase: 4.5", "wheelbase: 0", "wheelbase", "wheelbase L > 0"),
    ("horizon: 2.0", "horizon: -1.0", "horizon", "horizon T > 0"),
    ("dt: 0.1", "dt: 0", "dt", "dt > 0"),
    ("dt: 0.1", "dt: 3.0", "dt", "dt <= horizon"),
    ("dt: 0.1", "dt: 0.3", "dt", "multiple of dt"),
    ("y: [1.0, -1.0]", "y: []", I + "y", "empty grid"),
    (X0, X + "{linspace: [0, 1, 0]}", I + "x.linspace[2]", "num >= 1"),
    (X0, X + "{linspace: [0, 1, 2.5]}", I + "x.linspace[2]",
     "integer"),
    (X0, X + "{linspace: [0, 1]}", I + "x.linspace", "[start, stop, num]"),
    (X0, X + ".nan", I + "x", "finite"),
    (X0, X + "[0.0, .inf]", I + "x[1]", "finite"),
    ("k1: 0.6", "k1: -.inf", "cases.forward.gains.k1", "finite"),
    ("wheelbase: 4.5", "wheelbase: .nan", "wheelbase", "finite"),
    (X0, X + "abc", I + "x", "must be a number"),
    (X0, X + "true", I + "x", "must be a number"),
    ("y: [1.0, -1.0]", "y: [1.0, 1.0]", I + "y", "distinct"),
    ("wheelbase: 4.5", "wheelbase: [4.5]", "wheelbase", "must be a number"),
    ("name: t", "name: 'a b/c'", "name", "letters"),
    (X0, X + "{degrees: 1}", I + "x.degrees", "unknown key"),
])
def test_bad_values(old, new, path, rule):
    msg = error_of(with_line(old, new))
    assert f": {path}" in msg, msg
    assert rule in msg, msg


@pytest.mark.parametrize("sweep, shown", [
    ("{linspace: [0.2, 2.0, 1000]}", "0.2"),   # every value out of the rule: the first
    ("[1.4, 0.75, 3.0, 1.2]", "0.75"),        # one value out, inside the list
    ("{linspace: [3.0, 1.0, 5]}", "1"),       # the last value of a falling sweep
])
def test_the_first_value_of_a_sweep_out_of_its_rule_is_shown(sweep, shown):
    """A long sweep is checked at its extremes first; one out of the rule is still named
    exactly, as a per-value check names it."""
    msg = error_of(with_line("k2: 1.4", f"k2: {sweep}"))
    assert msg == f"s.yaml: cases.forward.gains.k2 = {shown}: must satisfy k2 > 1 (Theorem 1)"


def test_value_is_shown():
    msg = error_of(with_line("k2: 1.4", "k2: 0.75"))
    assert msg == "s.yaml: cases.forward.gains.k2 = 0.75: must satisfy k2 > 1 (Theorem 1)"


def test_group_override_path_is_reported():
    text = with_line("gains:", "dt: 5.0\n    gains:")
    msg = error_of(text)
    assert ": cases.forward.dt = 5: dt <= horizon" in msg


def test_missing_keys():
    assert "cases: missing" in error_of("name: t\n")
    assert ": cases.forward.initial.v: missing" in error_of(
        with_line("theta: 0.0, v: 0.0", "theta: 0.0"))
    assert ": cases.forward.gains.k4: missing" in error_of(with_line(", k4: 2.0", ""))
    msg = error_of(with_line("horizon: 2.0\n", ""))
    assert ": cases.forward.horizon: missing" in msg and "top level or in the group" in msg


def test_wrong_types_of_sections():
    assert ": cases = [1, 2]" in error_of("name: t\ncases: [1, 2]\n")
    assert ": cases = {}" in error_of("name: t\ncases: {}\n")
    assert "must be a mapping" in error_of(with_line("target: {x: 0.0, y: 0.0, theta: 0.0}",
                                                     "target: 0.0"))
    assert "empty" in error_of("")
    assert "options.engine" in error_of(BASE + "options: {engine: scipyy}\n")
    assert "did you mean 'scipy'" in error_of(BASE + "options: {engine: scipyy}\n")
    assert "options.chunk_size" in error_of(BASE + "options: {chunk_size: 0}\n")
    assert "options.rtol" in error_of(BASE + "options: {rtol: -1.0}\n")
    assert "did you mean 'chunk_size'" in error_of(BASE + "options: {chunksize: 4}\n")


def test_excluded_set_is_not_a_spec_error():
    # a grid through the target: validation passes, the runner records 'excluded'
    s = loads_spec(with_line("y: [1.0, -1.0]", "y: [0.0, 1.0]").replace("v: 0.0", "v: 1.0"))
    assert len(expand(s)) == 2


@pytest.mark.parametrize("changes,path", [
    ({"rtol": -1.0}, "options.rtol"), ({"chunk_size": 0}, "options.chunk_size"),
    ({"engine": "euler"}, "options.engine"), ({"atol": float("nan")}, "options.atol"),
])
def test_options_are_validated_however_they_are_made(changes, path):
    """The YAML loader and with_options() go through the same checks (Options)."""
    s = loads_spec(BASE)
    with pytest.raises(SpecError, match=path):
        s.with_options(**changes)
    with pytest.raises(SpecError, match=path):
        spec.Options(**changes)


@pytest.mark.parametrize("section,value,path,rule", [
    ("plant", "{steer_limit: {degrees: 95}}", "plant.steer_limit", "< 90 degrees"),
    ("plant", "{steer_lag: -0.1}", "plant.steer_lag", "steer_lag >= 0"),
    ("plant", "{delay: 0.1}", "plant.delay", "needs sampled control"),
    ("plant", "{steer_rate_limit: 0.4}", "plant.steer_rate_limit", "needs a lag"),
    ("sensing", "{sample_time: 0}", "sensing.sample_time", "sample_time > 0"),
    ("sensing", "{noise: {x: -0.1}}", "sensing.noise.x", "noise std >= 0"),
    ("sensing", "{noise: {x: 0.1}}", "sensing.noise", "needs sampled control"),
    ("sensing", "{seed: 1.5}", "sensing.seed", "integer"),
    ("sensing", "{sample_time: 0.02, noise: {position: 0.1, y: 0.1}}", "sensing.noise.y",
     "either position or x and y"),
    ("sensing", "{sample_time: 0.02, noise: {position: -0.1}}", "sensing.noise.position",
     "noise std >= 0"),
    ("park_tolerance", "{rho: [0.1, -0.2]}", "park_tolerance.rho", "rho > 0"),
    ("park_tolerance", "{rh: 0.1}", "park_tolerance.rh", "did you mean 'rho'"),
])
def test_bad_realism_sections(section, value, path, rule):
    msg = error_of(BASE + f"{section}: {value}\n")
    assert f": {path}" in msg and rule in msg, msg


def test_a_partial_park_tolerance_takes_the_documented_defaults():
    """docs/realism.md: 1 cm, 1 degree, 1 cm/s for a key not given; the spec's hash and
    case ids equal those of the spec that writes the defaults out, or leaves the section
    out."""
    base = loads_spec(BASE)
    partial = loads_spec(BASE + "park_tolerance: {v: 0.05}\n")
    full = loads_spec(BASE + "park_tolerance: {rho: 0.01, theta: {degrees: 1}, v: 0.05}\n")
    tol = {c.case.park_tolerance for c in expand(partial)}
    assert tol == {ParkTolerance(rho=0.01, theta=math.radians(1.0), v=0.05)}
    assert partial.hash == full.hash != base.hash
    assert [c.case_id for c in expand(partial)] == [c.case_id for c in expand(full)]
    defaults = loads_spec(BASE + "park_tolerance: {rho: 0.01}\n")
    assert defaults.hash == base.hash
    assert [c.case_id for c in expand(defaults)] == [c.case_id for c in expand(base)]


def test_park_tolerance_sweeps_enter_the_product():
    """Each key is a sweep like the others: the product holds every combination, and a
    spec that sweeps nothing keeps its hash and case ids (the ids of a case depend on its
    values only)."""
    s = loads_spec(BASE + "park_tolerance: {rho: [0.01, 0.1], theta: {degrees: [1, 5]}}\n")
    n_starts = len(expand(loads_spec(BASE)))
    assert s.n_cases == 2 * 2 * n_starts
    got = {(c.case.park_tolerance.rho, c.case.park_tolerance.theta) for c in expand(s)}
    assert got == {(r, math.radians(d)) for r in (0.01, 0.1) for d in (1, 5)}
    assert len({c.case_id for c in expand(s)}) == s.n_cases
    one = loads_spec(BASE + "park_tolerance: {rho: 0.1, theta: {degrees: 5}}\n")
    swept = {c.case_id for c in expand(s)}
    assert {c.case_id for c in expand(one)} <= swept


def test_realism_sweeps_enter_the_product():
    s = loads_spec(BASE + "plant: {steer_limit: {degrees: [30, 35, null]}, delay: [0, 0.1]}\n"
                   "sensing: {sample_time: 0.02, seed: [1, 2]}\n")
    assert s.n_cases == 2 * 3 * 2 * 2 and s.realistic
    limits = {c.case.plant.steer_limit for c in expand(s)}
    assert limits == {math.radians(30), math.radians(35), None}
    assert {c.case.sensing.seed for c in expand(s)} == {1, 2}
    assert len({c.case_id for c in expand(s)}) == s.n_cases


def test_position_noise_sweeps_x_and_y_together():
    s = loads_spec(BASE + "sensing: {sample_time: 0.02, noise: {position: [0.0, 0.05], "
                   "theta: 0.01}}\n")
    noise = [c.case.sensing.noise for c in expand(s)]
    assert s.n_cases == len(noise) == 2 * 2  # 2 starts x 2 levels
    assert {n[:2] for n in noise} == {(0.0, 0.0), (0.05, 0.05)}  # x = y in every case
    assert {n[2] for n in noise} == {0.01} and {n[3] for n in noise} == {0.0}


def test_realism_spec_changes_one_factor_at_a_time():
    """experiments/realism.yaml (docs/realism.md, "The committed study"): every
    bench-/grid- group of a centre changes one setting of that centre's car, on the
    paper's benchmark starts or on the start grid, with the law tuned at 2.7 m."""
    s = load_spec(ROOT / "experiments" / "realism.yaml")
    deg = math.pi / 180
    centres = {"alone": {"steer_limit": 85 * deg, "steer_rate_limit": None,
                         "accel_limit": None, "delay": 0.0, "wheelbase": 2.7,
                         "sample_time": 0.02, "noise": 0.0},
               "car": {"steer_limit": 35 * deg, "steer_rate_limit": 25 * deg,
                       "accel_limit": 2.0, "delay": 0.0, "wheelbase": 2.7,
                       "sample_time": 0.02, "noise": 0.0}}
    factor_of = {"steer": "steer_limit", "rate": "steer_rate_limit", "accel": "accel_limit",
                 "ts": "sample_time", "delay": "delay", "noise": "noise",
                 "wheelbase": "wheelbase"}
    by_group: dict[str, list] = {}
    for c in expand(s):
        by_group.setdefault(c.group, []).append(c.case)
    seen = set()
    for name, cases in by_group.items():
        assert all(c.controller.wheelbase == 2.7 for c in cases)
        starts = {(c.x0, c.y0, c.theta0) for c in cases}
        if name.startswith("grid-"):
            assert len({(x, y) for x, y, _ in starts}) == 25
        else:
            assert {(x, y) for x, y, _ in starts} == {(0.0, 1.0), (0.0, -1.0)}
        parts = name.split("-")
        if parts[1] not in centres:
            continue
        centre = centres[parts[1]]
        swept = factor_of[parts[2]] if len(parts) == 4 else None
        values = set()
        for c in cases:
            got = {"steer_limit": c.plant.steer_limit,
                   "steer_rate_limit": c.plant.steer_rate_limit,
                   "accel_limit": c.plant.accel_limit, "delay": c.plant.delay,
                   "wheelbase": c.plant.wheelbase, "sample_time": c.sensing.sample_time,
                   "noise": c.sensing.noise[0]}
            assert c.sensing.noise[0] == c.sensing.noise[1]  # position noise: x = y
            for key, value in centre.items():
                if key != swept:
                    assert got[key] == (value if value is None else pytest.approx(value)), \
                        (name, key)
            if swept is not None:
                values.add(got[swept])
        if swept is not None:
            assert len(values) >= 4, (name, values)
            seen.add((parts[0], parts[1], swept))
    assert len(seen) == 2 * 7 + 7  # benchmark: both centres; grid: the alone centre
