#!/usr/bin/env python3
"""Where a round's time goes, from a recording's envelope stamps (every service stamps what it
publishes with its wall clock; on one machine the clocks agree).

    sarp search --robots 1 --seed 2 --record run.mcap
    sarp mcap cat run.mcap | python3 scripts/round_timeline.py
    python3 scripts/round_timeline.py a.jsonl b.jsonl ...   # several recordings' `mcap cat`

For each round after the task's start: the robot's observation to the policy's next command. For the rounds whose
image showed the target (the policy asks inference for `lambda`), the same time cut at each
message of the chain, each stage being one Zenoh hop plus the work of the service that sends
the next message:

    observation -> local graph   robot to relay, the relay's decode, validation and encode
    local graph -> delta         relay to graph fusion, the fusion update
    delta -> request             fusion to policy, the policy's check that the round is fused
                                 (0 when the request came first: since wire schema 4 the
                                 policy asks at once, naming the round's images)
    delta/request -> reply       the later of the two to inference's reply: fusion or policy
                                 to inference, belief propagation
    reply -> command             inference to policy, the Bayes update and the policy's action

Prints p50, p99 and max of each in ms, and the number of rounds.
"""
import json
import sys

STAGES = ["observation -> local graph", "local graph -> delta", "delta -> request",
          "delta/request -> reply", "reply -> command"]


def quantile(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))] if xs else float("nan")


def rounds(lines, plain, detected, stages):
    """Adds one recording's rounds to the lists."""
    obs, local, delta, cmd, req, rep = {}, {}, {}, {}, {}, {}
    for line in lines:
        m = json.loads(line)
        topic, msg = m["topic"], m["message"]
        if not isinstance(msg, dict) or "body" not in msg:
            continue
        b, t = msg["body"], msg["stamp_ns"]
        if topic.endswith("/observation"):
            obs[(b["task_id"], b["robot_id"], b["step"])] = (
                t, b.get("local_graph_seq"), b["observation"])
        elif "/graph/local/" in topic:
            local[(b["robot_id"], b["seq"])] = t
        elif topic.endswith("/graph/delta"):
            delta.setdefault((b["source_robot"], b["source_seq"]), t)
        elif topic.endswith("/command"):
            cmd[(b["task_id"], b["robot_id"], b["step"])] = t
        elif topic.endswith("/inference/request") and b["kind"] == "Bias":
            req[(b["task_id"], b["request_id"])] = t
        elif topic.endswith("/inference/reply"):
            rep.setdefault((b["task_id"], b["request_id"]), t)
    for (task, robot, step), (t_obs, seq, what) in obs.items():
        if step == 0:
            # The task's start: its first command waits for the POMDP solve (`sarp bench
            # decision` reports it on its own).
            continue
        t_cmd = cmd.get((task, robot, step + 1))
        if t_cmd is None:
            continue
        ms = (t_cmd - t_obs) / 1e6
        if what != "Detected" or seq is None:
            plain.append(ms)
            continue
        t_delta, t_req = delta.get((robot, seq)), req.get((task, step))
        if t_delta is None or t_req is None:
            continue
        chain = [t_obs, local.get((robot, seq)), t_delta, max(t_delta, t_req),
                 rep.get((task, step)), t_cmd]
        if any(t is None for t in chain):
            continue
        detected.append(ms)
        for s, a, b in zip(STAGES, chain, chain[1:]):
            stages[s].append((b - a) / 1e6)


def main(recordings):
    plain, detected, stages = [], [], {s: [] for s in STAGES}
    for lines in recordings:
        rounds(lines, plain, detected, stages)
    row = lambda name, xs: print(f"{name:34} {quantile(xs, 0.5):8.3f} {quantile(xs, 0.99):8.3f} "
                                 f"{max(xs, default=float('nan')):8.3f} {len(xs):6}")
    print(f"{'ms':34} {'p50':>8} {'p99':>8} {'max':>8} {'rounds':>6}")
    row("no detection: observation -> command", plain)
    row("detection: observation -> command", detected)
    for s in STAGES:
        row("  " + s, stages[s])


if __name__ == "__main__":
    main([open(f) for f in sys.argv[1:]] or [sys.stdin])
