#!/usr/bin/env python3
"""A refit on a worker thread while the main thread waits in join() or spins in a Python loop:
the refit's wall time (best and median of 5) each way. Run with the gene wheel installed:
    python gene-py/benches/worker_thread_refit.py
"""
import threading
import time

import numpy as np
import gene

def one(busy_main: bool) -> float:
    g = gene.Generator(2, period=10, vae_epochs=30, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(9):
        for s in rng.random((1000, 2), dtype=np.float32):
            g.observe(s)
        g.end_episode(False)
    for s in rng.random((1000, 2), dtype=np.float32):
        g.observe(s)
    out = {}
    def refit():
        t0 = time.perf_counter()
        g.end_episode(False)
        out["t"] = time.perf_counter() - t0
    t = threading.Thread(target=refit)
    t.start()
    spins = 0
    if busy_main:
        while t.is_alive():
            spins += 1
    t.join()
    assert g.stats.refits == 1
    return out["t"] * 1e3

for busy in (False, True):
    times = sorted(one(busy) for _ in range(5))
    print(f"main thread {'busy' if busy else 'idle'}: refit on a worker thread "
          f"best {times[0]:.1f} ms, median {times[2]:.1f} ms")
