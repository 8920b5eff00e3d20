"""``python -m shared.bus --listen tcp/127.0.0.1:7447``: run the embedded zenoh router."""

from shared.bus.router import main

main()
