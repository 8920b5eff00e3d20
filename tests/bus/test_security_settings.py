"""Bus security settings: off by default (the built zenoh config has no TLS entry and no ACL), read from
``EW2D_ZENOH_TLS_*`` / ``EW2D_ZENOH_ACL_*``, the ACL only on a router and on the configured key prefix, and a bad
setting stops the router process with a message naming the field."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from shared.bus import BusSettings, zenoh_config
from shared.bus.security import robot_acl
from shared.keys import Keys
from tests.conftest import REPO
from tests.security.certs import CertificateAuthority


@pytest.fixture(scope="module")
def ca(tmp_path_factory):
    return CertificateAuthority(tmp_path_factory.mktemp("pki"), "settings-ca")


def _get(conf, key: str):
    return json.loads(conf.get_json(key))


def test_defaults_configure_no_tls_and_no_acl(monkeypatch):
    for var in [v for v in os.environ if v.startswith("EW2D_ZENOH_")]:
        monkeypatch.delenv(var)
    s = BusSettings()
    assert (s.tls_root_ca, s.tls_certificate, s.tls_private_key, s.tls_mtls, s.acl) == (None, None, None, False, False)
    conf = zenoh_config(BusSettings(mode="router", listen=["tcp/127.0.0.1:0"]))
    assert _get(conf, "transport/link/tls/root_ca_certificate") is None
    assert _get(conf, "access_control/enabled") is False


def test_env_sets_mutual_tls_and_the_acl_on_a_router_only(ca, monkeypatch):
    for k, v in {**ca.env("router"), "EW2D_ZENOH_ACL_DRIVERS": "teleop, inference", "EW2D_ZENOH_ACL_ROBOTS": "robot0",
                 "EW2D_ZENOH_MODE": "router", "EW2D_ZENOH_LISTEN": "tls/127.0.0.1:0"}.items():
        monkeypatch.setenv(k, v)
    s = BusSettings()
    assert s.acl_drivers == ["teleop", "inference"] and s.tls_mtls is True
    conf = zenoh_config(s, Keys("lab/site1"))
    assert _get(conf, "transport/link/tls/enable_mtls") is True
    assert _get(conf, "transport/link/tls/connect_certificate") == str(s.tls_certificate)
    acl = _get(conf, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    drive = next(r for r in acl["rules"] if r["id"] == "drive")
    assert "lab/site1/robot/*/cmd/teleop" in drive["key_exprs"]
    subjects = {x["id"]: x for x in acl["subjects"]}
    assert subjects["drivers"]["cert_common_names"] == ["teleop", "inference"]
    client = zenoh_config(s.model_copy(update={"mode": "client"}))  # a client never filters by the router's name
    assert _get(client, "access_control/enabled") is False


def test_the_acl_grants_each_role_its_key_families_only():
    acl = robot_acl(Keys(), drivers=["teleop"], robots=["robot0"], routers=["router-b"])
    rules = {r["id"]: r for r in acl["rules"]}
    granted = {p["id"]: set(p["rules"]) for p in acl["policies"]}
    assert granted["everyone"] == {"forward", "observe", "alive"}
    assert granted["drivers"] == {"drive", "episode-query"} and granted["robots"] == {"report", "episode-serve"}
    assert granted["routers"] == granted["drivers"] | granted["robots"]
    assert "ew2d/robot/*/obs" in rules["report"]["key_exprs"] and "ew2d/robot/*/obs" not in rules["drive"]["key_exprs"]
    assert all("put" not in rules[r]["messages"] for r in granted["everyone"] if r != "forward")
    assert rules["forward"]["flows"] == ["egress"]


def test_a_bad_security_setting_stops_the_router_naming_the_field(ca):
    env = {"PATH": "/usr/bin:/bin", "EW2D_ZENOH_ACL_DRIVERS": "teleop"}
    out = subprocess.run([sys.executable, "-m", "shared.bus", "--listen", "tcp/127.0.0.1:0"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "acl_drivers" in out.stderr, out.stderr
    env = {"PATH": "/usr/bin:/bin", "EW2D_ZENOH_TLS_ROOT_CA": str(ca.folder / "missing.pem")}
    out = subprocess.run([sys.executable, "-m", "shared.bus", "--listen", "tcp/127.0.0.1:0"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "tls_root_ca" in out.stderr, out.stderr
