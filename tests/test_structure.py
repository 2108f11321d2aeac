"""The house stays easy to live in (issue #11): size limits of the product code."""

from __future__ import annotations

import ast

from sizes import MAX_ATTRIBUTES, _attributes, breaches


def test_no_class_function_or_attribute_count_over_the_limits() -> None:
    found = breaches()
    assert not found, "\n".join(found)


def test_the_size_check_sees_a_breach() -> None:
    body = "\n".join(f"        self.a{i} = {i}" for i in range(MAX_ATTRIBUTES + 1))
    cls = ast.parse(f"class C:\n    def __init__(self):\n{body}\n").body[0]
    assert isinstance(cls, ast.ClassDef)
    assert len(_attributes(cls)) == MAX_ATTRIBUTES + 1
