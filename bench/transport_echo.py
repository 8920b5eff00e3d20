"""Echo peer for bench/transport.py (not a benchmark itself).

    python bench/transport_echo.py MODE CONNECT_ENDPOINT      (MODE: peer | client)

raw:   ew2dbench/raw/ping   -> the same bytes back on ew2dbench/raw/pong
typed: ew2d/robot/bench/obs -> decoded + validated Observation, re-published on ew2dbench/typed/pong
"""

import signal
import sys
import threading

from shared.bus import BusSettings, Publisher, Subscriber, open_session
from shared.keys import Keys
from shared.messages import Observation

stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
settings = BusSettings(mode=sys.argv[1], connect=[sys.argv[2]], listen=[], multicast=False)
with open_session(settings) as s:
    raw_pong = s.declare_publisher("ew2dbench/raw/pong")
    s.declare_subscriber("ew2dbench/raw/ping", lambda sample: raw_pong.put(sample.payload.to_bytes()))
    typed_pong = Publisher(s, "ew2dbench/typed/pong", Observation, drop_when_congested=False)
    sub = Subscriber(s, Keys().robot_obs("bench"), Observation, lambda m, k: typed_pong.put(m))
    print("READY", flush=True)
    stop.wait()
