#!/usr/bin/env python3
"""Maze Ant run record -> training successes per block of episodes, and the success rate of
generated starts by how far along the route they lie.

    python3 results/maze-ant-pilots/start_progress.py RUN_DIR [BLOCK [FROM_EPISODE]]

RUN_DIR holds a record's curve.csv and refits.json. BLOCK (default 1000) sizes the per-block
counts; FROM_EPISODE (default 0) keeps only later episodes in the by-progress table. Route
progress is `maze_ant::route_progress` (normalised units along the corridor centres: 0 at the
start, 0.75 the first corner, 1.5 the second, the goal disc from 2.125). Each refit's starts
are handed out in order to the episodes that start from a generated state (`Gene::next_start`
resets its index at every refit), so the k-th such episode after a refit started at starts[k].
Only the standard library is needed.
"""
import collections, csv, json, os, sys

ROUTE = [(0.125, 0.875), (0.125, 0.125), (0.875, 0.125), (0.875, 0.875)]


def prog(x, y):
    """`maze_ant::route_progress`: distance along ROUTE of the nearest point of it."""
    best, walked = (float("inf"), 0.0), 0.0
    for a, b in zip(ROUTE, ROUTE[1:]):
        dx, dy = b[0] - a[0], b[1] - a[1]
        l2 = dx * dx + dy * dy
        t = max(0.0, min(1.0, ((x - a[0]) * dx + (y - a[1]) * dy) / l2))
        d2 = (x - a[0] - t * dx) ** 2 + (y - a[1] - t * dy) ** 2
        if d2 < best[0]:
            best = (d2, walked + t * l2 ** 0.5)
        walked += l2 ** 0.5
    return best[1]


run = sys.argv[1]
block = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
first = int(sys.argv[3]) if len(sys.argv) > 3 else 0
rows = list(csv.DictReader(open(os.path.join(run, "curve.csv"))))
refits = json.load(open(os.path.join(run, "refits.json")))["refits"]

print("episodes", len(rows))
for i in range(0, len(rows), block):
    b = rows[i:i + block]
    s = sum(int(r["success"]) for r in b)
    g = sum(int(r["generated_start"]) for r in b)
    sg = sum(int(r["success"]) for r in b if r["generated_start"] == "1")
    ev = [int(r["eval_success"]) for r in b if r["eval_success"] != ""]
    print(f"{i + 1}-{i + len(b)}: train succ {s} (from generated {sg} of {g}), evals {sum(ev)}/{len(ev)}")

for r in refits[::max(1, len(refits) // 12)]:
    p = sorted(prog(*s[:2]) for s in r["starts"])
    if p:
        n = len(p)
        print(f"refit {r['refit']} ep {r['episode']}: start progress quartiles "
              f"{p[n // 4]:.2f} {p[n // 2]:.2f} {p[3 * n // 4]:.2f}")

# Success rate of generated starts by route progress: the refit after episode E hands its
# starts, in order, to the generated-start episodes from E + 1 on.
by_episode = {r["episode"]: r for r in refits}
bins = collections.defaultdict(lambda: [0, 0])
cur, k = None, 0
for r in rows:
    e = int(r["episode"])
    if e - 1 in by_episode:
        cur, k = by_episode[e - 1], 0
    if r["generated_start"] == "1" and cur is not None:
        if e > first and k < len(cur["starts"]):
            b = min(int(prog(*cur["starts"][k][:2]) / 0.25), 8)
            bins[b][0] += 1
            bins[b][1] += int(r["success"])
        k += 1
print("by start route progress (units; goal disc from ~2.125):")
for b in sorted(bins):
    n, s = bins[b]
    print(f"  {b * 0.25:.2f}-{b * 0.25 + 0.25:.2f}: {s}/{n} = {s / max(1, n):.2f}")
