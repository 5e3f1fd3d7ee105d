"""Property-based tests of spec parsing: any YAML document and any mutation of a valid spec
gets exit code 0 or 2 from ``bikepark validate``, one line and never a traceback, within a
memory budget."""

from __future__ import annotations

import copy
import tracemalloc

import yaml
from click.testing import CliRunner
from conftest import SMALL_SPEC
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bikepark.cli import main
from bikepark.experiment.spec import SpecError, loads_spec

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
#: Peak Python memory one validation may take [bytes].
MEMORY_BUDGET = 64 * 2**20

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**40, max_value=10**40),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.sampled_from(["linspace", "degrees", "gains", "initial", "k1", "x", "theta", "plant",
                     "sensing", "null", "1e-3", "-.inf", "polar_bicycle", "controller"]),
)
documents = st.recursive(
    scalars,
    lambda children: st.one_of(st.lists(children, max_size=4),
                               st.dictionaries(st.one_of(st.text(max_size=8), st.integers()),
                                               children, max_size=4)),
    max_leaves=25,
)


def _validate(text: str, tmp_path) -> None:
    path = tmp_path / "spec.yaml"
    path.write_text(text)
    tracemalloc.start()
    try:
        result = CliRunner().invoke(main, ["validate", str(path)])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert result.exit_code in (0, 2), (text, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        (text, result.exception)
    assert "Traceback" not in result.output
    if result.exit_code == 2:
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    assert peak < MEMORY_BUDGET, peak


@SETTINGS
@given(doc=documents)
def test_random_documents_are_valid_or_one_line_errors(doc, tmp_path_factory):
    try:
        text = yaml.safe_dump(doc)
    except yaml.YAMLError:
        return
    _validate(text, tmp_path_factory.mktemp("doc"))


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


BASE = yaml.safe_load(SMALL_SPEC + "plant: {steer_limit: 0.6}\nsensing: {sample_time: 0.1}\n")
PATHS = [p for p in _paths(BASE) if p]


@st.composite
def mutations(draw):
    doc = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            leaf = path[-1]
            action = draw(st.sampled_from(["replace", "delete", "add"]))
            if action == "replace":
                parent[leaf] = draw(documents)
            elif action == "delete":
                del parent[leaf]
            elif isinstance(parent, dict):
                parent[draw(st.text(min_size=1, max_size=8))] = draw(documents)
        except (KeyError, IndexError, TypeError):
            continue
    return doc


@SETTINGS
@given(doc=mutations())
def test_mutated_specs_are_valid_or_one_line_errors(doc, tmp_path_factory):
    _validate(yaml.safe_dump(doc), tmp_path_factory.mktemp("mut"))


def test_the_base_spec_is_valid():
    """The mutations start from a valid spec, so the properties above see both outcomes."""
    spec = loads_spec(yaml.safe_dump(BASE))
    assert spec.n_cases == 2 and spec.realistic
    bad = copy.deepcopy(BASE)
    bad["plant"]["steer_limit"] = -1
    try:
        loads_spec(yaml.safe_dump(bad))
    except SpecError as exc:
        assert "plant.steer_limit" in str(exc)
    else:
        raise AssertionError("a negative steering limit was accepted")


#: Pieces of YAML text: structure, anchors and aliases, tags (safe and unsafe), merge
#: keys, scalars at the edges of the float range, control characters.
YAML_TOKENS = ["name: ", "t", "cases:", "\n", "  ", "- ", "[", "]", "{", "}", ", ", ": ",
               "&a ", "*a", "*b", "? ", "<<: ", "!!binary ", "!!python/object:os.system ",
               "!!float ", "!!int ", "!!set ", "!!timestamp ", "'", '"', "#", "---\n", "...",
               "1e308", "1e309", "-.inf", ".nan", "0x1F", "0o17", "1_000", "~", "null",
               "linspace: ", "degrees: ", "gains: ", "initial: ", "k1: ", "x: ", "|\n",
               ">\n", "%YAML 1.2\n", "\t", "\x00", "\x85", "é", "2001-12-14", "9" * 400]


@SETTINGS
@given(pieces=st.lists(st.sampled_from(YAML_TOKENS), max_size=40))
def test_random_yaml_text_parses_or_raises_the_one_line_spec_error(pieces):
    """Any text (not only what yaml.safe_dump writes): a Spec, or a SpecError of one
    line; never another exception type."""
    text = "".join(pieces)
    try:
        loads_spec(text, "random.yaml")
    except SpecError as exc:
        message = str(exc)
        assert message.startswith("random.yaml") and "\n" not in message, message
