"""mapgpt: evaluate zero-shot LLM agents for vision-and-language navigation."""

# SemVer; the public surface is the CLI, the run records (mapgpt_cli.records) and the agent API
# (mapgpt_cli.agent.api). CHANGELOG.md has a section for each release.
__version__ = "0.2.0"
