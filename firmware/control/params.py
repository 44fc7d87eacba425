"""Gains dataclasses that carry their own validation: one schema for Python and TOML.

A field is declared with :func:`param`; its metadata (a :class:`Check`) holds
the kind, the range, the unit and the doc string::

    @gains_dataclass
    class MyGains:
        k: tuple = param((1.0, 1.0, 1.0), VEC3, gt=0, unit="1/s", doc="Outer-loop gains.")
        mode: str = param("fast", CHOICE, choices=("fast", "slow"), doc="...")

        def _validate(self):          # optional: checks across fields
            ...

:func:`gains_dataclass` makes the class a frozen dataclass whose
``__post_init__`` checks and converts every field (numbers to ``float``,
3-vectors to tuples of floats) and raises ``ValueError("MyGains.k = (1, -1,
1), expected 3 numbers > 0")``, then calls ``_validate``; and it appends the
numpydoc ``Attributes`` section, built from the metadata, to the class
docstring. The scenario parser (:mod:`cosim.scenario`) derives its
``[controller.*]`` tables from the same metadata (:func:`toml_checks`), with
the stricter TOML types (a list, not any sequence) and the same "expected"
text, so that a rule is written once.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["Check", "param", "gains_dataclass", "validate_fields", "toml_checks",
           "NUMBER", "VEC3", "NUMBER_OR_VEC3", "BOUNDS", "BOOL", "CHOICE"]

#: the kinds of a field
NUMBER, VEC3, NUMBER_OR_VEC3, BOUNDS, BOOL, CHOICE = (
    "number", "vec3", "number_or_vec3", "bounds", "bool", "choice")
_KINDS = (NUMBER, VEC3, NUMBER_OR_VEC3, BOUNDS, BOOL, CHOICE)


def _real(v, toml: bool) -> bool:
    if isinstance(v, bool):
        return False
    if toml:
        return isinstance(v, (int, float))
    return isinstance(v, numbers.Real)


@dataclass(frozen=True)
class Check:
    """How one field is validated and converted.

    Attributes
    ----------
    kind : {"number", "vec3", "number_or_vec3", "bounds", "bool", "choice"}
        A finite number; three of them; either (a number stands for three equal
        ones); ``(low, high)`` with ``0 <= low < high``; a bool; one of ``choices``.
    gt, ge, le : float or None
        Range of a number (of each entry of a vector): ``> gt``, ``>= ge``, ``<= le``.
    choices : tuple or callable
        The options of a ``choice`` (a callable returning them if they can grow
        at run time, e.g. the adaptive law's variants).
    unit, doc : str
        For the docstring and reports.
    """
    kind: str
    gt: float | None = None
    ge: float | None = None
    le: float | None = None
    choices: Any = ()
    unit: str = ""
    doc: str = ""

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"Check.kind = {self.kind!r}, expected one of {list(_KINDS)}")

    def options(self) -> list:
        """The options of a ``choice``, in order."""
        c = self.choices
        return list(c() if callable(c) else c)

    def _range(self) -> str:
        if self.gt is not None and self.le is not None:
            return f" in ({self.gt:g}, {self.le:g}]"
        if self.ge is not None and self.le is not None:
            return f" in [{self.ge:g}, {self.le:g}]"
        if self.gt is not None:
            return f" > {self.gt:g}"
        if self.ge is not None:
            return f" >= {self.ge:g}"
        if self.le is not None:
            return f" <= {self.le:g}"
        return ""

    @property
    def expected(self) -> str:
        """What a valid value is, as error messages say it (``"a number > 0"``)."""
        k = self.kind
        if k == NUMBER:
            return "a number" + self._range()
        if k == VEC3:
            return "3 numbers" + self._range()
        if k == NUMBER_OR_VEC3:
            return "a number" + self._range() + " or 3 of them"
        if k == BOUNDS:
            return "[low, high] with 0 <= low < high"
        if k == BOOL:
            return "true or false"
        return f"one of {self.options()!r}"

    def _ok(self, x: float) -> bool:
        return (math.isfinite(x) and (self.gt is None or x > self.gt)
                and (self.ge is None or x >= self.ge) and (self.le is None or x <= self.le))

    def _number(self, v, toml):
        if not _real(v, toml) or not self._ok(float(v)):
            raise ValueError(self.expected)
        return float(v)

    def _seq(self, v, toml) -> tuple:
        """``v`` as a tuple (TOML: only from a list), or ``ValueError(expected)``."""
        if toml and not isinstance(v, list):
            raise ValueError(self.expected)
        try:
            return tuple(v)
        except TypeError:
            raise ValueError(self.expected) from None

    def _vec3(self, v, toml):
        t = self._seq(v, toml)
        if len(t) != 3 or not all(_real(a, toml) and self._ok(float(a)) for a in t):
            raise ValueError(self.expected)
        return tuple(float(a) for a in t)

    def convert(self, v, *, toml: bool = False):
        """The checked, converted value; ``ValueError(self.expected)`` if invalid.

        ``toml=True``: the value comes from a TOML file, so a vector must be a
        list and a number an int or a float; a ``number_or_vec3`` number stays
        a number. Otherwise any sequence and any real number (numpy's
        included) are accepted, and a ``number_or_vec3`` becomes 3 floats.
        """
        try:
            return self._convert(v, toml)
        except OverflowError:              # an integer too large for a float
            raise ValueError(self.expected) from None

    def _convert(self, v, toml):
        k = self.kind
        if k == NUMBER:
            return self._number(v, toml)
        if k == VEC3:
            return self._vec3(v, toml)
        if k == NUMBER_OR_VEC3:
            if _real(v, toml):
                x = self._number(v, toml)
                return x if toml else (x, x, x)
            return self._vec3(v, toml)
        if k == BOUNDS:
            t = self._seq(v, toml)
            if len(t) != 2 or not all(_real(a, toml) and math.isfinite(float(a)) for a in t) \
                    or not 0 <= float(t[0]) < float(t[1]):
                raise ValueError(self.expected)
            return (float(t[0]), float(t[1]))
        if k == BOOL:
            if not isinstance(v, bool):
                raise ValueError(self.expected)
            return v
        if v not in self.options():
            raise ValueError(self.expected)
        return v


def param(default, kind: str, *, gt=None, ge=None, le=None, choices=(), unit: str = "",
          doc: str = ""):
    """A dataclass field whose metadata is its :class:`Check` (see module docs)."""
    return dataclasses.field(default=default, metadata={
        "check": Check(kind, gt=gt, ge=ge, le=le, choices=choices, unit=unit, doc=doc)})


def validate_fields(obj) -> None:
    """Check and convert every :func:`param` field of a frozen dataclass instance.

    Raises
    ------
    ValueError
        ``"<Class>.<field> = <value>, expected <what>"`` for the first bad field.
    """
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        chk = f.metadata.get("check")
        if chk is None:
            continue
        v = getattr(obj, f.name)
        try:
            conv = chk.convert(v)
        except ValueError as e:
            raise ValueError(f"{cls}.{f.name} = {v!r}, expected {e}") from None
        object.__setattr__(obj, f.name, conv)


def _doc_section(cls) -> str:
    lines = ["", "    Attributes", "    ----------"]
    for f in dataclasses.fields(cls):
        chk = f.metadata.get("check")
        if chk is None:
            continue
        unit = f" ({chk.unit})" if chk.unit else ""
        # options that can grow at run time are not listed (nor evaluated at class creation)
        what = "a registered name" if callable(chk.choices) else chk.expected
        lines.append(f"    {f.name} : {what}{unit}, default {f.default!r}")
        if chk.doc:
            lines.append(f"        {chk.doc}")
    return "\n".join(lines) + "\n"


def gains_dataclass(cls=None, *, doc: bool = True):
    """Class decorator: a frozen dataclass validated by its fields' metadata.

    Every field must be declared with :func:`param`. ``__post_init__`` runs
    :func:`validate_fields`, then the class's own ``_validate()`` if it has
    one (checks across fields). With ``doc`` the numpydoc ``Attributes``
    section is generated from the metadata and appended to the docstring.
    """
    def wrap(c):
        own = c.__dict__.get("_validate")

        def __post_init__(self):
            validate_fields(self)
            if own is not None:
                own(self)
        c.__post_init__ = __post_init__
        dc = dataclass(frozen=True)(c)
        for f in dataclasses.fields(dc):
            if "check" not in f.metadata:
                raise TypeError(f"{dc.__name__}.{f.name}: declare gains fields with param()")
        if doc:
            dc.__doc__ = (dc.__doc__ or dc.__name__).rstrip() + "\n" + _doc_section(dc)
        return dc
    return wrap if cls is None else wrap(cls)


def toml_checks(cls) -> dict[str, tuple[Callable[[Any], Any], Any]]:
    """``field -> (check(value) -> converted or ValueError(expected), default)``
    for a TOML table of a gains dataclass (:mod:`cosim.scenario`)."""
    out = {}
    for f in dataclasses.fields(cls):
        chk = f.metadata["check"]
        out[f.name] = ((lambda v, _c=chk: _c.convert(v, toml=True)), f.default)
    return out
