"""The public surface: every exported name exists and has a docstring."""

from __future__ import annotations

import inspect

import hsuav_torch as H


def test_every_public_name_has_a_docstring() -> None:
    for name in H.__all__:
        obj = getattr(H, name)
        assert inspect.getdoc(obj), name
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if not attr.startswith("_") and callable(member):
                    assert inspect.getdoc(member), f"{name}.{attr}"
