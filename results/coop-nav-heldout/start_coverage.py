#!/usr/bin/env python3
"""What GENE's generated starts look like in Cooperative Navigation, per refit.

For each GENE run directory given (its refits.json holds a sample of each refit's starts,
positions [x0, y0, x1, y1, ...]), prints per refit: the share of starts with 0, 1, ..., N
landmarks occupied (an agent within 0.1 of a landmark, the task's success test), and the mean
optimal-assignment distance (the least sum, over one-to-one assignments of agents to
landmarks, of agent-landmark distances; 0 at a solved state). Beside them, the same figures
for N agents placed uniformly in the square (Monte Carlo, 20,000 draws, seed 1) and for the
initial state (agents at the centre).

    python3 results/coop-nav-heldout/start_coverage.py results/coop-nav-heldout/coop-nav-4__gene__*
"""
import itertools
import json
import math
import os
import random
import sys

CORNERS = [(0, 0), (1, 0), (1, 1), (0, 1)]  # the landmarks, first N (env::coop_nav)
RADIUS = 0.1


def agents(s, n):
    return [(s[2 * i], s[2 * i + 1]) for i in range(n)]


def occupied(ag, n):
    return sum(1 for l in CORNERS[:n] if any(math.dist(a, l) < RADIUS for a in ag))


def assignment(ag, n):
    lm = CORNERS[:n]
    return min(sum(math.dist(ag[p[i]], lm[i]) for i in range(n))
               for p in itertools.permutations(range(n)))


def summary(states, n):
    hist = [0] * (n + 1)
    dist = 0.0
    for ag in states:
        hist[occupied(ag, n)] += 1
        dist += assignment(ag, n)
    k = len(states)
    return "/".join(f"{100 * h / k:.0f}" for h in hist) + f" a={dist / k:.2f}"


def main(dirs):
    ns = set()
    for d in dirs:
        rec = json.load(open(os.path.join(d, "refits.json")))
        n = rec["env"]["agents"]
        ns.add(n)
        cells = [f"r{r['refit']}: " + summary([agents(s, n) for s in r["starts"]], n)
                 for r in rec["refits"] if r["starts"]]
        print(os.path.basename(d.rstrip("/")), " | ".join(cells))
    rng = random.Random(1)
    for n in sorted(ns):
        uniform = [[(rng.random(), rng.random()) for _ in range(n)] for _ in range(20000)]
        print(f"N = {n}: uniform positions {summary(uniform, n)}; "
              f"initial state a={n * math.dist((0.5, 0.5), (0, 0)):.2f} "
              "(shares: % of starts with 0/1/.../N landmarks occupied)")


if __name__ == "__main__":
    main(sys.argv[1:])
