"""formation-mpc: decentralized MPC of robot teams carrying one payload in formation.

The short way in is :func:`simulate`; see :mod:`formation_mpc.api`.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["RunResult", "simulate", "__version__"]


def __getattr__(name: str) -> Any:
    # lazy, so that `formation-mpc --help` does not import the numerics
    if name in ("simulate", "RunResult"):
        from formation_mpc import api

        return getattr(api, name)
    raise AttributeError(name)
