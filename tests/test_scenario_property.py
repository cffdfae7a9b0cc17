"""Property test of the scenario loader: any document either loads (and then validates) or raises ScenarioError.

The documents are built from the schema itself (the default Scenario, walked field by field): random subsets of
the known keys, unknown keys, the right or a wrong variant tag, and leaf values that are the default, a
perturbed default, or garbage (nan, inf, negatives, huge integers, strings, lists of the wrong length, None,
nested mappings); plus raw garbage text and ``key.path=value`` overrides.
"""

import dataclasses
import json
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drake_afc.scenario import Scenario, load_scenario
from drake_afc.validation import ScenarioError

CONTROLLER_TAGS = ["ReferenceImpedance", "JointInverseDynamics", "AdaptiveFuzzy", "Oracle", "NoSuchController"]
SETTINGS = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _fields(obj) -> list[str]:
    """The field names of a scenario dataclass or of an embedded Drake config (pybind: ``__fields__``)."""
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj)]
    return [f.name for f in getattr(type(obj), "__fields__", ())]


def _is_schema(obj) -> bool:
    return bool(_fields(obj)) and not isinstance(obj, (int, float, str, list))


def _controller_defaults() -> dict:
    import drake_afc.scenario as sc

    return {name: getattr(sc, name)() for name in CONTROLLER_TAGS if hasattr(sc, name)}


# --- values ---------------------------------------------------------------------------------------------------
garbage_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**20, 10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, -1, -1e-9, 1e308, -0.0]),
    st.text(max_size=6))
garbage = st.recursive(garbage_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=8), st.dictionaries(st.text(max_size=5), inner, max_size=3)), max_leaves=6)


def _near(default):
    """Values of the default's type, some in and some out of range."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.one_of(st.just(default), st.integers(-3, 30))
    if isinstance(default, float):
        return st.one_of(st.just(default), st.floats(-2 * abs(default) - 1, 2 * abs(default) + 1),
                         st.sampled_from([0.0, -default, math.nan, math.inf, 1]))
    if isinstance(default, str):
        return st.one_of(st.just(default), st.text(max_size=8))
    if isinstance(default, list):
        item = st.floats(-3.0, 3.0)
        return st.one_of(st.just(list(default)), st.lists(item, min_size=len(default), max_size=len(default)),
                         st.lists(item, max_size=9), st.lists(st.sampled_from([math.nan, math.inf, 0.0, -1.0]),
                                                              min_size=len(default), max_size=len(default)))
    return st.none()


def _value(default, depth: int):
    # Mostly plausible values (so that many documents load and the validators run), sometimes garbage.
    if _is_schema(default):
        return st.one_of(_mapping(default, depth + 1), _mapping(default, depth + 1), garbage)
    if default is None:  # an Optional field: None, a number, a list or garbage
        return st.one_of(st.none(), st.floats(-5.0, 5.0), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
                         garbage)
    return st.one_of(st.just(default), st.just(default), _near(default), garbage)


@st.composite
def _mapping(draw, default, depth: int = 0):
    """A mapping of a random subset of ``default``'s fields (plus maybe unknown keys), as (tag, dict)."""
    names = _fields(default)
    chosen = draw(st.lists(st.sampled_from(names), unique=True, max_size=min(len(names), 5)))
    doc = {name: draw(_value(getattr(default, name), depth)) for name in chosen}
    if draw(st.integers(0, 19)) == 0:
        doc[draw(st.text(min_size=1, max_size=6))] = draw(garbage_scalars)
    return doc


@st.composite
def scenario_documents(draw):
    doc = draw(_mapping(Scenario()))
    if draw(st.booleans()):  # a tagged controller of one of the variants (or an unknown one)
        tag = draw(st.sampled_from(CONTROLLER_TAGS))
        defaults = _controller_defaults()
        body = draw(_mapping(defaults[tag])) if tag in defaults else draw(st.dictionaries(
            st.text(max_size=4), garbage_scalars, max_size=2))
        doc["controller"] = ("!" + tag, body)
    return doc


def to_yaml(value) -> str:
    """Flow-style YAML of a generated document (``(tag, mapping)`` pairs become ``!Tag {...}``)."""
    if isinstance(value, tuple):
        tag, body = value
        return f"{tag} {to_yaml(body)}"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))}: {to_yaml(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(to_yaml(v) for v in value) + "]"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    return json.dumps(value)


def loads_or_scenario_error(**kwargs) -> None:
    try:
        scenario = load_scenario(**kwargs)
    except ScenarioError as error:
        assert str(error) and "\n" not in str(error).strip(), repr(error)
        return
    scenario.validate()  # what loaded is valid


@SETTINGS
@given(scenario_documents())
def test_random_documents_load_or_raise_scenario_error(doc):
    loads_or_scenario_error(text=to_yaml(doc))


@SETTINGS
@given(st.text(max_size=60))
def test_garbage_text_loads_or_raises_scenario_error(text):
    loads_or_scenario_error(text=text)


def _leaf_paths(obj, prefix="") -> list[str]:
    paths = []
    for name in _fields(obj):
        value = getattr(obj, name)
        path = f"{prefix}{name}"
        paths.append(path)
        if _is_schema(value):
            paths.extend(_leaf_paths(value, path + "."))
    return paths


OVERRIDE_PATHS = _leaf_paths(Scenario()) + ["nonsense", "surface.nonsense", "controller.kp", "a..b", ""]


@SETTINGS
@given(st.sampled_from(OVERRIDE_PATHS), st.one_of(garbage.map(to_yaml), st.text(max_size=12)),
       st.sampled_from(["", "!AdaptiveFuzzy {}", "!JointInverseDynamics {}"]))
def test_random_overrides_load_or_raise_scenario_error(path, value, controller):
    overrides = ([f"controller={controller}"] if controller else []) + [f"{path}={value}"]
    loads_or_scenario_error(overrides=overrides)
