"""The simulator without the C++ build: connectivity graphs, view geometry, agent state and candidates.

What other layers and users may import from `mapgpt_cli.sim`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.sim.geometry import VIEW_COUNT as VIEW_COUNT
    from mapgpt_cli.sim.scan import Scan as Scan
    from mapgpt_cli.sim.scan import load_scan as load_scan
    from mapgpt_cli.sim.simulator import Candidate as Candidate
    from mapgpt_cli.sim.simulator import NavigableLocation as NavigableLocation
    from mapgpt_cli.sim.simulator import Simulator as Simulator

__getattr__ = lazy_exports(__name__)
