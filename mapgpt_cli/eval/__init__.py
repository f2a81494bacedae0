"""Scoring: one trajectory's metrics, many episodes' summary, submission files.

What other layers and users may import from `mapgpt_cli.eval`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.eval.metrics import REVERIE_SPL_MODES as REVERIE_SPL_MODES
    from mapgpt_cli.eval.metrics import EpisodeMetrics as EpisodeMetrics
    from mapgpt_cli.eval.metrics import score_episode as score_episode
    from mapgpt_cli.eval.submission import ScoreReport as ScoreReport
    from mapgpt_cli.eval.submission import parse_submission as parse_submission
    from mapgpt_cli.eval.submission import read_submission as read_submission
    from mapgpt_cli.eval.submission import score_trajectories as score_trajectories
    from mapgpt_cli.eval.summary import episodes_frame as episodes_frame
    from mapgpt_cli.eval.summary import summarize as summarize
    from mapgpt_cli.eval.summary import summarize_lines as summarize_lines
    from mapgpt_cli.eval.summary import summary_frame as summary_frame

__getattr__ = lazy_exports(__name__)
