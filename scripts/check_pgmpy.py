#!/usr/bin/env python3
"""Check `sarp bp --json` against pgmpy on seeded random tree networks.

Usage:
  check_pgmpy.py check  [--count N] [--seed S]   # agreement within 1e-6, exit 1 on mismatch
  check_pgmpy.py timing [--seed S]               # time on 20/100/500-node trees and the ratio

The network generator is here (pure Python, seeded) and writes the UAI `MARKOV` format, so the
check also exercises sarp's UAI and .evid readers. pgmpy gets the same factors in memory.
The sarp binary is $SARP_BIN (default $CARGO_TARGET_DIR/debug/sarp, then target/debug/sarp);
the `bp_json` example of sarp-context takes the same arguments and can stand in for it.
"""
import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time

import numpy as np

import warnings

warnings.filterwarnings("ignore", category=FutureWarning)
try:  # pgmpy >= 1.0
    from pgmpy.models import DiscreteMarkovNetwork as MarkovNetwork
except ImportError:
    try:
        from pgmpy.models import MarkovNetwork
    except ImportError:  # older pgmpy
        from pgmpy.models import MarkovModel as MarkovNetwork
from pgmpy.factors.discrete import DiscreteFactor
from pgmpy.inference import BeliefPropagation, VariableElimination

TOL = 1e-6


def sarp_bin():
    if os.environ.get("SARP_BIN"):
        return os.environ["SARP_BIN"]
    target = os.environ.get("CARGO_TARGET_DIR", "target")
    return os.path.join(target, "debug", "sarp")


def random_tree(n, max_card, rng):
    """Cardinalities, and factors as (scope, flat table with the last variable fastest)."""
    cards = [rng.randint(2, max_card) for _ in range(n)]
    factors = []
    for v in range(n):
        factors.append(([v], [rng.uniform(0.1, 2.0) for _ in range(cards[v])]))
    for v in range(1, n):
        u = rng.randrange(v)
        factors.append(([u, v], [rng.uniform(0.1, 2.0) for _ in range(cards[u] * cards[v])]))
    return cards, factors


def write_uai(path, cards, factors):
    with open(path, "w") as f:
        f.write("MARKOV\n%d\n%s\n%d\n" % (len(cards), " ".join(map(str, cards)), len(factors)))
        for scope, _ in factors:
            f.write("%d %s\n" % (len(scope), " ".join(map(str, scope))))
        for _, table in factors:
            f.write("\n%d\n%s\n" % (len(table), " ".join(repr(x) for x in table)))


def write_evid(path, evidence):
    with open(path, "w") as f:
        f.write("%d %s\n" % (len(evidence), " ".join("%d %d" % kv for kv in evidence.items())))


def run_sarp(uai, evid=None):
    cmd = [sarp_bin(), "bp", uai, "--json"]
    if os.path.basename(cmd[0]).startswith("bp_json"):
        cmd = [cmd[0], uai, "--json"]  # the example takes no subcommand
    if evid:
        cmd += ["--evidence", evid]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out), time.perf_counter() - t0


def pgmpy_model(cards, factors):
    model = MarkovNetwork()
    model.add_nodes_from(["x%d" % v for v in range(len(cards))])
    for scope, _ in factors:
        if len(scope) == 2:
            model.add_edge("x%d" % scope[0], "x%d" % scope[1])
    for scope, table in factors:
        model.add_factors(
            DiscreteFactor(["x%d" % v for v in scope], [cards[v] for v in scope], np.array(table))
        )
    model.check_model()
    return model


def pgmpy_marginals(engine, n, evidence):
    """One query per variable (a multi-variable query builds the joint in pgmpy 1.x)."""
    ev = {"x%d" % k: v for k, v in evidence.items()} or None
    out = []
    for v in range(n):
        if v in evidence:
            out.append(None)
            continue
        f = engine.query(variables=["x%d" % v], evidence=ev, show_progress=False)
        vals = np.asarray(f.values, dtype=float)
        out.append(list(vals / vals.sum()))
    return out


def pgmpy_calibrated_marginals(model, n):
    """pgmpy's fastest route to all marginals: calibrate the junction tree once, then
    marginalise each variable out of one clique belief."""
    bp = BeliefPropagation(model)
    bp.calibrate()
    beliefs = bp.get_clique_beliefs()
    home = {}
    for clique, belief in beliefs.items():
        for var in clique:
            home.setdefault(var, belief)
    out = []
    for v in range(n):
        name = "x%d" % v
        b = home[name]
        others = [u for u in b.scope() if u != name]
        m = b.marginalize(others, inplace=False) if others else b
        vals = np.asarray(m.values, dtype=float)
        out.append(list(vals / vals.sum()))
    return out


