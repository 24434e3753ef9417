"""``--set NAME=VALUE``: a scenario distribution's quantity from the command line, parsed
by its declaration (docs/quantities.md)."""

from __future__ import annotations


def parse_sets(items) -> tuple:
    """((name, value), ...) of ``--set`` items, each value parsed by its declaration's kind
    (a range 'LO:HI', a number, true/false, a name); ValueError names the flag and the key
    (an unknown name with the closest declared ones)."""
    from wmr_jax.model import distributions
    from wmr_jax.model import quantity as Q

    decl = Q.by_name(distributions.QUANTITIES)
    out = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name:
            raise ValueError(f"--set: expected NAME=VALUE, got {item!r}")
        if name not in decl:
            raise Q.unknown_key("--set", name, decl, "quantity")
        out[name] = _set_value(decl[name], text)
    try:  # each value against its declaration, up front
        distributions.with_overrides(distributions.Distribution(), out.items())
    except ValueError as e:
        raise ValueError(f"--set: {e}") from None
    return tuple(out.items())


def _set_value(q, text: str):
    def num(s):
        try:
            return float(s)
        except ValueError:
            raise ValueError(f"--set {q.name}: {s!r} is not a number ({q.units})") from None

    if q.kind == "range":
        lo, sep, hi = text.partition(":")
        if not sep:
            raise ValueError(f"--set {q.name}: a range is LO:HI ({q.units}), got {text!r}")
        return (num(lo), num(hi))
    if q.kind == "flag":
        if text.lower() not in ("true", "false"):
            raise ValueError(f"--set {q.name}: true or false, got {text!r}")
        return text.lower() == "true"
    if q.kind == "choice":
        return text
    return num(text)
