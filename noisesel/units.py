"""FMI units: the base-unit exponents of the unit strings that components declare with ``param(unit=...)``.

A leaf, so that a component's units can be checked when it registers, long before an FMU is written.
"""

from __future__ import annotations

import re

from noisesel.errors import ConfigError, Problem

__all__ = ["base_units"]

#: FMI base units, and the derived symbols a unit string may use, as base-unit exponents
_SYMBOLS = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1}, "mol": {"mol": 1},
            "cd": {"cd": 1}, "rad": {"rad": 1}, "N": {"kg": 1, "m": 1, "s": -2}, "1": {}}


def base_units(unit: str) -> dict[str, int]:
    """FMI ``BaseUnit`` exponents of a unit written like ``"N.m"``, ``"rad/s2"``, ``"1/s"`` or ``"rad2"``.

    Factors are joined by ``.``, an optional ``/`` starts the denominator, and a
    trailing integer is an exponent.  An unknown symbol raises a ConfigError
    naming the unit (a component declared it with ``param(unit=...)``).
    """
    out: dict[str, int] = {}
    num, _, den = unit.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        for factor in filter(None, part.split(".")):
            mt = re.fullmatch(r"([A-Za-z]+|1)(\d*)", factor)
            if mt is None or mt.group(1) not in _SYMBOLS:
                raise ConfigError(Problem("unit", f"cannot write the unit {unit!r} as FMI base units "
                                          f"(known symbols: {', '.join(_SYMBOLS)})"))
            power = int(mt.group(2) or 1) * sign
            for sym, e in _SYMBOLS[mt.group(1)].items():
                out[sym] = out.get(sym, 0) + e * power
    return {k: v for k, v in out.items() if v}
