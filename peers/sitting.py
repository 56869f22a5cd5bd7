#!/usr/bin/env python3
"""Our benches and the Python peers in one sitting, and the speedups between them.

Absolute times on shared machines move by several times from day to day, so a ratio counts
only when both sides ran in the same sitting. This driver builds gene-host's refit, rl, maddpg
and envs benches once (release), then for each of R rounds runs every selected bench binary
and its peer one after the other (ours first in rounds 1, 3, ..., the peer first in rounds 2,
4, ..., so a slow drift of the machine's load favours neither side), and prints, per
comparable case, our best and median figure, the peer's, and the speedup of each round (how
many times faster ours is: peer ms / our ms, or our steps/s / peer steps/s) as min / median /
max over the rounds.

The driver needs only Python 3's standard library; the peers run under --python (default
peers/.venv/bin/python, made as peers/README.md says).

    python3 peers/sitting.py                       # 3 rounds of everything (40 min to 1.5 h)
    python3 peers/sitting.py --quick --only maddpg,rl --python /path/to/venv/bin/python
    python3 peers/sitting.py --out sitting.json    # also write every figure as JSON
"""
import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PEERS = REPO / "peers"

# group -> (bench target, peer script, Python modules the peer imports)
GROUPS = {
    "refit": ("refit", "peer_generator.py", ("torch", "numpy", "scipy", "sklearn")),
    "rl": ("rl", "peer_ppo.py", ("torch", "numpy")),
    "maddpg": ("maddpg", "peer_ppo.py", ("torch", "numpy")),
    "envs": ("envs", "peer_envs.py", ("numpy", "mpe2", "gymnasium", "mujoco")),
}

# Seconds a process may take before it is killed (scaled by --timeout-scale).
TIMEOUTS = {
    "build": 3600,
    "refit": 1200, "rl": 600, "maddpg": 600, "envs": 600,
    "peer_generator.py": 3600, "peer_ppo.py": 1200, "peer_envs.py": 900,
}

# The rl bench's TRPO case has no peer: leave it out.
BENCH_ENV = {"rl": {"GENE_BENCH_CASE": "ppo_update"}}


class SittingError(Exception):
    """A build, bench or peer that failed, timed out or printed no usable result."""


# ---------------------------------------------------------------- parsing


def json_lines(text):
    """Every line of `text` that is a JSON object, in order (other lines are ignored)."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{"):
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                out.append(obj)
    return out


def find(records, **want):
    """The first record whose fields equal `want`, or None."""
    for r in records:
        if all(r.get(k) == v for k, v in want.items()):
            return r
    return None


def field(record, *path):
    """`record[path[0]][path[1]]...` as a float, or None when any step is missing."""
    for key in path:
        if not isinstance(record, dict) or key not in record:
            return None
        record = record[key]
    return float(record) if isinstance(record, (int, float)) else None


def one_thread(entries, what):
    """The peer entry that ran PyTorch on one thread; a SittingError if there is none."""
    for e in entries or []:
        if e.get("torch_threads") == 1:
            return e
    raise SittingError(f"{what}: no entry with torch_threads == 1 (the peers must run "
                       "PyTorch on one thread)")


def peer_refit(peer, dim):
    """The PyTorch + SciPy cycle's median total in ms for `dim`-D states, one torch thread."""
    cases = [c for c in peer.get("cases", []) if c.get("state_dim") == dim]
    return field(one_thread(cases, f"peer_generator {dim}-D"), "median_ms", "total_scipy")


def peer_ppo(peer, key):
    return field(one_thread(peer.get("results"), "peer_ppo"), key, "ms_per_update")


def peer_ant_sim(peer):
    """Simulated seconds per wall second of Gymnasium's Ant (env steps/s x frame_skip x dt)."""
    sps, skip, dt = (field(peer, k) for k in
                     ("ant_env_steps_per_s", "ant_frame_skip", "ant_timestep"))
    return None if None in (sps, skip, dt) else sps * skip * dt


def bench_field(key, **want):
    """Reads `key` of the first bench line whose fields equal `want`."""
    return lambda recs: field(find(recs, **want) or {}, key)


