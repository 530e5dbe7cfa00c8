"""The one-line docstrings under dataclass fields, read from the source (for file comments)."""

from __future__ import annotations

import ast
import functools
import inspect
import re
import textwrap

__all__ = ["field_docs"]


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """``{field: docstring}`` of ``cls``'s annotated fields, whitespace and markup flattened.

    Empty if the source cannot be read (a frozen or compiled install): comments are a courtesy,
    never needed to read a file back.
    """
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    out: dict[str, str] = {}
    for a, b in zip(body, body[1:], strict=False):
        if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                and isinstance(b.value.value, str)):
            text = " ".join(b.value.value.split())
            text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text).replace("``", "")
            out[a.target.id] = text
    return out