def compare(name, ours, ref, evidence):
    worst = 0.0
    for v, r in enumerate(ref):
        if r is None:
            exp = [0.0] * len(ours[v])
            exp[evidence[v]] = 1.0
            r = exp
        if len(ours[v]) != len(r):
            print("%s: variable %d has %d states in sarp, %d in pgmpy" % (name, v, len(ours[v]), len(r)))
            return float("inf")
        worst = max(worst, max(abs(a - b) for a, b in zip(ours[v], r)))
    return worst


def check(args):
    rng = random.Random(args.seed)
    failures = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.count):
            n = rng.randint(2, 40)
            cards, factors = random_tree(n, 4, rng)
            evidence = {}
            if i % 2 == 1:
                for v in rng.sample(range(n), k=min(n - 1, rng.randint(1, 3))):
                    evidence[v] = rng.randrange(cards[v])
            uai = os.path.join(tmp, "net%d.uai" % i)
            write_uai(uai, cards, factors)
            evid = None
            if evidence:
                evid = os.path.join(tmp, "net%d.evid" % i)
                write_evid(evid, evidence)
            ours, _ = run_sarp(uai, evid)
            model = pgmpy_model(cards, factors)
            bp_ref = pgmpy_marginals(BeliefPropagation(model), n, evidence)
            ve_ref = pgmpy_marginals(VariableElimination(model), n, evidence)
            d_bp = compare("net%d" % i, ours["marginals"], bp_ref, evidence)
            d_ve = compare("net%d" % i, ours["marginals"], ve_ref, evidence)
            ok = bool(d_bp <= TOL and d_ve <= TOL and ours["converged"])
            failures += 0 if ok else 1
            print("net%-3d n=%-3d evidence=%d  max|sarp-pgmpyBP|=%.2e  max|sarp-pgmpyVE|=%.2e  "
                  "iterations=%d converged=%s  %s" % (i, n, len(evidence), d_bp, d_ve,
                                                     ours["iterations"], ours["converged"],
                                                     "ok" if ok else "MISMATCH"))
    print("%d/%d networks agree within %g" % (args.count - failures, args.count, TOL))
    return 1 if failures else 0


def timing(args):
    rng = random.Random(args.seed)
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        # Process start-up of sarp, measured on a 1-variable network (best of 5).
        one = os.path.join(tmp, "one.uai")
        write_uai(one, [2], [([0], [1.0, 1.0])])
        startup = min(run_sarp(one)[1] for _ in range(5))
        print("sarp start-up (1-variable network, best of 5): %.4f s" % startup)
        print("%6s %10s %12s %12s %10s %14s %10s" % ("nodes", "sarp_s", "pgmpy_bp_s", "pgmpy_ve_s",
                                                  "bp_ratio", "ratio_no_start", "max_diff"))
        sys.stdout.flush()
        for n in args.sizes:
            cards, factors = random_tree(n, 3, rng)
            uai = os.path.join(tmp, "t%d.uai" % n)
            write_uai(uai, cards, factors)
            ours, t_sarp = run_sarp(uai)
            t0 = time.perf_counter()
            model = pgmpy_model(cards, factors)
            ref = pgmpy_calibrated_marginals(model, n)
            t_bp = time.perf_counter() - t0
            t0 = time.perf_counter()
            ve = VariableElimination(model)
            ve_ref = pgmpy_marginals(ve, n, {}) if n <= 100 else None
            t_ve = time.perf_counter() - t0 if ve_ref is not None else float("nan")
            d = compare("t%d" % n, ours["marginals"], ref, {})
            if not d <= TOL:
                status = 1
            net = max(t_sarp - startup, 1e-6)
            print("%6d %10.4f %12.4f %12.4f %9.1fx %13.0fx %10.2e" % (n, t_sarp, t_bp, t_ve, t_bp / t_sarp,
                                                                   t_bp / net, d))
            sys.stdout.flush()
    print("sarp_s: wall time of one `sarp bp --json` process (start-up, UAI parsing, BP, JSON). "
          "pgmpy_bp_s: building the model in memory, BeliefPropagation.calibrate() and one "
          "marginal per variable from the clique beliefs. pgmpy_ve_s: one VariableElimination "
          "query per variable (skipped above 100 nodes). bp_ratio = pgmpy_bp_s / sarp_s; "
          "ratio_no_start = pgmpy_bp_s / (sarp_s - start-up), a rough in-process estimate.")
    return status


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", choices=["check", "timing"], nargs="?", default="check")
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--sizes", type=lambda t: [int(x) for x in t.split(",")], default=[20, 100, 500],
                   help="timing: comma-separated node counts")
    args = p.parse_args()
    if not os.path.exists(sarp_bin()):
        print("sarp binary not found at %s (set SARP_BIN)" % sarp_bin(), file=sys.stderr)
        return 2
    return check(args) if args.mode == "check" else timing(args)


if __name__ == "__main__":
    sys.exit(main())
