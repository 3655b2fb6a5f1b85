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


def _eval(node: ast.AST) -> float:
    if isinstance(node, ast.Expression):
        return _eval(node.body)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval(node.left), _eval(node.right))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval(node.operand))
    raise ValueError("only numbers, pi, e and + - * / ** are allowed")


def parse_number(v: Any) -> Any:
    """Turn an expression string into a float; leave anything else to pydantic."""
    if isinstance(v, str):
        try:
            return float(_eval(ast.parse(v.strip(), mode="eval")))
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError) as exc:
            raise ValueError(f"cannot read {v!r} as a number ({exc})") from None
    if isinstance(v, list):
        return [parse_number(x) for x in v]
    return v


Number = Annotated[float, BeforeValidator(parse_number)]
NumberOrList = Annotated[Union[float, list[float]], BeforeValidator(parse_number)]
