"""Zoo-style value strings (``policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ReLU)"``), parsed, never run.

RL Baselines3 Zoo evaluates such strings with ``eval``; a hyperparameter file from someone else
could then run any code. :func:`parse_expression` reads the same strings from their syntax tree
and accepts only:

- literals: numbers, strings, ``True``/``False``/``None``, lists, tuples, dicts, and ``-x``;
- ``dict(key=value, ...)``, ``list(...)`` and ``tuple(...)`` of such values;
- the classes a policy takes by name: ``nn.<activation>`` (any activation module of
  ``torch.nn``, e.g. ``nn.ReLU``, ``nn.Tanh``) and ``th.optim.<optimizer>``
  (``SGD``, ``Adam``, ``AdamW``, ``RMSprop``, ``Adagrad``); ``torch.`` or ``th.`` may prefix
  ``nn.``.

Anything else (names, other attributes, calls, subscripts, comprehensions, operators) is
refused with an :class:`ExpressionError` that names what was found and what is allowed.
"""

from __future__ import annotations

import ast
from typing import Any

import torch as th
from torch.nn.modules import activation as _activation

from sb3_kwta.errors import ExpressionError

__all__ = ["ALLOWED", "ExpressionError", "parse_expression"]


def _classes() -> dict[str, type]:
    names: dict[str, type] = {}
    for name in _activation.__all__:
        cls = getattr(_activation, name)
        if isinstance(cls, type) and issubclass(cls, th.nn.Module) and name != "MultiheadAttention":
            for prefix in ("nn.", "th.nn.", "torch.nn."):
                names[prefix + name] = cls
    for name in ("SGD", "Adam", "AdamW", "RMSprop", "Adagrad"):
        for prefix in ("th.optim.", "torch.optim."):
            names[prefix + name] = getattr(th.optim, name)
    return names


#: The dotted class names an expression may use, and the classes they stand for.
ALLOWED: dict[str, type] = _classes()
_CONSTRUCTORS = {"dict": dict, "list": list, "tuple": tuple}
_HELP = (
    "allowed: literals (numbers, strings, True/False/None, lists, tuples, dicts), dict(...), "
    "list(...), tuple(...), nn.<activation> such as nn.ReLU, th.optim.<SGD|Adam|AdamW|RMSprop|Adagrad>"
)


def _dotted(node: ast.expr) -> str | None:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        return ".".join([node.id, *reversed(parts)])
    return None


def _value(node: ast.expr, text: str) -> Any:
    def refuse(what: str) -> ExpressionError:
        return ExpressionError(f"{what} is not allowed in {text!r}; {_HELP}")

    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _value(node.operand, text)
        if isinstance(operand, (int, float)) and not isinstance(operand, bool):
            return -operand if isinstance(node.op, ast.USub) else operand
        raise refuse(f"the sign of {ast.unparse(node.operand)}")
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_value(e, text) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict):
        if any(k is None for k in node.keys):
            raise refuse("'**' unpacking")
        return {_value(k, text): _value(v, text) for k, v in zip(node.keys, node.values)}  # type: ignore[arg-type]
    if isinstance(node, (ast.Attribute, ast.Name)):
        name = _dotted(node)
        if name in ALLOWED:
            return ALLOWED[name]
        raise refuse(f"the name {ast.unparse(node)}")
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _CONSTRUCTORS:
        if node.func.id == "dict":
            if node.args or any(k.arg is None for k in node.keywords):
                raise refuse("dict() with positional or '**' arguments")
            return {k.arg: _value(k.value, text) for k in node.keywords}
        if node.keywords or len(node.args) > 1:
            raise refuse(f"{node.func.id}() with more than one argument")
        return _CONSTRUCTORS[node.func.id](_value(node.args[0], text) if node.args else ())
    if isinstance(node, ast.Call):
        raise refuse(f"calling {ast.unparse(node.func)}")
    raise refuse(f"{ast.unparse(node)} (a {type(node).__name__})")


def parse_expression(text: str) -> Any:
    """The value of a zoo-style expression string, from its syntax tree (see the module doc).

    :raises ExpressionError: a syntax error, or anything beyond the allowed expressions
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{text!r} is not a valid expression ({exc.msg}); {_HELP}") from None
    return _value(tree.body, text)
