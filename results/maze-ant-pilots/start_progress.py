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
import csv, json, sys, os
ROUTE=[(0.125,0.875),(0.125,0.125),(0.875,0.125),(0.875,0.875)]
def prog(x,y):
    best=(1e9,0);w=0
    for a,b in zip(ROUTE,ROUTE[1:]):
        dx,dy=b[0]-a[0],b[1]-a[1];l2=dx*dx+dy*dy
        t=max(0,min(1,((x-a[0])*dx+(y-a[1])*dy)/l2));px,py=a[0]+t*dx,a[1]+t*dy
        d2=(x-px)**2+(y-py)**2
        if d2<best[0]: best=(d2,w+t*l2**0.5)
        w+=l2**0.5
    return best[1]
d=sys.argv[1]; blk=int(sys.argv[2]) if len(sys.argv)>2 else 1000
rows=list(csv.DictReader(open(os.path.join(d,'curve.csv'))))
print("episodes", len(rows))
for i in range(0,len(rows),blk):
    b=rows[i:i+blk]
    s=sum(int(r['success']) for r in b); g=sum(int(r['generated_start']) for r in b)
    sg=sum(int(r['success']) for r in b if r['generated_start']=='1')
    ev=[r['eval_success'] for r in b if r['eval_success']!='']
    print(f"{i+1}-{i+len(b)}: train succ {s} (from generated {sg} of {g}), evals {sum(int(e) for e in ev)}/{len(ev)}")
try:
    R=json.load(open(os.path.join(d,'refits.json')))['refits']
    for r in R[::max(1,len(R)//12)]:
        p=sorted(prog(*s[:2]) for s in r['starts'])
        n=len(p)
        print(f"refit {r['refit']} ep {r['episode']}: start progress quartiles {p[n//4]:.2f} {p[n//2]:.2f} {p[3*n//4]:.2f}")
except Exception as e: print(e)
# success rate of generated starts by route progress (the k-th generated start after a refit is starts[k])
import collections
bins=collections.defaultdict(lambda:[0,0])
R={r['episode']:r for r in json.load(open(os.path.join(d,'refits.json')))['refits']}
cur=None;k=0
lastblk=int(sys.argv[3]) if len(sys.argv)>3 else 0
for r in rows:
    e=int(r['episode'])
    if e-1 in R: cur=R[e-1];k=0
    if r['generated_start']=='1' and cur is not None and e>lastblk:
        if k<len(cur['starts']):
            p=prog(*cur['starts'][k][:2]); b=min(int(p/0.25),8)
            bins[b][0]+=1; bins[b][1]+=int(r['success'])
        k+=1
print("by start route progress (units; goal disc from ~2.125):")
for b in sorted(bins): print(f"  {b*0.25:.2f}-{b*0.25+0.25:.2f}: {bins[b][1]}/{bins[b][0]} = {bins[b][1]/max(1,bins[b][0]):.2f}")
