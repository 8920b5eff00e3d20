"""A bus client process for the router tests: bus settings from ``EW2D_ZENOH_*`` (as every service reads them),
wait until a subscriber matches ``--key``, put ``--payload`` once, close (flushing) and exit.

    python -m tests.bus.publish_once --key ew2d/robot/r0/cmd/teleop --payload hello

Prints ``PUT <key>`` after the put; exit 2 with ``REFUSED <reason>`` when the session cannot open (no router, or
the router refused it), exit 3 when no subscriber matched within ``--match-timeout`` s.
"""

from __future__ import annotations

import argparse
import sys

from shared.bus import BusSettings, open_session
from tests.conftest import eventually


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--key", required=True)
    ap.add_argument("--payload", required=True)
    ap.add_argument("--match-timeout", type=float, default=20.0)
    args = ap.parse_args(argv)
    try:
        session = open_session(BusSettings())
    except Exception as e:  # zenoh's error: no router answered, or the handshake was refused
        print(f"REFUSED {str(e).splitlines()[0]}", flush=True)
        return 2
    with session:
        pub = session.declare_publisher(args.key)
        try:  # the router has told this client of a subscriber
            eventually(lambda: pub.matching_status.matching, args.match_timeout, f"a subscriber of {args.key}")
        except AssertionError:
            print(f"NO-SUBSCRIBER {args.key}", flush=True)
            return 3
        pub.put(args.payload.encode())
        print(f"PUT {args.key}", flush=True)
        pub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
