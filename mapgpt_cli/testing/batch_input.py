"""What a Batch API client uploads, as the loopback server reads it: multipart form fields and input lines."""

from __future__ import annotations

import email.parser
import email.policy
from typing import Any

from mapgpt_cli.llm.batch_files import CHAT_ENDPOINT, NOT_JSON, jsonl_items


def multipart_fields(content_type: str, payload: bytes) -> dict[str, tuple[str | None, bytes]]:
    """name -> (filename, bytes) of a multipart/form-data body."""
    head = f"Content-Type: {content_type}\r\nMIME-Version: 1.0\r\n\r\n".encode()
    message = email.parser.BytesParser(policy=email.policy.HTTP).parsebytes(head + payload)
    if not message.is_multipart():
        raise ValueError("file uploads must be multipart/form-data")
    fields: dict[str, tuple[str | None, bytes]] = {}
    for part in message.iter_parts():
        name = part.get_param("name", header="content-disposition")
        if name:
            data = part.get_payload(decode=True)
            fields[str(name)] = (part.get_filename(), data if isinstance(data, bytes) else b"")
    return fields


def validate_input(content: bytes) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(the valid request lines, OpenAI-style errors with line numbers) of a batch input file."""
    lines: list[dict[str, Any]] = []
    errors: list[dict[str, Any]] = []
    seen: set[str] = set()
    for number, line in jsonl_items(content):
        if line is NOT_JSON:
            errors.append({"code": "invalid_json_line", "message": "This line is not valid JSON.", "line": number})
            continue
        problem = None
        if not isinstance(line, dict) or not isinstance(line.get("custom_id"), str):
            problem = "Each line needs a string custom_id."
        elif line["custom_id"] in seen:
            problem = f"The custom_id {line['custom_id']} is used more than once."
        elif line.get("method") != "POST" or line.get("url") != CHAT_ENDPOINT:
            problem = f"Each line must be a POST to {CHAT_ENDPOINT}."
        elif not isinstance(line.get("body"), dict):
            problem = "Each line needs a JSON object body."
        if problem:
            errors.append({"code": "invalid_request", "message": problem, "line": number})
            continue
        seen.add(line["custom_id"])
        lines.append(line)
    if not lines and not errors:
        errors.append({"code": "empty_file", "message": "The input file has no requests.", "line": None})
    return lines, errors
