"""A recorder process for the crash test: commits small episodes forever (until killed).

    python -m tests.shared.episode_writer_proc ROOT

Episode k has 20 steps with q[:, 0] = k, action[:, 1] = step, a 16x16 top frame filled with k % 250.
Prints "COMMITTED k" after each commit.
"""

import sys

import numpy as np

from shared.episodes import EpisodeStore

store = EpisodeStore(sys.argv[1])
k = 0
while True:
    with store.begin_episode(source="R", instruction=f"ep {k}", task="crash", seed=k) as w:
        for t in range(20):
            q = np.zeros(24)
            q[0] = k
            a = np.zeros(24)
            a[1] = t
            w.add_step(q=q, action=a, images={"top": np.full((16, 16, 3), k % 250, np.uint8)}, intervention=t % 2 == 0)
    print("COMMITTED", k, flush=True)
    k += 1
