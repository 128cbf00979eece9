#!/usr/bin/env python3
"""One Markdown table row per mutated file of a cargo-mutants run.

    scripts/mutants-table.py MUTANTS_OUT PART SECONDS

Reads cargo-mutants' caught.txt, missed.txt, timeout.txt and unviable.txt (one mutant a
line, "path:line:col: description") and prints, per file: the part, the file, mutants,
caught, missed, unviable, timed out, and the part's wall time on the first row; then
the missed mutants, which each need a sharper test or a reason they are equivalent.
"""
import collections
import pathlib
import sys

out, part, seconds = pathlib.Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
kinds = ["caught", "missed", "unviable", "timeout"]
counts = collections.defaultdict(collections.Counter)
missed = []
for kind in kinds:
    path = out / f"{kind}.txt"
    lines = path.read_text().splitlines() if path.exists() else []
    for line in filter(None, lines):
        counts[line.split(":", 1)[0]][kind] += 1
        if kind in ("missed", "timeout"):
            missed.append(f"{kind}: {line}")
for i, (file, c) in enumerate(sorted(counts.items())):
    total = sum(c.values())
    time = f"{seconds // 60} min {seconds % 60} s" if i == 0 else ""
    print(f"| {part} | `{file}` | {total} | {c['caught']} | {c['missed']} | "
          f"{c['unviable']} | {c['timeout']} | {time} |")
for line in missed:
    print(f"  {line}")