# A comparable case: name, group, "ms" (lower is better) or "steps/s" (higher is better),
# how to read ours from the bench's JSON lines, how to read the peer's from its JSON line,
# and what each side's figure is.
CASES = [
    ("refit 2-D k=1, reference settings", "refit", "ms",
     bench_field("total_ms", case="refit_2d_k1_reference"), lambda p: peer_refit(p, 2),
     "ours: best of the bench's 3 refits; peer: median of 5 PyTorch+SciPy cycles (1 thread)"),
    ("refit 2-D k=1, our defaults", "refit", "ms",
     bench_field("total_ms", case="refit_2d_k1_default"), lambda p: peer_refit(p, 2),
     "peer at the reference settings (3 epochs, batch 256, lr 1e-4, beta 1)"),
    ("refit 37-D k=5, reference settings", "refit", "ms",
     bench_field("total_ms", case="refit_37d_k5_reference"), lambda p: peer_refit(p, 37),
     "as the 2-D case"),
    ("refit 37-D k=5, our defaults", "refit", "ms",
     bench_field("total_ms", case="refit_37d_k5_default"), lambda p: peer_refit(p, 37),
     "peer at the reference settings"),
    ("PPO update, 2 threads", "rl", "ms",
     bench_field("median_ms", case="ppo_update"), lambda p: peer_ppo(p, "ppo_mb64"),
     "ours: median of 11 updates; peer: median of 5 blocks of 10, CleanRL-style, 1 thread"),
    ("PPO update, 1 thread", "rl", "ms",
     bench_field("median_ms", case="ppo_update_one_thread"),
     lambda p: peer_ppo(p, "ppo_mb64"), "as above"),
    ("MADDPG update, 1 thread", "maddpg", "ms",
     bench_field("median_ms", case="maddpg_update", threads=1),
     lambda p: peer_ppo(p, "maddpg_3ag_b1024"),
     "3 agents, batch 1024, 64-64; each side: median of its blocks of 20 updates (ours over 3 s,"
     " the peer's 5 blocks), 1 thread"),
    ("MADDPG update, 2 threads", "maddpg", "ms",
     bench_field("median_ms", case="maddpg_update", threads=2),
     lambda p: peer_ppo(p, "maddpg_3ag_b1024"), "peer still on 1 thread"),
    ("MADDPG update, 1 thread, our mean", "maddpg", "ms",
     bench_field("ms", case="maddpg_update", threads=1),
     lambda p: peer_ppo(p, "maddpg_3ag_b1024"),
     "ours: the mean over 3 s, the figure of the sittings before 2026-12-25 14:30 UTC"),
    ("Maze vs numpy point maze", "envs", "steps/s",
     bench_field("steps_per_s", env="maze"), lambda p: field(p, "point_maze_steps_per_s"),
     "ours: one 2 s run; peer: median of 3 runs of 5 s"),
    ("Coop Nav N=3 vs PettingZoo MPE", "envs", "steps/s",
     bench_field("steps_per_s", env="coop_nav_n3"),
     lambda p: field(p, "simple_spread_N3_steps_per_s"), "mpe2 simple_spread, discrete actions"),
    ("Coop Nav N=4 vs PettingZoo MPE", "envs", "steps/s",
     bench_field("steps_per_s", env="coop_nav_n4"),
     lambda p: field(p, "simple_spread_N4_steps_per_s"), "as N=3"),
    ("Maze Ant vs MuJoCo Ant, env steps", "envs", "steps/s",
     bench_field("steps_per_s", env="maze_ant", threads=1),
     lambda p: field(p, "ant_env_steps_per_s"),
     "1 thread each; an env step is a different span of simulated time on each side"),
    ("Maze Ant vs MuJoCo Ant, simulated s", "envs", "sim s/s",
     bench_field("sim_s_per_s", env="maze_ant", threads=1), peer_ant_sim,
     "simulated seconds per wall second (steps/s x control period)"),
]

# Cases the peer may lack (Gymnasium's Ant needs MuJoCo): a dash in the table, not an error.
OPTIONAL_PEER = {"Maze Ant vs MuJoCo Ant, env steps", "Maze Ant vs MuJoCo Ant, simulated s"}


def higher_is_better(unit):
    return unit != "ms"


def speedup(unit, ours, peer):
    """How many times faster ours is than the peer in one round."""
    return ours / peer if higher_is_better(unit) else peer / ours


def summarize(unit, rounds):
    """Summary of one case over rounds of `(ours, peer)` (either may be None)."""
    ours = [o for o, _ in rounds if o is not None]
    peer = [p for _, p in rounds if p is not None]
    ratios = [speedup(unit, o, p) for o, p in rounds if o is not None and p is not None and
              o > 0 and p > 0]
    best = max if higher_is_better(unit) else min
    stat = lambda xs, f: f(xs) if xs else None
    return {
        "rounds": len(rounds),
        "ours_best": stat(ours, best), "ours_median": stat(ours, statistics.median),
        "peer_best": stat(peer, best), "peer_median": stat(peer, statistics.median),
        "speedup_per_round": ratios,
        "speedup_min": stat(ratios, min), "speedup_median": stat(ratios, statistics.median),
        "speedup_max": stat(ratios, max),
    }


