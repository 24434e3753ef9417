"""One declaration per quantity a user writes: its name, units, physical constraint,
plausible range, off value and default, and whether it is static (docs/extending.md).

A ``Quantity`` is declared once, where the quantity lives: as the metadata of a
configuration dataclass field (``field(...)``: the scenario distribution's ranges, a
controller's gains) or in a declaration tuple (the robot file's ``[robot]`` and
``[limits]`` keys). Everything else is derived from the declarations: the checks
(``Quantity.check``: the error names the quantity, its units and the bad value, and a value
outside the plausible range names the likely unit slip), unknown keys ("did you mean"),
the off values, the random draws (keyed by the quantity's name, ``draw_key``), the report
and Monte-Carlo columns, the generated docs tables (``markdown_table``) and the bad-input
test cases (``bad_values``).

Kinds: ``scalar`` (a number), ``range`` (a uniform (lo, hi) pair, drawn per scenario),
``prob`` (a probability in [0, 1], drawn as a Bernoulli event), ``flag`` (true/false),
``choice`` (one of ``choices``), ``points`` (a list of [x, y] pairs, any length),
``names`` (a table of strings, e.g. ``wheel_joints = {left = "...", right = "..."}``) and
``signs`` (a table of +1/-1, e.g. ``wheel_signs = {left = 1, right = -1}``).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import zlib
from typing import Any

import jax

MAX_ABS = 1e12  # no quantity in SI units comes near (and squares stay finite)
KINDS = ("scalar", "range", "prob", "flag", "choice", "points", "names", "signs", "text")
CONSTRAINTS = {
    "real": ("a real number", lambda x: True),
    "positive": ("positive", lambda x: x > 0),
    "nonneg": ("non-negative", lambda x: x >= 0),
    "nonzero": ("non-zero", lambda x: x != 0),
    "unit": ("in [0, 1]", lambda x: 0 <= x <= 1),
    "open_unit": ("in [0, 1)", lambda x: 0 <= x < 1),
    "above_minus_one": ("above -1", lambda x: x > -1),
    "abs_below_one": ("in (-1, 1)", lambda x: -1 < x < 1),
}
# unit slips a plausible-range refusal names: (what the user probably typed, factor to SI)
UNIT_SLIPS = {
    "m": (("centimetres", 1e-2), ("millimetres", 1e-3)),
    "kg": (("grams", 1e-3),),
    "kg m^2": (("kg cm^2", 1e-4), ("g cm^2", 1e-7), ("g mm^2", 1e-9)),
    "rad/s": (("rpm", 2 * math.pi / 60), ("degrees per second", math.pi / 180)),
    "N m": (("N cm", 1e-2), ("mN m", 1e-3)),
    "m/s": (("cm/s", 1e-2), ("km/h", 1 / 3.6)),
    "s": (("milliseconds", 1e-3),),
}


@dataclasses.dataclass(frozen=True)
class Quantity:
    """A declared quantity.

    Attributes:
      name: the key users write (file key, flag name ``--set name=value``).
      units: SI units ("-" for a ratio).
      doc: one line: what it is.
      kind: one of ``KINDS``.
      constraint: the physical constraint, a key of ``CONSTRAINTS`` (each bound of a range).
      plausible: (lo, hi) a real robot's value lies in, or None; outside it is refused
        with the likely unit slip.
      default: the value when not given (a range's default range).
      off: the value that turns the effect off (ranges: a zero-width range).
      static: part of the compiled program's key (not a traced input).
      scale: how a default stated for Drishti scales to a robot ('mass', 'length',
        'width', 'torque', 'inertia', 'height'), or None.
      gate: the name of the ``prob`` quantity whose event switches this range on.
      per_wheel: drawn once per wheel (right, left): two report columns ``name_r``, ``name_l``.
      choices: the allowed values of a ``choice``.
      required: a file must state it.
      inf_ok: +inf is allowed and means "none" (a limit not stated).
      tune: a gain's (lo, hi) bounds for the tuners' log-scaled parameterisation (None:
        not tuned by default); ``coords`` the coordinates tuned.
    """

    name: str
    units: str
    doc: str
    kind: str = "scalar"
    constraint: str = "real"
    plausible: tuple | None = None
    default: Any = None
    off: Any = None
    static: bool = False
    scale: str | None = None
    gate: str | None = None
    per_wheel: bool = False
    choices: tuple = ()
    required: bool = False
    inf_ok: bool = False
    tune: tuple | None = None
    coords: tuple = ()

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"quantity {self.name}: kind must be one of {KINDS}")
        if self.constraint not in CONSTRAINTS:
            raise ValueError(f"quantity {self.name}: unknown constraint {self.constraint!r}")
        if not self.units or not self.doc:
            raise ValueError(f"quantity {self.name}: units and doc must be stated")

    # -- checks ---------------------------------------------------------------------------
    def number(self, v, where: str) -> float:
        """``v`` as a float if it is a finite number meeting the constraint and the
        plausible range; ValueError '<where>: <name> ...' naming units and value."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where}: {self.name} must be a number ({self.units}), got {v!r}")
        try:
            x = float(v)
        except OverflowError:
            x = math.inf if v > 0 else -math.inf  # an integer beyond any float
        if math.isnan(x) or (not math.isfinite(x) and isinstance(v, float)):
            raise ValueError(f"{where}: {self.name} must be finite, got {v!r}")
        if not abs(x) <= MAX_ABS:
            raise ValueError(
                f"{where}: {self.name} = {v:.6g} {self.units} is not physical "
                f"(|value| <= {MAX_ABS:g})"
            )
        noun, ok = CONSTRAINTS[self.constraint]
        if not ok(x):
            raise ValueError(f"{where}: {self.name} must be {noun} ({self.units}), got {v!r}")
        self._plausible(x, where)
        return x

    def _plausible(self, x: float, where: str) -> None:
        if self.plausible is None:
            return
        lo, hi = self.plausible
        if lo <= x <= hi:
            return
        slips = [f"{u}? {x * f:.6g} {self.units}" for u, f in UNIT_SLIPS.get(self.units, ())
                 if lo <= x * f <= hi]  # fmt: skip
        hint = (": " + " or ".join(slips)) if slips else ""
        raise ValueError(
            f"{where}: {self.name} = {x:g} {self.units} is outside the plausible range "
            f"[{lo:g}, {hi:g}] {self.units}{hint}"
        )

    def pair(self, v, where: str) -> tuple:
        """A ``range`` value as a checked (lo, hi) tuple of floats."""
        if (
            not isinstance(v, (tuple, list))
            or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            or not all(math.isfinite(x) for x in v)
        ):
            raise ValueError(
                f"{where}: {self.name} must be a finite (lo, hi) pair ({self.units}), got {v!r}"
            )
        lo, hi = (self.number(x, where) for x in v)
        if lo > hi:
            raise ValueError(f"{where}: {self.name}: lo > hi in {tuple(v)!r}")
        return (lo, hi)

    def check(self, v, where: str):
        """``v`` checked and converted for this quantity's kind (ValueError naming it)."""
        if self.kind == "range":
            return self.pair(v, where)
        if self.kind in ("scalar", "prob"):
            if self.inf_ok and v == math.inf and not isinstance(v, bool):
                return math.inf  # "not stated": no limit
            return self.number(v, where)
        if self.kind == "flag":
            if not isinstance(v, bool):
                raise ValueError(f"{where}: {self.name} must be true or false, got {v!r}")
            return v
        if self.kind == "choice":
            if v not in self.choices:
                raise ValueError(
                    f"{where}: {self.name} must be one of {', '.join(map(repr, self.choices))}, "
                    f"got {v!r}"
                )
            return v
        if self.kind == "points":
            return self._points(v, where)
        if self.kind in ("names", "signs"):
            return self._names(v, where)
        if not isinstance(v, str):
            raise ValueError(f"{where}: {self.name} must be a string, got {v!r}")
        return v

    def _points(self, v, where: str) -> tuple:
        if not isinstance(v, (list, tuple)) or not v:
            raise ValueError(
                f"{where}: {self.name} must be a non-empty list of [x, y] pairs "
                f"({self.units}), got {v!r}"
            )
        out = []
        for i, p in enumerate(v):
            if not isinstance(p, (list, tuple)) or len(p) != 2:
                raise ValueError(f"{where}: {self.name}[{i}] must be an [x, y] pair, got {p!r}")
            out.append(tuple(self.number(c, f"{where}: {self.name}[{i}]") for c in p))
        return tuple(out)

    def _names(self, v, where: str) -> tuple:
        keys = tuple(self.choices)
        if not isinstance(v, dict) or set(v) != set(keys):
            raise ValueError(
                f"{where}: {self.name} must be a table with exactly the keys "
                f"{', '.join(keys)}, got {v!r}"
            )
        for k in keys:
            if self.kind == "signs":
                if isinstance(v[k], bool) or v[k] not in (1, -1):
                    raise ValueError(f"{where}: {self.name}.{k} must be 1 or -1, got {v[k]!r}")
            elif not isinstance(v[k], str) or not v[k].strip():
                raise ValueError(f"{where}: {self.name}.{k} must be a non-empty string")
        return tuple(int(v[k]) if self.kind == "signs" else v[k] for k in keys)

    def bad_values(self) -> list:
        """Values this quantity must refuse, each expressible in TOML (the generated
        bad-input test cases: tests/test_bad_inputs.py)."""
        neg = {"positive": -1.0, "nonneg": -1.0, "unit": -1.0, "open_unit": -1.0,
               "above_minus_one": -1.5, "abs_below_one": -1.0}.get(self.constraint)  # fmt: skip
        if self.kind in ("scalar", "prob"):
            out = ["x", True, math.nan, -math.inf]
            out += [neg] if neg is not None else []
            out += [0.0] if self.constraint in ("positive", "nonzero") else []
            out += [1.5] if self.constraint in ("unit", "open_unit") else []
            if self.plausible is not None:
                out.append(self.plausible[1] * 10 + 10)
            return out
        if self.kind == "range":
            out: list = ["x", True, [1.0], [2.0, 1.0], [0.0, math.nan]]
            out += [[neg, 0.0]] if neg is not None else []
            out += [[0.5, 1.5]] if self.constraint in ("unit", "open_unit") else []
            return out
        if self.kind in ("flag", "choice"):
            return ["yes?", 1]
        if self.kind == "points":
            return [[], [[1.0]], "x", [[0.0, "x"]]]
        return [1.0]


