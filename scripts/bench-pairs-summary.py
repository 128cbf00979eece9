#!/usr/bin/env python3
"""Summarises scripts/bench-pairs.sh's CSV: per task, preset and build the median env
steps/s with its range, the median ratio to the matmul ceiling, the median ceiling and the
allocations per step; per later build the ratio to the first build within each round
(median and range); and, for builds run on more than one thread, the median speed-up over
one thread timed in the same process (range), with, where the CSV has it, the median
speed-up of independent products on every thread and the step's share of it (the median
over runs of speed-up / independent speed-up), as a Markdown table. A build run at several
thread counts is one build per count (`NAME@THREADS`).

    scripts/bench-pairs-summary.py runs.csv > summary.md
"""
import csv
import statistics
import sys
from collections import defaultdict


def main(path):
    rows = list(csv.DictReader(open(path)))
    if len({r.get("threads", "1") for r in rows}) > 1:
        for r in rows:
            r["build"] = f'{r["build"]}@{r["threads"]}'
    builds = list(dict.fromkeys(r["build"] for r in rows))
    configs = list(dict.fromkeys((r["env"], r["algo"]) for r in rows))
    by = defaultdict(list)
    per_round = defaultdict(dict)
    for r in rows:
        key = (r["env"], r["algo"])
        by[key + (r["build"],)].append(r)
        per_round[key + (r["round"],)][r["build"]] = float(r["steps_per_s"])
    base = builds[0]
    head = ["task", "algo"]
    for b in builds:
        head += [f"{b}: steps/s (range)", f"{b}: ratio", f"{b}: allocs"]
    for b in builds[1:]:
        head += [f"{b} / {base} (range)"]
    multi = [b for b in builds if any(r["build"] == b and r.get("speedup") for r in rows)]
    for b in multi:
        head += [f"{b}: speed-up over 1 thread (range)"]
        if any(r["build"] == b and r.get("independent_speedup") for r in rows):
            head += [f"{b}: independent products' speed-up (range)", f"{b}: share of it (range)"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for env, algo in configs:
        cells = [env, algo]
        for b in builds:
            rs = by[(env, algo, b)]
            sps = [float(r["steps_per_s"]) for r in rs]
            ratio = statistics.median(float(r["ceiling_ratio"]) for r in rs)
            allocs = statistics.median(float(r["allocs_per_step"]) for r in rs)
            cells += [
                f"{statistics.median(sps):.1f} ({min(sps):.1f}-{max(sps):.1f})",
                f"{ratio:.3f}",
                f"{allocs:.0f}",
            ]
        rounds = sorted({k[2] for k in per_round if k[:2] == (env, algo)}, key=int)
        for b in builds[1:]:
            q = [per_round[(env, algo, r)][b] / per_round[(env, algo, r)][base] for r in rounds]
            cells += [f"{statistics.median(q):.2f} ({min(q):.2f}-{max(q):.2f})"]
        for b in multi:
            rs = by[(env, algo, b)]
            q = [float(r["speedup"]) for r in rs]
            cells += [f"{statistics.median(q):.2f} ({min(q):.2f}-{max(q):.2f})"]
            if any(r.get("independent_speedup") for r in rows if r["build"] == b):
                ind = [float(r["independent_speedup"]) for r in rs]
                share = [float(r["speedup"]) / float(r["independent_speedup"]) for r in rs]
                cells += [
                    f"{statistics.median(ind):.2f} ({min(ind):.2f}-{max(ind):.2f})",
                    f"{statistics.median(share):.2f} ({min(share):.2f}-{max(share):.2f})",
                ]
        print("| " + " | ".join(cells) + " |")
    ceil = [float(r["ceiling_gflops"]) for r in rows]
    print()
    print(
        f"{len(rows)} runs, {len(rounds)} rounds; in-process matmul ceiling "
        f"{statistics.median(ceil):.1f} GFLOP/s median ({min(ceil):.1f}-{max(ceil):.1f})."
    )


if __name__ == "__main__":
    main(sys.argv[1])
