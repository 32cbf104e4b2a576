"""The exception tree of tdc_hil/errors.py as its docstring states it, for every exception the
package defines: who can fix it (UserError: exit 2; BenchFault: exit 1) and the builtin each resembles."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import tdc_hil
from tdc_hil import errors
from tdc_hil.errors import BenchFault, TdcHilError, UserError

# defined in the package but not raised to callers: the SDO server's signal, caught in
# firmware_sim/cia402/sdo_server.py where it becomes the abort frame on the bus (private classes, a
# module's own control flow caught in that module, are not counted either)
INTERNAL = {"tdc_hil.wire.canopen.sdo.SdoAbort"}


def defined_exceptions() -> dict[str, type[BaseException]]:
    found: dict[str, type[BaseException]] = {}
    for info in pkgutil.walk_packages(tdc_hil.__path__, "tdc_hil."):
        if info.name.endswith(".__main__"):   # entry points: importing one runs it
            continue
        module = importlib.import_module(info.name)
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == info.name and not obj.__name__.startswith("_"):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


def test_every_exception_of_the_package_is_in_the_tree() -> None:
    found = defined_exceptions()
    assert len(found) >= 12 and INTERNAL <= set(found)
    outside = {name for name, cls in found.items() if not issubclass(cls, TdcHilError)}
    assert outside == INTERNAL, outside
    for name, cls in found.items():   # a user's problem or the bench's, never both
        assert not (issubclass(cls, UserError) and issubclass(cls, BenchFault)), name

def test_each_error_is_also_the_builtin_the_docstring_says() -> None:
    assert issubclass(errors.CodecError, ValueError)
    assert issubclass(errors.BusFailure, OSError) and issubclass(errors.BusFailure, BenchFault)
    assert issubclass(errors.BenchTimeout, TimeoutError) and issubclass(errors.BenchTimeout, BenchFault)
    for cls in (errors.ConfigError, errors.BusSpecError, errors.LogFileError):
        assert issubclass(cls, UserError) and issubclass(cls, ValueError), cls
    # caught as the builtin by code that knows Python but not us
    try:
        raise errors.BusFailure("vcan0 went down")
    except OSError as exc:
        assert exc.cause == "bus" and str(exc) == "vcan0 went down"   # type: ignore[attr-defined]
    try:
        raise errors.CodecError("bad crc", "crc")
    except ValueError as exc:
        assert exc.reason == "crc"   # type: ignore[attr-defined]
