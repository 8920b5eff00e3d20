"""The Dockerfile's build arguments and stages, checked without docker, and docker/requirements.py (what an image's
pip installs) run as the build runs it."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib

from tests.conftest import REPO

LINES = [ln.strip() for ln in re.sub(r"\\\n", " ", (REPO / "Dockerfile").read_text()).splitlines()
         if ln.strip() and not ln.strip().startswith("#")]
FROMS = [ln for ln in LINES if ln.startswith("FROM ")]
IGNORED = [ln.strip() for ln in (REPO / ".dockerignore").read_text().splitlines() if ln.strip() and ln[0] != "#"]
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]


FINAL = LINES[LINES.index(FROMS[-1]):]


def args(lines: list[str]) -> dict[str, str]:
    """ARG name -> default, in ``lines`` up to the next FROM."""
    out = {}
    for ln in lines:
        if ln.startswith("FROM "):
            break
        if ln.startswith("ARG "):
            name, _, default = ln[4:].partition("=")
            out[name] = default.strip('"')
    return out


def index(lines: list[str], predicate) -> int:
    return next(i for i, ln in enumerate(lines) if predicate(ln))


def test_the_base_image_is_a_build_argument_defaulting_to_python_slim():
    assert args(LINES) == {"BASE_IMAGE": "python:3.11-slim"}
    assert FROMS == ["FROM ${BASE_IMAGE} AS code", "FROM ${BASE_IMAGE}"]


def test_the_build_arguments_exist_and_the_system_layer_is_the_same_for_every_extra():
    assert args(FINAL[1:]) == {"EXTRA_CA_CERT": "", "EXTRAS": "", "PIP_EXTRA_INDEX_URL": ""}
    apt = index(FINAL, lambda ln: ln.startswith("RUN ") and "apt-get install" in ln)
    assert index(FINAL, lambda ln: ln.startswith("ARG EXTRAS")) > apt  # EXTRAS changes nothing up to there
    assert index(FINAL, lambda ln: ln.startswith("ARG EXTRA_CA_CERT")) < apt


def test_the_extra_ca_sets_pip_cert_and_requests_ca_bundle_only_when_given():
    env = next(ln for ln in FINAL if ln.startswith("ENV "))
    for var in ("PIP_CERT", "REQUESTS_CA_BUNDLE"):
        assert f"{var}=${{EXTRA_CA_CERT:+/etc/ew2d/ca-bundle.pem}}" in env, var
    run = next(ln for ln in FINAL if ln.startswith("RUN ") and "EXTRA_CA_CERT" in ln)
    assert 'if [ -n "$EXTRA_CA_CERT" ]' in run and "/etc/ew2d/ca-bundle.pem" in run


def test_local_wheels_are_offered_to_pip_and_removed_and_the_code_comes_after_pip():
    copy = index(FINAL, lambda ln: ln.startswith("COPY") and "docker/wheels" in ln)
    pip = FINAL[copy + 1]
    assert pip.startswith("RUN ") and "--find-links /tmp/ew2d/wheels" in pip and pip.endswith("rm -rf /tmp/ew2d")
    assert FINAL[-1] == "COPY --from=code /app /app"  # a code change re-runs no pip
    assert not any(ln.startswith("COPY . ") for ln in FINAL)


def test_the_build_context_folders_exist_and_are_not_ignored():
    for folder in ("docker/certs", "docker/wheels"):
        assert (REPO / folder / "README.md").is_file() and (REPO / folder / ".gitignore").is_file()
        assert not any(folder.startswith(p.rstrip("/")) for p in IGNORED), folder
    for heavy in (".venv", ".git", "runs", "data"):
        assert heavy in IGNORED, heavy


def requirements(extras: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "docker/requirements.py"), str(REPO / "pyproject.toml"),
                           extras], capture_output=True, text=True)


def test_an_image_installs_the_shared_dependencies_plus_its_extra():
    core = requirements("").stdout.split()
    assert core == PROJECT["dependencies"]
    for extra in ("robot_sim", "inference", "alignment", "teleop"):
        got = requirements(extra).stdout.split()
        assert got == core + [r for r in PROJECT["optional-dependencies"][extra] if r not in core], extra
    assert not any(r.startswith("torch") for r in requirements("robot_sim").stdout.split())


def test_an_extra_naming_the_project_is_expanded_and_an_unknown_one_is_named():
    everything = set(requirements("all").stdout.split())
    assert "rerun-sdk>=0.46,<0.47" in everything and "mujoco>=3.1" in everything
    assert not any(r.startswith("egowild2dex") for r in everything)
    bad = requirements("robot_sim,nope")
    assert bad.returncode == 2 and "EXTRAS: unknown extra 'nope'" in bad.stderr and "robot_sim" in bad.stderr
