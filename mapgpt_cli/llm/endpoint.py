"""Where the model server is and which key it takes: --base-url / $OPENAI_BASE_URL, $OPENAI_API_KEY."""

from __future__ import annotations

import os
from urllib.parse import urlsplit

from mapgpt_cli.errors import ConfigError

DEFAULT_BASE_URL = "https://api.openai.com/v1"
BASE_URL_ENV = "OPENAI_BASE_URL"
API_KEY_ENV = "OPENAI_API_KEY"
OPENAI_HOST = "api.openai.com"


def resolve_base_url(flag: str | None = None) -> str:
    """The server: the flag, else $OPENAI_BASE_URL, else the OpenAI API; trailing slash removed."""
    if flag:
        url, source = flag, "--base-url"
    elif os.environ.get(BASE_URL_ENV):
        url, source = os.environ[BASE_URL_ENV], f"${BASE_URL_ENV}"
    else:
        url, source = DEFAULT_BASE_URL, "the default"
    url = url.strip().rstrip("/")
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ConfigError(f"base URL {url!r} (from {source}) must look like http://host:port/v1 or https://host/v1")
    return url


def requires_api_key(base_url: str) -> bool:
    """Only the OpenAI API insists on a key; local servers run without one."""
    return (urlsplit(base_url).hostname or "").lower() == OPENAI_HOST


def resolve_api_key(env_name: str | None = None, *, base_url: str = DEFAULT_BASE_URL) -> str | None:
    """The API key from $OPENAI_API_KEY (or the named variable); missing is an error only for api.openai.com."""
    name = env_name or API_KEY_ENV
    key = os.environ.get(name, "").strip() or None
    if key is None and requires_api_key(base_url):
        raise ConfigError(f"no API key: set ${name} (the key is read from the environment, never from a flag)")
    return key


__all__ = ["API_KEY_ENV", "BASE_URL_ENV", "DEFAULT_BASE_URL", "requires_api_key", "resolve_api_key", "resolve_base_url"]
