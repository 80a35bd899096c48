"""Method names -> factories. ``make_method(name, ...)`` builds a fresh method per episode."""

from __future__ import annotations

from typing import Any, Callable

from scp_wbc.methods.base import Method


class UnknownMethodError(ValueError):
    """A method name that is not registered."""


def _scp(**kw: Any) -> Method:
    from scp_wbc.methods.scp import SCPMethod

    return SCPMethod(**kw)


def _dp(**kw: Any) -> Method:
    from scp_wbc.methods.dp import DPMethod

    return DPMethod(**kw)


def _mdp(**kw: Any) -> Method:
    from scp_wbc.methods.mdp import MDPMethod

    return MDPMethod(**kw)


def _acp(**kw: Any) -> Method:
    from scp_wbc.methods.acp import ACPMethod

    return ACPMethod(**kw)


def _expert(**kw: Any) -> Method:
    from scp_wbc.methods.expert import ExpertMethod

    return ExpertMethod(**kw)


#: name -> factory(**kwargs) -> Method
METHODS: dict[str, Callable[..., Method]] = {"scp": _scp, "dp": _dp, "mdp": _mdp, "acp": _acp, "expert": _expert}
#: methods that execute the learned policy's intents
LEARNED = ("scp", "dp", "mdp", "acp")


def method_names() -> list[str]:
    return list(METHODS)


def make_method(name: str, **kwargs: Any) -> Method:
    """A new method instance; ``kwargs`` go to its constructor (e.g. ``prior=`` for SCP)."""
    try:
        factory = METHODS[name]
    except KeyError:
        raise UnknownMethodError(f"unknown method {name!r}; known: {', '.join(METHODS)}") from None
    return factory(**kwargs)
