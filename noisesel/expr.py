"""Numbers in configs may be written as small arithmetic expressions of ``pi``.

``"-pi/5"``, ``"pi/3"`` and ``"2*pi*0.5"`` are accepted wherever a number
is, so that configs can state the paper's values exactly.  Only numbers,
``pi``, ``e``, + − * / ** and parentheses are allowed; nothing is executed.

A function of time (:func:`parse_time_function`, e.g. a byzantine agent's lie ``"0.5*sin(10*t)"``) may also
use ``t`` and the functions of :data:`FUNCTIONS`; it is checked the same way and evaluated with numpy over an
array of times.
"""

from __future__ import annotations

import ast
import math
import operator
from typing import Annotated, Any, Union

import numpy as np
from pydantic import BeforeValidator

__all__ = ["parse_number", "Number", "NumberOrList", "FUNCTIONS", "parse_time_function", "TimeFunction"]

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


#: the functions a function of time may call
FUNCTIONS = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "sqrt": np.sqrt, "abs": np.abs,
             "tanh": np.tanh, "sign": np.sign}


class TimeFunction:
    """A checked expression of ``t`` (s), evaluated elementwise over an array of times."""

    def __init__(self, text: str, tree: ast.AST) -> None:
        self.text = text
        self._tree = tree

    def __call__(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        with np.errstate(all="ignore"):
            out = np.broadcast_to(np.asarray(_eval_t(self._tree, t), dtype=float), t.shape)
        return np.array(out)

    def __repr__(self) -> str:
        return f"TimeFunction({self.text!r})"


def _eval_t(node: ast.AST, t: np.ndarray, depth: int = 0):
    if depth > MAX_DEPTH:
        raise ValueError(f"nested more than {MAX_DEPTH} deep")
    if isinstance(node, ast.Expression):
        return _eval_t(node.body, t, depth + 1)
    if isinstance(node, ast.Name) and node.id == "t":
        return t
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS:
        if len(node.args) != 1 or node.keywords:
            raise ValueError(f"{node.func.id}() takes one argument")
        return FUNCTIONS[node.func.id](_eval_t(node.args[0], t, depth + 1))
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        left, right = _eval_t(node.left, t, depth + 1), _eval_t(node.right, t, depth + 1)
        if isinstance(node.op, ast.Pow) and np.any(np.abs(right) > 1e4):
            raise ValueError("an exponent beyond ±10⁴")
        return _OPS[type(node.op)](left, right)
    if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval_t(node.operand, t, depth + 1))
    if isinstance(node, ast.Call):
        raise ValueError(f"only the functions {', '.join(FUNCTIONS)} may be called")
    return _eval(node, depth)


def parse_time_function(v: Any) -> TimeFunction:
    """A :class:`TimeFunction` from a string such as ``"0.5*sin(10*t)"`` (a number is a constant).

    The expression may use numbers, ``t``, ``pi``, ``e``, + − * / ** and the :data:`FUNCTIONS`; it is tried on
    t = 0 … 10 s, and one that is not finite there is refused.
    """
    if isinstance(v, TimeFunction):
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = repr(float(v))
    if not isinstance(v, str):
        raise ValueError("a function of time is a string such as \"0.5*sin(10*t)\"")
    text = v.strip()
    if len(text) > MAX_LENGTH:
        raise ValueError(f"an expression of {len(text)} characters (at most {MAX_LENGTH})")
    shown = text if len(text) <= 40 else text[:37] + "..."
    try:
        tree = ast.parse(text, mode="eval")
        f = TimeFunction(text, tree)
        probe = f(np.linspace(0.0, 10.0, 101))
    except (SyntaxError, ValueError, TypeError, ZeroDivisionError, OverflowError, RecursionError,
            MemoryError) as exc:
        raise ValueError(f"cannot read {shown!r} as a function of t ({exc})") from None
    if not np.all(np.isfinite(probe)):
        raise ValueError(f"{shown!r} is not finite for every t in [0, 10] s")
    return f
