"""A DAgger recorder process for the crash test: records small takeovers forever (until killed).

    python -m tests.teleop.recorder_proc ROOT

Episode k (k continues from the episodes already in ROOT) has 20 steps: q[:, 0] = k, the command's [1] = step,
packet seq = 1000 k + step, a 16x16 top frame filled with k % 250, interventions on even steps, no packet at
step 7. Prints "BEGIN k", "STEP k t" after each step and "COMMITTED k index" after each commit. The third episode
of a run is never committed: after its last step the process waits to be killed, so a kill that comes any time
after one of its STEP lines lands mid-episode (otherwise the rest of the episode and its commit could finish
before a kill aimed at a random step landed, leaving no partial episode to set aside: CI saw that once).
"""

import sys
import time

import numpy as np

from services.teleop.recorder import DaggerRecorder
from shared.messages import Observation
from tests.teleop.helpers import T0, packet

recorder = DaggerRecorder(sys.argv[1])
k = k0 = len(recorder.store)
while True:
    with recorder.begin("r0", "op1", f"ep {k}", "crash", seed=k):
        print("BEGIN", k, flush=True)
        for t in range(20):
            q = np.zeros(24, np.float32)
            q[0] = k
            command = np.zeros(24, np.float32)
            command[1] = t
            obs = Observation.create(robot_id="r0", step=t, q=q, dq=-q, last_command=command, seq=k * 100 + t,
                                     images={"top": np.full((16, 16, 3), k % 250, np.uint8)})
            pkt = None if t == 7 else packet(1000 * k + t, T0 + t)
            recorder.add(obs, command, pkt, intervention=t % 2 == 0)
            print("STEP", k, t, flush=True)
        while k == k0 + 2:
            time.sleep(1.0)
        index = recorder.end(True, "released")
    print("COMMITTED", k, index, flush=True)
    k += 1
