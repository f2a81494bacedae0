"""Loopback servers for tests, benchmarks and recorded examples; shipped, never imported by the product.

`http_server` is the reusable HTTP layer (a thread on 127.0.0.1, a request log), `faults` the
seeded fault plans, `limits` a provider's rate limits, `responders` what a scripted server
answers, `scripted_server` the Chat Completions server (`python -m mapgpt_cli.testing.scripted_server`),
`server_profiles` what real servers (OpenAI's reasoning models, llama.cpp) refuse and how they say it.
"""

from mapgpt_cli.agent.action_options import parse_action_options
from mapgpt_cli.testing.faults import FAULT_KINDS, TRANSIENT_FAULTS, FaultPlan
from mapgpt_cli.testing.http_server import LOOPBACK, Exchange, LoopbackServer, RecordedRequest
from mapgpt_cli.testing.limits import ProviderLimits, request_cost
from mapgpt_cli.testing.responders import Responder, ScriptedHTTPError, estimate_usage, first_move_responder
from mapgpt_cli.testing.scripted_server import CHAT_PATH, MODELS_PATH, PROFILES, ScriptedChatServer
from mapgpt_cli.testing.server_profiles import ServerProfile
from mapgpt_cli.testing.usage import TokenUsage

__all__ = [
    "CHAT_PATH",
    "FAULT_KINDS",
    "LOOPBACK",
    "MODELS_PATH",
    "PROFILES",
    "TRANSIENT_FAULTS",
    "Exchange",
    "FaultPlan",
    "LoopbackServer",
    "ProviderLimits",
    "RecordedRequest",
    "Responder",
    "ScriptedChatServer",
    "ScriptedHTTPError",
    "ServerProfile",
    "TokenUsage",
    "estimate_usage",
    "first_move_responder",
    "parse_action_options",
    "request_cost",
]
