"""`mapgpt sweep`: a grid of RunConfigs over one schedule, its status, shards, estimate and table.

What other layers and users may import from `mapgpt_cli.sweep`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.sweep.estimate import estimate_sweep as estimate_sweep
    from mapgpt_cli.sweep.merging import merge_sweep as merge_sweep
    from mapgpt_cli.sweep.scheduling import execute_sweep as execute_sweep
    from mapgpt_cli.sweep.status import sweep_status as sweep_status
    from mapgpt_cli.sweep.sweep_spec import SweepCell as SweepCell
    from mapgpt_cli.sweep.sweep_spec import SweepSpec as SweepSpec
    from mapgpt_cli.sweep.sweep_spec import build_spec as build_spec
    from mapgpt_cli.sweep.table import SweepTable as SweepTable
    from mapgpt_cli.sweep.table import build_sweep_table as build_sweep_table
    from mapgpt_cli.sweep.table import render_sweep as render_sweep

__getattr__ = lazy_exports(__name__)
