"""The console entry point. Importing the commands takes a moment (numpy, scipy, pandas); a
Ctrl-C during that moment should end quietly like one during a run, not with a traceback."""

from __future__ import annotations

import sys


def main() -> None:
    try:
        from mapgpt_cli.cli.app import main as app_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        sys.exit(130)
    app_main()
