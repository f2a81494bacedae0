"""The two closing lines of a model run (and of `mapgpt score RUN`): what it cost and what it took."""

from __future__ import annotations

from mapgpt_cli.runs.run_usage import RunUsage


def duration_text(seconds: float) -> str:
    """`42.0 s`, `3 min 05 s`, `2 h 07 min`."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {secs:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def usage_lines(usage: RunUsage) -> list[str]:
    """`cost $1.23  tokens 1,234 prompt (456 cached) / 789 completion` and `N requests, N cache hits, ...`."""
    cached = usage.cached_prompt_tokens
    share = f", {100.0 * cached / usage.prompt_tokens:.0f}%" if usage.prompt_tokens and cached else ""
    tokens = f"{usage.prompt_tokens:,} prompt ({cached:,} cached{share}) / {usage.completion_tokens:,} completion"
    if usage.reasoning_tokens:  # a reasoning model's; other servers report none (or 0)
        tokens += f" (of which {usage.reasoning_tokens:,} reasoning, billed as output)"
    effort = [
        f"{usage.requests:,} requests",
        f"{usage.cache_hits:,} cache hits",
        f"{usage.retries:,} retries",
        f"{usage.parse_fallbacks:,} parse fallbacks",
    ]
    if usage.wall_time_s is not None:
        effort.append(f"wall time {duration_text(usage.wall_time_s)}")
    return [f"cost ${usage.cost_usd:.2f}  tokens {tokens}", ", ".join(effort)]
