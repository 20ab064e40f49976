#!/usr/bin/env python3
"""Where a round's time goes, from a recording's envelope stamps (every service stamps what it
publishes with its wall clock; on one machine the clocks agree).

    sarp search --robots 1 --seed 2 --record run.mcap
    sarp mcap cat run.mcap > run.jsonl
    python3 scripts/round_timeline.py run.jsonl [more.jsonl ...]

or, for the 20-robot soak (the soak deployment plus a recorder writing /tmp/soak.mcap):

    sarp bench --only soak --soak-deployment deployments/soak-recorded.deploy.json5
    sarp mcap cat /tmp/soak.mcap > soak.jsonl && python3 scripts/round_timeline.py soak.jsonl

A round of a task is decided once every robot's observation is in; these figures start at the
last of them (`first -> last observation` is how far apart the robots' observations came).
Rounds after the task's start (whose first command waits for the POMDP solve) only. For the
rounds whose images showed the target (the policy asks inference for `lambda`), the time is
cut at each message of the chain, each stage being Zenoh hops plus the work of the service that
sends the next message:

    last observation -> local graphs   robot to relay; decode, validation, encode (last image)
    local graphs -> deltas             relay to graph fusion; the fusion update (last image)
    last observation -> request        robot to policy; the policy asks (since wire schema 4 at
                                       once, naming the round's images)
    later of deltas, request -> reply  fusion or policy to inference; belief propagation
    reply -> command                   inference to policy; the Bayes update and the action

Prints p50, p90, p99 and max of each in ms, and the number of rounds.
"""
import collections
import json
import sys


def quantile(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))] if xs else float("nan")


def first_after(stamps, t):
    """The first stamp at or after `t` (less 1 ms of clock jitter): a robot's image counter
    starts again with each simulator, so (robot, seq) names more than one image in a long run."""
    later = [s for s in stamps if s >= t - 1_000_000]
    return min(later) if later else None


def rounds(lines, out):
    """Adds one recording's rounds to `out` (name -> list of ms)."""
    obs = collections.defaultdict(list)
    cmd = collections.defaultdict(list)
    local = collections.defaultdict(list)
    delta = collections.defaultdict(list)
    req, rep = {}, {}
    for line in lines:
        m = json.loads(line)
        topic, msg = m["topic"], m.get("message")
        if not isinstance(msg, dict) or "body" not in msg:
            continue
        b, t = msg["body"], msg["stamp_ns"]
        if topic.endswith("/observation"):
            obs[(b["task_id"], b["step"])].append(
                (t, b["observation"], b["robot_id"], b.get("local_graph_seq")))
        elif topic.endswith("/command"):
            cmd[(b["task_id"], b["step"])].append(t)
        elif "/graph/local/" in topic:
            local[(b["robot_id"], b["seq"])].append(t)
        elif topic.endswith("/graph/delta"):
            delta[(b["source_robot"], b["source_seq"])].append(t)
        elif topic.endswith("/inference/request") and b["kind"] == "Bias":
            req[(b["task_id"], b["request_id"])] = t
        elif topic.endswith("/inference/reply"):
            rep.setdefault((b["task_id"], b["request_id"]), t)
    ms = lambda a, b: (b - a) / 1e6
    for (task, step), seen in obs.items():
        if step == 0 or (task, step + 1) not in cmd:
            continue
        first, last = min(o[0] for o in seen), max(o[0] for o in seen)
        t_cmd = min(cmd[(task, step + 1)])
        detected = any(o[1] == "Detected" for o in seen)
        kind = "with" if detected else "without"
        out[f"round {kind} a detection: last observation -> command"].append(ms(last, t_cmd))
        out[f"round {kind} a detection: first -> last observation"].append(ms(first, last))
        if not detected:
            continue
        locals_ = [first_after(local[(o[2], o[3])], o[0]) for o in seen if o[3] is not None]
        if not locals_ or None in locals_:
            continue
        deltas = [first_after(delta[(o[2], o[3])], t)
                  for o, t in zip([o for o in seen if o[3] is not None], locals_)]
        t_req, t_rep = req.get((task, step)), rep.get((task, step))
        if None in deltas or t_req is None or t_rep is None:
            continue
        out["  last observation -> local graphs"].append(ms(last, max(locals_)))
        out["  local graphs -> deltas"].append(ms(max(locals_), max(deltas)))
        out["  last observation -> request"].append(ms(last, t_req))
        out["  later of deltas, request -> reply"].append(ms(max(max(deltas), t_req), t_rep))
        out["  reply -> command"].append(ms(t_rep, t_cmd))


ORDER = [
    "round without a detection: first -> last observation",
    "round without a detection: last observation -> command",
    "round with a detection: first -> last observation",
    "round with a detection: last observation -> command",
    "  last observation -> local graphs",
    "  local graphs -> deltas",
    "  last observation -> request",
    "  later of deltas, request -> reply",
    "  reply -> command",
]


def main(recordings):
    out = collections.defaultdict(list)
    for lines in recordings:
        rounds(lines, out)
    print(f"{'ms':56} {'p50':>8} {'p90':>8} {'p99':>8} {'max':>8} {'rounds':>6}")
    for name in ORDER:
        xs = out.get(name, [])
        print(f"{name:56} {quantile(xs, 0.5):8.3f} {quantile(xs, 0.9):8.3f} "
              f"{quantile(xs, 0.99):8.3f} {max(xs, default=float('nan')):8.3f} {len(xs):6}")


if __name__ == "__main__":
    main([open(f) for f in sys.argv[1:]] or [sys.stdin])
