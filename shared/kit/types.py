"""Field types every service and message shares: identifiers and comma-separated lists, defined once."""

from __future__ import annotations

import json
import os
import re
import socket
from typing import Annotated, Any

from pydantic import BeforeValidator, Field
from pydantic_settings import NoDecode

ID_PATTERN = r"^[A-Za-z0-9_.\-]{1,64}$"  # robot, operator, instance and camera names
ID_RE = re.compile(ID_PATTERN)

Identifier = Annotated[str, Field(pattern=ID_PATTERN)]


def split_list(v: Any) -> Any:
    """``"a, b,c"`` or a JSON list ``'["a", "b"]'`` -> ``["a", "b", "c"]``; lists pass through; None -> []."""
    if v is None:
        return []
    if isinstance(v, str):
        v = v.strip()
        if v.startswith("["):
            return json.loads(v)
        return [s.strip() for s in v.split(",") if s.strip()]
    if isinstance(v, tuple):
        return list(v)
    return v


# a list setting given as "a,b,c" in an env var or a flag (NoDecode: pydantic-settings must not JSON-parse it)
CommaList = Annotated[list[str], NoDecode, BeforeValidator(split_list)]


def default_instance() -> str:
    """``<hostname>-<pid>``, reduced to the identifier alphabet and 64 characters."""
    host = "".join(ch if ch.isalnum() or ch in "_.-" else "-" for ch in socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"
