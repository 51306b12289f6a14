"""Choosing entries of a registry (methods, pick levels) by a comma-separated list of their names."""

from __future__ import annotations


def chosen(text: str, registry: dict, what: str, also: str = "") -> list:
    """The entries named in `text`, in the order given; `what` names them in the error, which lists
    the registry's names (and `also`, e.g. " or all")."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in registry]
    if unknown or not names:
        raise ValueError(f"unknown {what} {', '.join(unknown) or '(none given)'}; choose from {', '.join(registry)}{also}")
    return [registry[n] for n in names]
