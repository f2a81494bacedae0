"""What `mapgpt` shows: score tables, the terminal replay of an episode, the top-down PNG (matplotlib, `[plot]`).

What other layers and users may import from `mapgpt_cli.report`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.report.plot import draw_episode_png as draw_episode_png
    from mapgpt_cli.report.replay import build_replay as build_replay
    from mapgpt_cli.report.replay import load_replay as load_replay
    from mapgpt_cli.report.replay_render import render_replay as render_replay
    from mapgpt_cli.report.tables import FORMATS as FORMATS
    from mapgpt_cli.report.tables import render as render
    from mapgpt_cli.report.tables import render_json as render_json
    from mapgpt_cli.report.tables import render_table as render_table

__getattr__ = lazy_exports(__name__)
