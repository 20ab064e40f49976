#!/usr/bin/env python3
"""The Markdown table of a `sarp bench --json` run, as docs/performance.md prints its runs.

    target/release/sarp bench --json > run.json
    python3 scripts/bench_table.py run.json      # or: ... | python3 scripts/bench_table.py

The JSON is the one schema the docs' tables come from: every figure with its bench, case,
value, unit, the ceiling measured in the same run and what it is, the ratio, the sample size
and the issue's targets with whether they were met. A file that lacks a field fails with the
figure and the field named.
"""

import json
import sys

FIGURE_FIELDS = ("bench", "case", "value", "unit", "ceiling", "ceiling_what", "ratio",
                 "samples", "targets")


def value(v, unit):
    if v is None:
        return "-"
    if unit in ("ms", "us"):
        return f"{v:.3f} {unit}"
    if v >= 100:
        return f"{v:,.0f} {unit}"
    return f"{v:.2f} {unit}"


def row(i, f):
    for field in FIGURE_FIELDS:
        if field not in f:
            raise SystemExit(f"figure {i} ({f.get('bench', '?')} {f.get('case', '?')!r}): no field {field!r}")
    ceiling = "-" if f["ceiling"] is None else f"{value(f['ceiling'], f['unit'])} ({f['ceiling_what']})"
    ratio = "-" if f["ratio"] is None else f"{f['ratio']:.3f}"
    targets = "; ".join(f"{t['text']}: {'met' if t['met'] else 'NOT met'}" for t in f["targets"])
    case = f["case"].replace("|", "\\|")
    return f"| {f['bench']} | {case} | {value(f['value'], f['unit'])} | {ceiling} | {ratio} | {f['samples']} | {targets} |"


def main():
    source = open(sys.argv[1]) if len(sys.argv) > 1 else sys.stdin
    try:
        report = json.load(source)
    except json.JSONDecodeError as e:
        raise SystemExit(f"{getattr(source, 'name', 'stdin')}: not JSON: {e}")
    for field in ("figures", "seconds", "profile", "cpus", "quick"):
        if field not in report:
            raise SystemExit(f"{getattr(source, 'name', 'stdin')}: no field {field!r}")
    print("| bench | case | figure | ceiling (what) | ratio | n | targets |")
    print("|---|---|---|---|---|---|---|")
    for i, f in enumerate(report["figures"]):
        print(row(i, f))
    quick = ", --quick" if report["quick"] else ""
    print()
    print(f"{len(report['figures'])} figures in {report['seconds']:.1f} s, {report['profile']} build, "
          f"{report['cpus']} CPUs{quick}.")


if __name__ == "__main__":
    main()
