"""tdc-hil: a hardware-in-the-loop style CAN-bus servo bench for friction-compensation control.

The Python API (:mod:`tdc_hil.api`), importable from here: :func:`load_experiment`, :func:`run`,
:func:`sweep`, :func:`open_log`, :func:`info`, :func:`compare`, and the types they return. The
names load on first use, so ``import tdc_hil`` (and every process of the bench) stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from tdc_hil.host.native import install as _install_native
from tdc_hil.version import __version__

_install_native()   # the compiled hot path (tdc_hil.host.native), when built and fresh, before any module of it loads

if TYPE_CHECKING:
    from tdc_hil.api import (
        FRAME_DTYPE,
        Experiment,
        Log,
        RunResult,
        Runs,
        compare,
        info,
        load_experiment,
        open_log,
        run,
        sweep,
    )

__all__ = ["FRAME_DTYPE", "Experiment", "Log", "RunResult", "Runs", "__version__", "compare", "info",
           "load_experiment", "open_log", "run", "sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from tdc_hil import api

        return getattr(api, name)
    raise AttributeError(f"module 'tdc_hil' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