def field(default=dataclasses.MISSING, **kw):
    """A dataclass field declaring its ``Quantity`` (``Quantity(name=<field>, **kw)``)
    in its metadata; the name is filled in by ``declared``."""
    return dataclasses.field(default=default, metadata={"quantity": kw})


def declared(cls) -> tuple[Quantity, ...]:
    """The ``Quantity`` of every field of the dataclass ``cls`` that declares one, in
    field order (the default is the field's default unless the declaration states it)."""
    out = []
    for f in dataclasses.fields(cls):
        kw = f.metadata.get("quantity")
        if kw is None:
            continue
        kw = dict(kw)
        kw.setdefault("default", None if f.default is dataclasses.MISSING else f.default)
        out.append(Quantity(name=f.name, **kw))
    return tuple(out)


def by_name(quantities) -> dict:
    """{name: Quantity} of the declarations ``quantities``."""
    return {q.name: q for q in quantities}


def unknown_key(where: str, key: str, known, what: str = "key") -> ValueError:
    """A ValueError for an unknown ``key``, with the closest known names."""
    near = difflib.get_close_matches(str(key), list(known), n=2, cutoff=0.6)
    hint = f"; did you mean {' or '.join(near)}?" if near else ""
    return ValueError(f"{where}: unknown {what} {key!r}{hint} (known: {', '.join(sorted(known))})")


