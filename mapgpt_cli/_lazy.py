"""Lazy exports for the subpackages' faces: a name's module is imported on first use, not with the package.

A face names each export once, as `from <module> import X as X` in its `if TYPE_CHECKING:` block
(the explicit re-export form mypy and ruff understand); at run time that block is read back from
the face's source, once, to know which module holds which name.
"""

from __future__ import annotations

import ast
import importlib
import sys
from collections.abc import Callable
from pathlib import Path


def exported_names(source: str, filename: str = "<face>") -> dict[str, str]:
    """Name -> module, read from the top-level `if TYPE_CHECKING:` block of a face's source."""
    table: dict[str, str] = {}
    for node in ast.parse(source, filename=filename).body:
        if not (isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"):
            continue
        for stmt in node.body:
            # Only absolute `from m import X as X`: anything else would be a name the lazy table cannot serve.
            if not (isinstance(stmt, ast.ImportFrom) and stmt.module and stmt.level == 0):
                raise ImportError(
                    f"{filename}:{stmt.lineno}: a face's TYPE_CHECKING block holds only `from m import X as X`"
                )
            for alias in stmt.names:
                if alias.asname != alias.name:
                    raise ImportError(
                        f"{filename}:{stmt.lineno}: re-export {alias.name!r} as `{alias.name} as {alias.name}`"
                    )
                table[alias.name] = stmt.module
    return table


def lazy_exports(package: str) -> Callable[[str], object]:
    """A module `__getattr__` serving the names of the package's TYPE_CHECKING block, and `__all__`, on first use."""
    table: dict[str, str] = {}

    def exports() -> dict[str, str]:
        if not table:
            path = Path(str(sys.modules[package].__file__))
            table.update(exported_names(path.read_text(encoding="utf-8"), filename=str(path)))
        return table

    def __getattr__(name: str) -> object:
        if name == "__all__":
            value: object = sorted(exports())
        elif name in exports():
            value = getattr(importlib.import_module(exports()[name]), name)
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)  # later look-ups skip this function
        return value

    return __getattr__
