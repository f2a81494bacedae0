"""The command line: one module per command; `main` is the `mapgpt` entry point.

What other layers and users may import from `mapgpt_cli.cli`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.cli.app import app as app
    from mapgpt_cli.cli.app import main as main

__getattr__ = lazy_exports(__name__)
