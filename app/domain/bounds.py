"""Bound checks for the fields of settings dataclasses: the problems, worded ``<field> must be >= <bound>``.

A NaN field fails every bound (the checks are ``not value >= bound``, never ``value < bound``).
"""

from __future__ import annotations


def at_least(obj: object, bound: float, *names: str) -> list[str]:
    """A problem for each field ``name`` of ``obj`` that is not >= ``bound``."""
    return [f"{n} must be >= {bound:g}" for n in names if not getattr(obj, n) >= bound]


def above(obj: object, bound: float, *names: str) -> list[str]:
    """A problem for each field ``name`` of ``obj`` that is not > ``bound``."""
    return [f"{n} must be > {bound:g}" for n in names if not getattr(obj, n) > bound]
