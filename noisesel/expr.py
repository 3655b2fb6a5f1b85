"""Numbers in configs may be written as small arithmetic expressions of ``pi``.

``"-pi/5"``, ``"pi/3"`` and ``"2*pi*0.5"`` are accepted wherever a number
is, so that configs can state the paper's values exactly.  Only numbers,
``pi``, ``e``, + − * / ** and parentheses are allowed; nothing is executed.
"""

from __future__ import annotations

import ast
import math
import operator
from typing import Annotated, Any, Union

from pydantic import BeforeValidator

__all__ = ["parse_number", "Number", "NumberOrList"]

_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Pow: operator.pow, ast.USub: operator.neg, ast.UAdd: operator.pos}
_NAMES = {"pi": math.pi, "e": math.e}


#: an expression is at most this long and this deep (the paper needs "-pi/5"); a longer one is refused
#: before it is parsed, so that no input reaches Python's recursion limit
MAX_LENGTH = 200
MAX_DEPTH = 20


def _eval(node: ast.AST, depth: int = 0) -> float:
    if depth > MAX_DEPTH:
        raise ValueError(f"nested more than {MAX_DEPTH} deep")
    if isinstance(node, ast.Expression):
        return _eval(node.body, depth + 1)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        left, right = _eval(node.left, depth + 1), _eval(node.right, depth + 1)
        if isinstance(node.op, ast.Pow) and abs(right) > 1e4:
            raise ValueError("an exponent beyond ±10⁴")
        out = _OPS[type(node.op)](left, right)
        if isinstance(out, complex):
            raise ValueError("the result is a complex number")
        return out
    if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval(node.operand, depth + 1))
    raise ValueError("only numbers, pi, e and + - * / ** are allowed")


def parse_number(v: Any) -> Any:
    """Turn an expression string into a finite float; leave anything else to pydantic."""
    if isinstance(v, str):
        text = v.strip()
        if len(text) > MAX_LENGTH:
            raise ValueError(f"an expression of {len(text)} characters (at most {MAX_LENGTH})")
        try:
            out = float(_eval(ast.parse(text, mode="eval")))
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError, RecursionError, MemoryError) as exc:
            shown = text if len(text) <= 40 else text[:37] + "..."
            raise ValueError(f"cannot read {shown!r} as a number ({exc})") from None
        if not math.isfinite(out):
            raise ValueError(f"{text!r} is not a finite number")
        return out
    if isinstance(v, list):
        return [parse_number(x) for x in v]
    return v


Number = Annotated[float, BeforeValidator(parse_number)]
NumberOrList = Annotated[Union[float, list[float]], BeforeValidator(parse_number)]