def round_values(bench_records, peer_records, selected):
    """`({case name: (ours, peer)}, [errors])` for one round, from each group's bench JSON
    lines and each peer script's JSON object (a group or script that failed is absent; a
    figure that is absent or unusable is None)."""
    out, errors = {}, []
    for name, group, _unit, ours_of, peer_of, _note in CASES:
        if group not in selected:
            continue
        recs = bench_records.get(group)
        peer = peer_records.get(GROUPS[group][1])
        mine = ours_of(recs) if recs is not None else None
        if recs is not None and mine is None:
            errors.append(f"{name}: the {group} bench printed no such figure (format changed?)")
        try:
            theirs = peer_of(peer) if peer is not None else None
            if peer is not None and theirs is None and name not in OPTIONAL_PEER:
                errors.append(f"{name}: {GROUPS[group][1]} printed no such figure")
        except SittingError as e:
            errors.append(f"{name}: {e}")
            theirs = None
        out[name] = (mine, theirs)
    return out, errors


# ---------------------------------------------------------------- printing


def fmt(v):
    if v is None:
        return "-"
    if abs(v) >= 1000:
        return f"{v:,.0f}"
    if abs(v) >= 100:
        return f"{v:.0f}"
    if abs(v) >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def table(summaries):
    """A plain-text table of `[(name, unit, summary)]`."""
    head = ("case", "unit", "ours best", "ours med", "peer best", "peer med",
            "x min", "x med", "x max")
    rows = [head]
    for name, unit, s in summaries:
        rows.append((name, unit, fmt(s["ours_best"]), fmt(s["ours_median"]),
                     fmt(s["peer_best"]), fmt(s["peer_median"]),
                     fmt(s["speedup_min"]), fmt(s["speedup_median"]), fmt(s["speedup_max"])))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = []
    for j, r in enumerate(rows):
        cells = [r[0].ljust(widths[0]), r[1].ljust(widths[1])]
        cells += [c.rjust(w) for c, w in zip(r[2:], widths[2:])]
        lines.append("  ".join(cells))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def rounded(loadavg):
    return tuple(round(x, 2) for x in loadavg)


def log(msg):
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- running


def run(cmd, cwd, timeout, what, env=None):
    """Runs `cmd` in its own process group; its stdout, or a SittingError naming `what`."""
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise SittingError(f"{what}: no result after {timeout:.0f} s, killed "
                           "(raise --timeout-scale if the machine is slow)")
    except BaseException:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    if p.returncode != 0:
        tail = "\n    ".join(err.strip().splitlines()[-15:])
        raise SittingError(f"{what}: exit status {p.returncode}; stderr ends:\n    {tail}")
    return out, time.monotonic() - t0


def check_python(python, groups, timeout):
    """Fails early, with what to do, when the peers' interpreter or its packages are missing."""
    hint = (f"create it with: python3 -m venv {PEERS / '.venv'} && "
            f"{PEERS / '.venv/bin/pip'} install -r {PEERS / 'requirements.txt'}, "
            "or pass --python PATH")
    if not (Path(python).is_file() and os.access(python, os.X_OK)):
        raise SittingError(f"no Python interpreter at {python}; {hint}")
    mods = sorted({m for g in groups for m in GROUPS[g][2]})
    probe = ("import importlib, sys\nmissing = []\n"
             f"for m in {mods!r}:\n"
             "    try: importlib.import_module(m)\n"
             "    except Exception as e: missing.append(f'{m} ({type(e).__name__}: {e})')\n"
             "print(', '.join(missing)); sys.exit(1 if missing else 0)")
    p = subprocess.run([python, "-c", probe], capture_output=True, text=True, timeout=timeout,
                       stdin=subprocess.DEVNULL)
    if p.returncode != 0:
        missing = p.stdout.strip() or p.stderr.strip()
        raise SittingError(f"{python} lacks {missing}; {hint}")


def build(groups, timeout):
    """Builds the selected benches in release once; `{bench target: executable path}`."""
    targets = sorted({GROUPS[g][0] for g in groups})
    cmd = ["cargo", "bench", "--no-run", "-p", "gene-host", "--features", "lab",
           "--message-format=json-render-diagnostics"]
    for t in targets:
        cmd += ["--bench", t]
    log("$ " + " ".join(cmd))
    p = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         text=True, start_new_session=True)  # cargo's progress goes to stderr
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise SittingError(f"cargo bench --no-run: not done after {timeout:.0f} s, killed")
    except BaseException:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    if p.returncode != 0:
        raise SittingError(f"cargo bench --no-run failed (exit status {p.returncode})")
    exes = {}
    for m in json_lines(out):
        t = m.get("target", {})
        if (m.get("reason") == "compiler-artifact" and "bench" in t.get("kind", [])
                and t.get("name") in targets and m.get("executable")):
            exes[t["name"]] = m["executable"]
    missing = [t for t in targets if t not in exes]
    if missing:
        raise SittingError(f"cargo reported no executable for bench(es) {missing}")
    return exes


