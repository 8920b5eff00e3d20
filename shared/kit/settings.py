"""Process settings from env vars and command-line flags generated from the settings' fields.

    class MySettings(BaseSettings):
        model_config = SettingsConfigDict(env_prefix="EW2D_MINE_")
        port: int = 8000          # -> --port, env EW2D_MINE_PORT
        zenoh: bool = True        # -> --zenoh / --no-zenoh
    settings = parse_settings(MySettings, argv, prog="python -m services.mine", description="...")

Flags win over env vars, env vars over the defaults. Every field gets a flag ``--name-with-dashes`` (booleans a
``--x/--no-x`` pair); the help text is the field's ``description`` plus its env var and default. A bad value
exits with argparse's usage error naming the flag and pydantic's reason.
"""

from __future__ import annotations

import argparse
from typing import Sequence, TypeVar

from pydantic import ValidationError
from pydantic_settings import BaseSettings

S = TypeVar("S", bound=BaseSettings)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def build_parser(cls: type[BaseSettings], prog: str | None = None,
                 description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser with one flag per settings field."""
    prefix = cls.model_config.get("env_prefix", "")
    ap = argparse.ArgumentParser(prog=prog, description=description)
    for name, f in cls.model_fields.items():
        flags = [_flag(name)]
        default = f.default_factory() if f.default_factory is not None else f.default
        text = f"{f.description + ' ' if f.description else ''}(env {prefix}{name.upper()}; default {default})"
        if f.annotation is bool:
            ap.add_argument(*flags, dest=name, action=argparse.BooleanOptionalAction, default=None, help=text)
        else:
            ap.add_argument(*flags, dest=name, default=None, help=text)
    return ap


def parse_settings(cls: type[S], argv: Sequence[str] | None = None, *, prog: str | None = None,
                   description: str | None = None) -> S:
    """Settings of ``cls`` from env vars, overridden by the flags in ``argv`` (``sys.argv[1:]`` when None)."""
    ap = build_parser(cls, prog, description)
    args = ap.parse_args(argv)
    given = {k: v for k, v in vars(args).items() if v is not None}
    try:
        return cls(**given)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            field = str(err["loc"][0]) if err["loc"] else ""
            where = _flag(field) if field in given else (f"{cls.model_config.get('env_prefix', '')}{field.upper()}"
                                                         if field else "settings")
            lines.append(f"{where}: {err['msg']}")
        ap.error("; ".join(lines))
        raise  # unreachable: ap.error exits
