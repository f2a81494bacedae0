"""NavGPT (Zhou et al., AAAI 2024) as a mapgpt agent: ReAct over text observations of 8 directions.

What other layers and users may import from `mapgpt_cli.agent.navgpt`; names load on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.agent.navgpt.options import NavGPTOptions as NavGPTOptions
    from mapgpt_cli.agent.navgpt.options import NavGPTSettings as NavGPTSettings
    from mapgpt_cli.agent.navgpt.policy import NavGPTAgent as NavGPTAgent
    from mapgpt_cli.agent.navgpt.policy import NavGPTPolicy as NavGPTPolicy
    from mapgpt_cli.agent.navgpt.policy import build as build
    from mapgpt_cli.agent.navgpt.template import NavGPTTemplate as NavGPTTemplate
    from mapgpt_cli.agent.navgpt.template import load_template as load_template

__getattr__ = lazy_exports(__name__)