def git_describe():
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                              capture_output=True, timeout=30).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO, text=True, capture_output=True,
                               timeout=30).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def nproc():
    try:
        return len(os.sched_getaffinity(0))  # what `nproc` prints
    except AttributeError:
        return os.cpu_count()


def sitting(args, groups):
    scale = args.timeout_scale
    check_python(args.python, groups, 300 * scale)
    exes = build(groups, TIMEOUTS["build"] * scale)
    meta = {"commit": git_describe(), "nproc": nproc(), "rounds": args.rounds,
            "groups": groups, "python": args.python, "loadavg_start": os.getloadavg()}
    log(f"nproc {meta['nproc']}, load average {rounded(meta['loadavg_start'])}")
    rounds, raw, errors = [], [], []
    for r in range(args.rounds):
        bench_records, peer_records = {}, {}
        for g in groups:
            bench, script, _ = GROUPS[g]
            steps = [("bench", g), ("peer", script)]
            if r % 2 == 1:
                steps.reverse()
            for kind, name in steps:
                if kind == "peer" and name in peer_records:
                    continue  # peer_ppo serves both rl and maddpg
                what = f"round {r + 1}/{args.rounds}: " + (
                    f"bench {bench}" if kind == "bench" else f"peer {name}")
                log(f"[{time.strftime('%H:%M:%S')}] {what} ...")
                try:
                    if kind == "bench":
                        env = dict(os.environ, **BENCH_ENV.get(g, {}))
                        out, dt = run([exes[bench], "--bench"], REPO / "gene-host",
                                      TIMEOUTS[bench] * scale, what, env)
                        recs = json_lines(out)
                        if not recs:
                            raise SittingError(f"{what}: printed no JSON line")
                        bench_records[g] = recs
                    else:
                        out, dt = run([args.python, str(PEERS / name)], PEERS,
                                      TIMEOUTS[name] * scale, what)
                        recs = [x for x in json_lines(out) if "script" in x]
                        if not recs:
                            raise SittingError(f"{what}: printed no JSON line")
                        peer_records[name] = recs[-1]
                    log(f"    {dt:.1f} s")
                except SittingError as e:
                    log(f"    FAILED: {e}")
                    errors.append(str(e))
                    if kind == "peer":
                        peer_records[name] = None  # not retried for the other group
        peer_records = {k: v for k, v in peer_records.items() if v is not None}
        values, bad = round_values(bench_records, peer_records, groups)
        errors += [f"round {r + 1}: {e}" for e in bad]
        rounds.append(values)
        raw.append({"benches": bench_records, "peers": peer_records})
    meta["loadavg_end"] = os.getloadavg()
    summaries = []
    for name, group, unit, _, _, note in CASES:
        if group in groups:
            s = summarize(unit, [rv.get(name, (None, None)) for rv in rounds])
            s.update(group=group, unit=unit, note=note)
            summaries.append((name, unit, s))
    return meta, summaries, raw, errors


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--python", default=str(PEERS / ".venv" / "bin" / "python"),
                    help="the peers' interpreter (default: peers/.venv/bin/python)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of ours + peer (default 3)")
    ap.add_argument("--quick", action="store_true", help="one round (a smoke test)")
    ap.add_argument("--only", default=",".join(GROUPS),
                    help=f"comma-separated groups out of {','.join(GROUPS)} (default: all)")
    ap.add_argument("--out", help="also write every figure and raw JSON line to this file")
    ap.add_argument("--timeout-scale", type=float, default=1.0,
                    help="multiply every per-process timeout by this (default 1)")
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds = 1
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    groups = [g.strip() for g in args.only.split(",") if g.strip()]
    unknown = [g for g in groups if g not in GROUPS]
    if unknown or not groups:
        ap.error(f"unknown group(s) {unknown}; choose from {','.join(GROUPS)}")
    groups = [g for g in GROUPS if g in groups]  # fixed order, no duplicates
    try:
        meta, summaries, raw, errors = sitting(args, groups)
    except SittingError as e:
        log(f"error: {e}")
        return 2
    print(f"gene {meta['commit']} vs Python peers, one sitting: {meta['rounds']} round(s), "
          f"nproc {meta['nproc']}, load average (1, 5, 15 min) "
          f"{rounded(meta['loadavg_start'])} at the start, "
          f"{rounded(meta['loadavg_end'])} at the end")
    print("x = how many times faster ours is, from the same round (peer ms / our ms, or our "
          "rate / peer rate); best = min ms or max rate")
    print(table(summaries))
    for name, _, s in summaries:
        print(f"  {name}: {s['note']}")
    if args.out:
        doc = {"meta": meta, "cases": {name: s for name, _, s in summaries},
               "errors": errors, "raw": raw}
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
        log(f"wrote {args.out}")
    if errors:
        log("errors:\n  " + "\n  ".join(errors))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
