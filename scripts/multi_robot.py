"""Multi-robot shared-belief search: time to find and total cost against the number of robots.

Runs `sarp search --json` (every service embedded, simulated robots sharing one global graph and
one belief) on fixed floor plans and seeds, for each robot count, and prints a Markdown table.
Usage: python3 scripts/multi_robot.py [--sarp PATH] [--robots 1,2,4] [--seeds 1-5]
       [--scenes FloorPlan1,FloorPlan201,FloorPlan301,FloorPlan401]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def main():
    target_dir = os.environ.get("CARGO_TARGET_DIR", "target")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sarp", default=os.path.join(target_dir, "debug", "sarp"))
    p.add_argument("--robots", default="1,2,4")
    p.add_argument("--seeds", default="1-5")
    p.add_argument("--scenes", default="FloorPlan1,FloorPlan201,FloorPlan301,FloorPlan401")
    a = p.parse_args()
    lo, hi = (int(x) for x in a.seeds.split("-"))
    robots = [int(k) for k in a.robots.split(",")]
    scenes = a.scenes.split(",")
    rows = {}
    for k in robots:
        for scene in scenes:
            for seed in range(lo, hi + 1):
                cmd = [a.sarp, "search", "--scene", scene, "--robots", str(k), "--seed", str(seed), "--json"]
                t = time.monotonic()
                out = subprocess.run(cmd, capture_output=True, text=True)
                wall = time.monotonic() - t
                if out.returncode != 0:
                    print(f"FAILED: {' '.join(cmd)}\n{out.stderr}", file=sys.stderr)
                    sys.exit(1)
                r = json.loads(out.stdout.strip().splitlines()[-1])
                rows.setdefault(k, []).append((r["steps"], r["total_cost"], r["found"], wall))
    print(f"scenes {','.join(scenes)}; seeds {lo}-{hi}; the same (scene, seed) trials for every robot count")
    print()
    print("| robots | runs | rounds to report, mean (std) | total cost, mean (std) | success | wall s per search |")
    print("|---|---|---|---|---|---|")
    for k in robots:
        v = rows[k]
        steps = [x[0] for x in v]
        cost = [x[1] for x in v]
        ok = sum(1 for x in v if x[2]) / len(v)
        wall = statistics.mean(x[3] for x in v)
        print(f"| {k} | {len(v)} | {statistics.mean(steps):.2f} ({statistics.pstdev(steps):.2f}) | "
              f"{statistics.mean(cost):.1f} ({statistics.pstdev(cost):.1f}) | {ok:.2f} | {wall:.1f} |")


if __name__ == "__main__":
    main()
