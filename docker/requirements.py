"""The requirements of a service image, read from pyproject.toml alone (Python >= 3.11, no third-party import).

    python3 docker/requirements.py pyproject.toml robot_sim        ->  one requirement a line
    python3 docker/requirements.py pyproject.toml "inference,viz"  ->  several extras
    python3 docker/requirements.py pyproject.toml ""               ->  the shared contract's dependencies only

The Dockerfile installs these before it copies the code, so a code change does not re-run pip. An extra that names
the project itself (``egowild2dex[a,b]``, as ``all`` does) is expanded; an unknown extra is an error naming it and
the valid ones.
"""

from __future__ import annotations

import re
import sys
import tomllib

_SELF = re.compile(r"^\s*([A-Za-z0-9_.-]+)\s*\[([^\]]*)\]\s*$")


def split_extras(text: str) -> list[str]:
    return [e.strip() for e in text.replace(" ", ",").split(",") if e.strip()]


def requirements(project: dict, extras: list[str]) -> list[str]:
    """The project's dependencies plus those of ``extras`` (self-references expanded), in order, once each."""
    name, optional = project["name"].lower(), project.get("optional-dependencies", {})
    out: list[str] = list(project.get("dependencies", []))
    seen: set[str] = set()
    todo = list(extras)
    while todo:
        extra = todo.pop(0)
        if extra in seen:
            continue
        if extra not in optional:
            raise ValueError(f"EXTRAS: unknown extra {extra!r}; valid: {', '.join(sorted(optional))}")
        seen.add(extra)
        for req in optional[extra]:
            m = _SELF.match(req)
            if m and m.group(1).lower().replace("_", "-") == name.replace("_", "-"):
                todo.extend(split_extras(m.group(2)))
            elif req not in out:
                out.append(req)
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    with open(argv[0], "rb") as f:
        project = tomllib.load(f)["project"]
    try:
        reqs = requirements(project, split_extras(argv[1]))
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    print("\n".join(reqs))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
