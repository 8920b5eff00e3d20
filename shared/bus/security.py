"""Transport security of the bus: TLS (mutual, with client certificates) and the router's access control list.

Both are off by default and come from ``BusSettings`` (``EW2D_ZENOH_TLS_*``, ``EW2D_ZENOH_ACL_*``):

    EW2D_ZENOH_TLS_ROOT_CA=ca.pem        the CA that signed the router's (and, with mTLS, every client's) certificate
    EW2D_ZENOH_TLS_CERTIFICATE=me.pem    this node's certificate (a router: its server certificate; a client: the
    EW2D_ZENOH_TLS_PRIVATE_KEY=me.key    one it presents with mTLS) and its key (PKCS#8 PEM)
    EW2D_ZENOH_TLS_MTLS=true             mutual TLS: the router refuses a session without a certificate of the CA
    EW2D_ZENOH_ACL_DRIVERS=teleop,inference   router only: the common names that may drive robots
    EW2D_ZENOH_ACL_ROBOTS=robot0              router only: the common names that may publish as robots
    EW2D_ZENOH_ACL_ROUTERS=router-b           router only: other routers of a mesh (relay everything)

The endpoints say ``tls/host:port``. The ACL (zenoh's ``access_control``, default deny) is built from the key
layout in ``shared.keys``, so a new key family is denied until it is named here:

    every authenticated session   subscribe to anything under the prefix, liveliness tokens under alive/**,
                                  liveliness queries, and receive whatever the router forwards
    drivers                       put commands: robot/*/cmd/teleop, robot/*/chunk, robot/*/takeover,
                                  teleop/*/input; query robot/*/episode (reset, score)
    robots                        put robot/*/obs, robot/*/status, robot/*/takeover; serve robot/*/episode
    routers                       all of the above (a relay carries its clients' messages)

Subjects are certificate common names, so the ACL needs mutual TLS (``BusSettings`` refuses it otherwise).
Transport-free: ``shared.bus.settings`` inserts these into the zenoh config.
"""

from __future__ import annotations

from typing import Iterable

from shared.keys import Keys

ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                "liveliness_query", "declare_liveliness_subscriber"]


def tls_entries(root_ca: str | None, certificate: str | None, private_key: str | None, mtls: bool) -> dict:
    """zenoh's ``transport/link/tls`` entries (empty when TLS is not configured)."""
    out: dict = {}
    if root_ca is not None:
        out["root_ca_certificate"] = str(root_ca)
    if certificate is not None:
        for side in ("listen", "connect"):  # one certificate serves both: it carries serverAuth and clientAuth
            out[f"{side}_certificate"] = str(certificate)
            out[f"{side}_private_key"] = str(private_key)
    if mtls:
        out["enable_mtls"] = True
    return out


def _rule(rid: str, messages: list[str], keys: Iterable[str], flows=("ingress",)) -> dict:
    return {"id": rid, "permission": "allow", "flows": list(flows), "messages": messages, "key_exprs": list(keys)}


def robot_acl(keys: Keys, *, drivers: list[str], robots: list[str], routers: list[str] = ()) -> dict:
    """zenoh's ``access_control`` block for a router: default deny, the roles of the module docstring."""
    p = keys.prefix
    drive_puts = [keys.robot_teleop_cmd("*"), keys.robot_chunk("*"), keys.robot_takeover("*"),
                  keys.teleop_input("*")]
    robot_puts = [keys.robot_obs("*"), keys.robot_status("*"), keys.robot_takeover("*")]
    rules = [
        _rule("forward", ALL_MESSAGES, [f"{p}/**"], flows=("egress",)),
        _rule("observe", ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"], [f"{p}/**"]),
        _rule("alive", ["liveliness_token"], [keys.all_alive()]),
        _rule("drive", ["put", "delete"], drive_puts),
        _rule("episode-query", ["query"], [keys.robot_episode("*")]),
        _rule("report", ["put", "delete"], robot_puts),
        _rule("episode-serve", ["declare_queryable", "reply"], [keys.robot_episode("*")]),
    ]
    subjects = [{"id": "authenticated"}]
    policies = [{"id": "everyone", "rules": ["forward", "observe", "alive"], "subjects": ["authenticated"]}]
    for role, names, granted in (("drivers", drivers, ["drive", "episode-query"]),
                                 ("robots", robots, ["report", "episode-serve"]),
                                 ("routers", routers, ["drive", "episode-query", "report", "episode-serve"])):
        if names:
            subjects.append({"id": role, "cert_common_names": list(names)})
            policies.append({"id": role, "rules": granted, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
