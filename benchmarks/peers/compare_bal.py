#!/usr/bin/env python3
"""Benchmark (not a CI test): our `bal` runner against Ceres' `bal_ceres`, alternating in one loop.

For every BAL file and thread count, the contestants run in turn REPEATS times (ours, Ceres,
[baseline], ours, Ceres, …); the table reports the median solve time of each (file reading
excluded: ours `solve_time_s`, Ceres `total_time_s`), the median of the per-round ratios
ours/Ceres, final costs, iterations and peak memory.

    benchmarks/peers/compare_bal.py [--repeats 5] [--threads 1 2] [--solver sparse-schur]
        [--baseline PATH_TO_OTHER_bal_BINARY] [FILE_OR_DIR ...]

`--baseline` adds a third contestant (e.g. the `bal` binary of an older commit) and the ratio
ours/baseline, for before/after tables. Needs the binaries built (compare_bal.sh does that).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def run_json(cmd, json_path=None):
    """Runs cmd; returns the JSON report (from json_path, or the last stdout line)."""
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    if json_path:
        with open(json_path) as f:
            return json.load(f)
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", default=[os.path.join(ROOT, "..", "shared", "data", "bal")])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--solver", default="sparse-schur")
    ap.add_argument("--max-iterations", type=int, default=50)
    ap.add_argument("--ours", default=os.path.join(ROOT, "target", "release", "bal"))
    ap.add_argument("--ceres", default=os.path.join(ROOT, "target", "peers", "bal_ceres"))
    ap.add_argument("--baseline", default=None)
    ap.add_argument("--our-flags", default="")
    args = ap.parse_args()

    files = []
    for p in args.paths:
        if os.path.isdir(p):
            files += sorted(os.path.join(p, f) for f in os.listdir(p) if f.endswith((".txt", ".bz2")))
        else:
            files.append(p)
    tmp = tempfile.mkdtemp()
    ours_json = os.path.join(tmp, "ours.json")

    def ours_cmd(binary, f, t):
        return [binary, f, "--quiet", "--linear-solver", args.solver, "--threads", str(t),
                "--max-iterations", str(args.max_iterations), "--json", ours_json] + args.our_flags.split()

    print(f"ours: {args.ours}; Ceres: {args.ceres}; baseline: {args.baseline or '-'}; solver {args.solver}; "
          f"{args.repeats} alternating rounds, medians; host: {os.cpu_count()} cores")
    print()
    head = "| problem | threads | ours (s) | Ceres (s) | ours/Ceres (median of ratios) |"
    sep = "|---|---|---|---|---|"
    if args.baseline:
        head += " baseline (s) | ours/baseline |"
        sep += "---|---|"
    head += " final cost ours / Ceres | iterations ours / Ceres | peak MB ours / Ceres |"
    sep += "---|---|---|"
    print(head)
    print(sep)
    for f in files:
        for t in args.threads:
            o_t, c_t, b_t, r_c, r_b = [], [], [], [], []
            o = c = None
            for _ in range(args.repeats):
                o = run_json(ours_cmd(args.ours, f, t), ours_json)
                c = run_json([args.ceres, f, "--quiet", "--linear-solver", args.solver, "--threads", str(t),
                              "--max-iterations", str(args.max_iterations)])
                o_t.append(o["solve_time_s"])
                c_t.append(c["total_time_s"])
                r_c.append(o["solve_time_s"] / c["total_time_s"])
                if args.baseline:
                    b = run_json(ours_cmd(args.baseline, f, t), ours_json)
                    b_t.append(b["solve_time_s"])
                    r_b.append(o["solve_time_s"] / b["solve_time_s"])
            med = statistics.median
            row = f"| {os.path.basename(f)} | {t} | {med(o_t):.3f} | {med(c_t):.3f} | {med(r_c):.2f} |"
            if args.baseline:
                row += f" {med(b_t):.3f} | {med(r_b):.2f} |"
            row += (f" {o['final_cost']:.6e} / {c['final_cost']:.6e} | {o['iterations']} / {c['iterations']} |"
                    f" {o.get('peak_memory_mb', 0):.1f} / {c.get('peak_memory_mb', 0):.1f} |")
            print(row, flush=True)


if __name__ == "__main__":
    sys.exit(main())
