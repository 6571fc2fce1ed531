"""Package namespaces that load their names on first use (PEP 562), so that importing one module of
a package (a subcommand's `configure`, for its `--help`) does not import JAX with the package."""

from __future__ import annotations

import importlib
import sys


def exports(package: str, names: dict[str, str]):
    """The package's `__getattr__`: `names` maps each exported name to the submodule (relative to
    `package`) that defines it; any other attribute is tried as a submodule (`emg.dataset`)."""

    def __getattr__(name: str):
        if name in names:
            value = getattr(importlib.import_module(f"{package}.{names[name]}"), name)
        else:
            try:
                value = importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as e:
                if e.name != f"{package}.{name}":
                    raise
                raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
