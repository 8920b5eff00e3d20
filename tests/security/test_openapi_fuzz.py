"""Schemathesis against the OpenAPI schemas of the four HTTP services (in-process ASGI, the API key configured and
sent): every operation, with schema-conforming (positive) and schema-violating (negative) inputs, never answers
5xx or raises, and every 4xx carries a ``detail`` (a "field: problem" text, or FastAPI's validation list naming
each field by its ``loc``). ``/v1/act`` reads its body itself (JSON or msgpack: no schema),
so hypothesis fuzzes it with openpi-shaped dicts of arbitrary values and random bytes.

Regressions: ``POST /v1/checkpoint {"path": "\\u0000"}`` raised ValueError (embedded null byte) in ``Path.resolve``
and answered 500 (found by schemathesis); it is 422 naming ``path`` now. A swap on a host without a checkpoint
loader (a library server over a scripted policy) answered 500 (RuntimeError); it is 409 naming ``path``."""

from __future__ import annotations

import json
from collections import Counter

import msgpack
import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode

from tests.inference.helpers import CAMS
from tests.security.apps import SERVICES, build

KEY = "fuzz-key"
AUTH = {"Authorization": f"Api-Key {KEY}"}
EXAMPLES = 60  # per operation and generation mode
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck))
RUN: Counter = Counter()  # cases sent, per service (printed with -s)


def _has_detail(body) -> bool:
    """A ``detail`` naming the problem: the services' "field: problem" text, or FastAPI's request-validation list
    (each error with its ``loc``, the field, and ``msg``)."""
    detail = body.get("detail") if isinstance(body, dict) else None
    if isinstance(detail, list):
        return bool(detail) and all(isinstance(e, dict) and e.get("loc") and e.get("msg") for e in detail)
    return isinstance(detail, str) and bool(detail)


def _problem(status: int, body) -> str | None:
    """What is wrong with an answer, or None."""
    if status >= 500:
        return f"{status}"
    if 400 <= status < 500 and not _has_detail(body):
        return f"{status} without a detail"
    return None


def _fuzz(op, mode: GenerationMode, failures: list[str], service: str) -> None:
    @FUZZ
    @given(op.as_strategy(generation_mode=mode))
    def run(case) -> None:
        RUN[service] += 1
        try:
            r = case.call(headers=AUTH)
        except Exception as e:  # the app raised: an unhandled error, a 500 for a real client
            failures.append(f"{op.method.upper()} {op.path} ({mode.value}) raised {type(e).__name__}: {e}; "
                            f"{case.as_curl_command()[:300]}")
            return
        try:
            body = r.json()
        except ValueError:
            body = None
        problem = _problem(r.status_code, body)
        if problem:
            failures.append(f"{op.method.upper()} {op.path} ({mode.value}): {problem}: {r.text[:200]}; "
                            f"{case.as_curl_command()[:300]}")

    try:
        run()
    except Unsatisfiable:  # no input to violate (an operation without parameters or body)
        assert mode is GenerationMode.NEGATIVE


@pytest.mark.parametrize("service", SERVICES)
def test_no_operation_answers_5xx_and_every_4xx_has_a_detail(service, tmp_path):
    app = build(service, tmp_path, KEY)
    schema = schemathesis.openapi.from_dict(app.openapi())
    schema.app = app
    failures: list[str] = []
    operations = [result.ok() for result in schema.get_all_operations()]
    assert operations, f"{service}: no operation in the schema"
    for op in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            _fuzz(op, mode, failures, service)
    print(f"{service}: {len(operations)} operations, {RUN[service]} cases")
    assert failures == [], "\n".join(failures[:10])


JSON = st.recursive(st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                                 max_size=4), max_leaves=12)
FIELDS = ("state", "prompt", "robot_id", "step", "dq", "last_command", "seq", "stamp_ns", "header", "mode")
OPENPI = st.fixed_dictionaries({}, optional={
    **{f: JSON for f in FIELDS},
    "state": JSON | st.lists(st.floats(), min_size=24, max_size=24),
    "images": JSON | st.dictionaries(st.sampled_from(CAMS), JSON | st.binary(max_size=64), max_size=3)})


@pytest.fixture(scope="module")
def act_client(tmp_path_factory):
    with TestClient(build("inference", tmp_path_factory.mktemp("act"), KEY), raise_server_exceptions=True) as c:
        yield c


def _assert_clean(r) -> None:
    body = r.json() if r.headers.get("content-type", "").startswith("application/json") else None
    assert _problem(r.status_code, body) is None, f"{r.status_code}: {r.text[:300]}"


@FUZZ
@given(body=OPENPI)
def test_act_json_bodies_never_answer_5xx(act_client, body):
    RUN["inference /v1/act"] += 1
    _assert_clean(act_client.post("/v1/act", content=json.dumps(body, default=repr),
                                  headers={**AUTH, "content-type": "application/json"}))


@FUZZ
@given(body=OPENPI.map(lambda d: msgpack.packb(d, use_bin_type=True)) | st.binary(max_size=256))
def test_act_msgpack_bodies_never_answer_5xx(act_client, body):
    RUN["inference /v1/act"] += 1
    _assert_clean(act_client.post("/v1/act", content=body, headers={**AUTH, "content-type": "application/msgpack"}))


def test_checkpoint_path_with_a_nul_byte_is_422_naming_path(act_client):
    """The 500 schemathesis found: ``Path.resolve`` raises ValueError on an embedded NUL byte."""
    for bad in ("\u0000", "runs/\u0000x.safetensors"):
        r = act_client.post("/v1/checkpoint", json={"path": bad}, headers=AUTH)
        assert r.status_code == 422 and r.json()["detail"].startswith("path:"), r.text


def test_a_swap_on_a_host_without_a_loader_is_409_naming_path(act_client, tmp_path_factory):
    """A library host (a scripted policy, no loader) answered a swap inside the root with 500 (RuntimeError)."""
    root = act_client.app.state.checkpoint_root
    (root / "any.safetensors").write_bytes(b"x")
    r = act_client.post("/v1/checkpoint", json={"path": str(root / "any.safetensors")}, headers=AUTH)
    assert r.status_code == 409 and r.json()["detail"].startswith("path: runtime swaps are off"), r.text
