#!/usr/bin/env python3
"""Markdown tables of docs/results.md from `sarp eval building|team --json` output:
`python3 scripts/building_tables.py building|team results/<run>/result.json`."""
import json, sys
def ci(c, f):
    return f"[{c['lo']:{f}}, {c['hi']:{f}}]" if c else "-"
def building(path):
    d = json.load(open(path))
    out = ["| method | planning | cost [95% CI] | success [95% CI] | rounds | cost vs uniform [95% CI] | success diff | prior's top room holds the target | failures (limit / wrong after det. / wrong, no det.) | reports after 1 detection (wrong) / after 2+ (wrong) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in d['rows']:
        s = r['summary']; p = r.get('vs_uniform'); f = r['failures']
        out.append(f"| {r['method']} | {r['planning'].lower()} | {s['cost_mean']:.1f} {ci(s['cost_ci'], '.1f')} | {s['success_rate']:.3f} {ci(s['success_ci'], '.3f')} | {r['rounds_mean']:.2f} | " + (f"x{p['cost_ratio']:.3f} {ci(p['cost_ratio_ci'], '.3f')} | {p['success_diff']:+.3f}" if p else "- | -") + f" | {r['prior_room_top']:.3f} |" .replace("None","-") if r.get('prior_room_top') is not None else (f"| {r['method']} | {r['planning'].lower()} | {s['cost_mean']:.1f} {ci(s['cost_ci'], '.1f')} | {s['success_rate']:.3f} {ci(s['success_ci'], '.3f')} | {r['rounds_mean']:.2f} | " + (f"x{p['cost_ratio']:.3f} {ci(p['cost_ratio_ci'], '.3f')} | {p['success_diff']:+.3f}" if p else "- | -") + " | - |"))
        out[-1] += f" {f['step_limit']} / {f['wrong_after_detection']} / {f['never_detected']} |"
        e = r.get('reports')
        out[-1] += f" {e['after_one']} ({e['after_one_wrong']}) / {e['after_more']} ({e['after_more_wrong']}) |" if e else " - |"
    out.append("")
    out.append(f"{d['houses']} houses of {d['rooms']} rooms, {d['locations_mean']:.1f} locations on average, {d['trials_per_house']} trials each; offline solves {d['solve_seconds_hierarchical']:.1f} s (rooms' policies)" + (f", {d['solve_seconds_flat']:.1f} s (flat policies)" if d.get('solve_seconds_flat') is not None else "") + f", summed over threads; {d['seconds']:.1f} s in all.")
    return "\n".join(out)
def team(path):
    d = json.load(open(path))
    o = lambda x: "-" if x is None else f"{x:.2f}"
    rt = lambda x, c, k: f"{x:.3f}" if k == 1 or not c else f"{x:.3f} {ci(c, '.3f')}"
    out = ["| K | coordination | rounds [95% CI] | rounds / one robot's [95% CI] | total cost [95% CI] | cost / one robot's [95% CI] | success [95% CI] | first visit | first true detection | detection to end |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in d['rows']:
        out.append(f"| {r['robots']} | {r['coordination'] if r['robots'] > 1 else '-'} | {r['rounds_mean']:.2f} {ci(r['rounds_ci'], '.2f')} | {rt(r['rounds_ratio'], r.get('rounds_ratio_ci'), r['robots'])} | {r['cost_mean']:.1f} {ci(r['cost_ci'], '.1f')} | {rt(r['cost_ratio'], r.get('cost_ratio_ci'), r['robots'])} | {r['success_rate']:.3f} {ci(r['success_ci'], '.3f')} | {o(r.get('first_visit_mean'))} | {o(r.get('first_detection_mean'))} | {o(r.get('after_detection_mean'))} |")
    out.append("")
    out.append(f"{d['method']}, {d['houses']} houses of {d['rooms']} rooms ({d['locations_mean']:.1f} locations on average) x {d['trials_per_house']} trials, seed {d['seed']}; {d['seconds']:.1f} s.")
    return "\n".join(out)
kind, path = sys.argv[1], sys.argv[2]
print(building(path) if kind == 'building' else team(path))
