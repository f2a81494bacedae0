"""Loopback servers for tests, benchmarks and recorded examples; shipped, never imported by the product.

`http_server` is the reusable HTTP layer (a thread on 127.0.0.1, a request log), `faults` the
seeded fault plans, `limits` a provider's rate limits, `responders` what a scripted server
answers (`navgpt_responder` NavGPT's ReAct replies), `scripted_server` the Chat Completions server (`python -m mapgpt_cli.testing.scripted_server`),
`server_profiles` what real servers (OpenAI's reasoning models, llama.cpp) refuse and how they say it.
Names load on first use, so `python -m mapgpt_cli.testing.scripted_server` runs its module once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.testing.faults import FAULT_KINDS as FAULT_KINDS
    from mapgpt_cli.testing.faults import TRANSIENT_FAULTS as TRANSIENT_FAULTS
    from mapgpt_cli.testing.faults import FaultPlan as FaultPlan
    from mapgpt_cli.testing.http_server import LOOPBACK as LOOPBACK
    from mapgpt_cli.testing.http_server import Exchange as Exchange
    from mapgpt_cli.testing.http_server import LoopbackServer as LoopbackServer
    from mapgpt_cli.testing.http_server import RecordedRequest as RecordedRequest
    from mapgpt_cli.testing.limits import ProviderLimits as ProviderLimits
    from mapgpt_cli.testing.limits import request_cost as request_cost
    from mapgpt_cli.testing.navgpt_responder import navgpt_responder as navgpt_responder
    from mapgpt_cli.testing.responders import Responder as Responder
    from mapgpt_cli.testing.responders import ScriptedHTTPError as ScriptedHTTPError
    from mapgpt_cli.testing.responders import estimate_usage as estimate_usage
    from mapgpt_cli.testing.responders import first_move_responder as first_move_responder
    from mapgpt_cli.testing.responders import parse_action_options as parse_action_options
    from mapgpt_cli.testing.scripted_server import CHAT_PATH as CHAT_PATH
    from mapgpt_cli.testing.scripted_server import MODELS_PATH as MODELS_PATH
    from mapgpt_cli.testing.scripted_server import PROFILES as PROFILES
    from mapgpt_cli.testing.scripted_server import ScriptedChatServer as ScriptedChatServer
    from mapgpt_cli.testing.server_profiles import ServerProfile as ServerProfile
    from mapgpt_cli.testing.token_usage import TokenUsage as TokenUsage

__getattr__ = lazy_exports(__name__)
