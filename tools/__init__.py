"""Fault-injection tools for the running loop: ``tools.relay`` (a TCP relay adding delay, jitter, stalls and cut
connections between services and the zenoh router) and ``tools.bad_payloads`` (malformed payloads for every topic
the services subscribe to). Used by ``tests/faults`` and ``bench/e2e.py``."""