def name_hash(name: str) -> int:
    """A stable 31-bit hash of a quantity's name (crc32; never Python's salted ``hash``)."""
    return zlib.crc32(name.encode()) & 0x7FFFFFFF


def draw_key(key, name: str):
    """The random key of quantity ``name`` in a scenario: the scenario key folded with
    ``name_hash(name)``, so adding a quantity changes no other quantity's draw."""
    return jax.random.fold_in(key, name_hash(name))


def _fmt_value(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, tuple):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    if isinstance(v, float):
        return "inf" if v == math.inf else f"{v:g}"
    return str(v).lower() if isinstance(v, bool) else str(v)


def markdown_table(quantities) -> str:
    """The docs table of ``quantities`` (docs are generated from this; tests/test_docs
    checks the checked-in copy)."""
    rows = [
        "| name | units | kind | constraint | plausible | default | off | what it is |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for q in quantities:
        plaus = "-" if q.plausible is None else f"[{q.plausible[0]:g}, {q.plausible[1]:g}]"
        kind = q.kind + (", static" if q.static else "") + (", per wheel" if q.per_wheel else "")
        kind += f", if {q.gate}" if q.gate else ""
        numeric = q.kind in ("scalar", "range", "prob", "points")
        cons = CONSTRAINTS[q.constraint][0] if numeric else "-"
        rows.append(
            f"| `{q.name}` | {q.units} | {kind} | {cons} | {plaus} | "
            f"{_fmt_value(q.default)} | {_fmt_value(q.off)} | {q.doc} |"
        )
    return "\n".join(rows) + "\n"
