"""The one way configs are validated: ``require*`` helpers raising :class:`ScenarioError` naming the field.

Every config of the package (the scenario's sections, the controllers', the force loop's, the faults', the
singularity guard's) validates with these, so every bad value fails the same way: one line,
``<dotted.field> must be <range>, got <value>``. Each config's ``validate(path)`` checks its own fields with them;
an entry point that is handed a config checks it with :func:`validated`, which runs those checks once per set of
values. The bottom layer of the package: it imports nothing of it.
"""

import math
import reprlib
import sys

import numpy as np

# The largest gain a controller config accepts (ReferenceImpedance, JointInverseDynamics; in their units): gains are
# bounded so that the loop's modes leave the integrator a step (at 1e308 an error-controlled run shrinks its step
# without end).
MAX_GAIN = 1e6
# The smallest step (s) of a controller's closed-loop IK pre-pass (JointInverseDynamics, and AdaptiveFuzzy's and
# Oracle's tube centres): the pre-pass runs before the simulation, uninterrupted by max_wall_time, and takes
# ~3 s at 1e-4 s on paper_fig3 (its time grows as 1 / ik_step).
MIN_IK_STEP = 1e-4
# At most this many characters of an offending value are shown in a message.
MAX_SHOWN_VALUE = 200
_SHORT_REPR = reprlib.Repr()
_SHORT_REPR.maxlevel, _SHORT_REPR.maxlist, _SHORT_REPR.maxdict = 3, 8, 4
_SHORT_REPR.maxstring = _SHORT_REPR.maxother = _SHORT_REPR.maxlong = 80


class ScenarioError(ValueError):
    """A scenario, a config or an override is malformed or out of range; the message names the field.

    The message is one line (whitespace runs, e.g. PyYAML's multi-line marks, are collapsed): the CLI prints it
    as ``drake-afc: invalid scenario: <message>``."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


def validated(config, *args):
    """``config`` once ``config.validate(*args)`` has passed for the values it holds now.

    A config reaches several entry points (a scenario: load_scenario, simulate, build_diagram; a controller's,
    force loop's or guard's config: the scenario's check and the system it configures), each of which must refuse a
    bad value whoever calls it. The checks run once per set of values: the config remembers the values that passed
    (its repr, every field and nested config, floats exactly: 0.1 ms against 0.5 ms for the scenario's checks) and
    checks again only when they differ, so a value changed after a check is checked again."""
    with np.printoptions(precision=17, floatmode="unique", threshold=sys.maxsize):
        values = repr(config)
        if config.__dict__.get("_passed_values") == values:
            return config
        config.validate(*args)
        config.__dict__["_passed_values"] = repr(config)
    return config


def shown(value) -> str:
    """``repr(value)`` for a message, at most MAX_SHOWN_VALUE characters; built without the full repr (an anchor
    bomb's value expands to gigabytes)."""
    text = _SHORT_REPR.repr(value)
    return text if len(text) <= MAX_SHOWN_VALUE else text[:MAX_SHOWN_VALUE - 3] + "..."


def is_real(value) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def require(condition: bool, path: str, message: str) -> None:
    """Raises ScenarioError "<path> <message>" unless ``condition``."""
    if not condition:
        raise ScenarioError(f"{path} {message}")


def require_range(value, path: str, low: float = -math.inf, high: float = math.inf, *, open_low: bool = False,
                  unit: str = "") -> float:
    """Checks a finite number in [low, high] ((low, high] with ``open_low``); the message names the range."""
    text = _range_text(low, high, open_low) or "a finite number"
    require(_in_range(value, low, high, open_low), path,
            f"must be {text}{' ' + unit if unit else ''}, got {shown(value)}")
    return float(value)


def _range_text(low: float, high: float, open_low: bool) -> str:
    """"> low", ">= low", "in [low, high]" or "in (low, high]"; "" for no bound."""
    if low == -math.inf and high == math.inf:
        return ""
    if high == math.inf:
        return f"{'>' if open_low else '>='} {low:g}"
    return f"in {'(' if open_low else '['}{low:g}, {high:g}]"


def _in_range(value, low: float, high: float, open_low: bool) -> bool:
    return is_real(value) and (value > low if open_low else value >= low) and value <= high


def require_positive(value, path: str, unit: str = "") -> float:
    return require_range(value, path, 0.0, open_low=True, unit=unit)


def require_non_negative(value, path: str, unit: str = "") -> float:
    return require_range(value, path, 0.0, unit=unit)


def require_choice(value, choices, path: str) -> None:
    require(value in choices, path, f"must be one of {', '.join(map(repr, choices))}, got {shown(value)}")


def require_bool(value, path: str) -> None:
    require(isinstance(value, bool), path, f"must be true or false, got {value!r}")


def require_vector_range(values, size: int, path: str, low: float = -math.inf, high: float = math.inf, *,
                         open_low: bool = False, unit: str = "") -> np.ndarray:
    """Checks ``size`` finite numbers, each in [low, high] ((low, high] with ``open_low``)."""
    ok = (isinstance(values, (list, tuple)) and len(values) == size
          and all(_in_range(v, low, high, open_low) for v in values))
    text = _range_text(low, high, open_low)
    bound = f" {text}{' ' + unit if unit else ''}" if text else ""
    require(ok, path, f"must be {size} finite numbers{bound}, got {shown(values)}")
    return np.asarray(values, dtype=float)


def require_finite_vector(values, size: int, path: str, limit: float = math.inf, unit: str = "") -> np.ndarray:
    """Checks ``size`` finite numbers, each in [-limit, limit]."""
    return require_vector_range(values, size, path, -limit, limit, unit=unit)
