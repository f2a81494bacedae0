"""mapgpt: evaluate zero-shot LLM agents for vision-and-language navigation."""

__version__ = "0.1.0"
