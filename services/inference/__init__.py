"""services.inference: the policy server.

    python -m services.inference [--host 127.0.0.1] [--port 8000] [--checkpoint PATH] [--api-key KEY] ...

One process serves one Policy (``policy.Policy``: ``infer(Observation) -> ActionChunk``, ``reset()``,
``metadata``) over three transports:

- Zenoh (``zenoh_node``): ``{prefix}/robot/*/obs`` latest-only per robot -> ``{prefix}/robot/{id}/chunk``
  (``obs_seq`` / ``obs_stamp_ns`` = the answered observation's header seq / stamp); cadence ``asap`` or ``every_k``.
- HTTP (``app``): ``POST /v1/act``, ``GET /v1/metadata``, ``POST /v1/checkpoint``, ``POST /v1/reset``,
  ``/healthz``, ``/metrics``.
- websocket at ``/`` and ``/ws`` speaking the openpi-client protocol (``openpi_wire`` documents the keys).

Modules: ``policy`` (Policy protocol, LocalModelPolicy), ``client`` (HttpPolicy, a remote Policy), ``host``
(PolicyHost: current policy, hot swap, metrics), ``settings`` (``EW2D_INFER_*``), ``app`` / ``zenoh_node`` (thin
adapters), ``__main__``. The model lives in ``training.policy``.
"""
