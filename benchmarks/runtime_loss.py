"""Rounds and objective of distributed DJRC or DJRC+ against the message-loss rate (the tables of docs/runtime.md).

For each seeded layout ``Scenario.random(M, seed)`` and each loss rate, run
``run_swarm(..., loss=P, seed=seed)`` in-process and record whether it ends
feasible, its rounds, eta_t, messages and wall time, and every safety
constraint (all but C2) broken at the end of any round (from the agents' own
logs). Two protocols: the default (an unanswered broadcast is re-sent within
the round) and ``--one-shot`` (each broadcast sent once; a round lasts
``--round-timeout``).

    .venv/bin/python benchmarks/runtime_loss.py --seeds 20 --out results/runtime_loss.csv
    .venv/bin/python benchmarks/runtime_loss.py --seeds 20 --area 500 --out results/runtime_loss_500.csv
    .venv/bin/python benchmarks/runtime_loss.py --seeds 20 --one-shot --max-iter 300
    .venv/bin/python benchmarks/runtime_loss.py --method djrc+ --seeds 20 --out results/runtime_loss_plus.csv

``rounds`` is the number of rounds flown; DJRC+ returns its best feasible
iterate, whose round is ``kept_round`` (the CSV only).
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
from pathlib import Path

from uavjrc import Params, Scenario, evaluate
from uavjrc.runtime import run_swarm, true_rounds
from uavjrc.runtime.transports import TRANSPORTS

SAFETY = {"C1", "C3", "C5", "C6", "C7", "C8", "FBS_MARGIN"}


def one_run(seed: int, targets: int, loss: float, args: argparse.Namespace) -> dict:
    sc = Scenario.random(targets, seed, Params(x_max_m=args.area, y_max_m=args.area))
    network = {"loss": loss, "seed": seed, "transport": args.transport}
    if args.one_shot:
        network.update(resend=False, round_timeout_s=args.round_timeout, dead_after=args.dead_after)
    max_iter = args.max_iter if args.max_iter is not None else (1000 if args.method == "djrc" else 200)
    r = run_swarm(sc, args.method, max_iter=max_iter, **network)
    breaks = sum(v.constraint in SAFETY for dep in true_rounds(r) for v in evaluate(dep, sc.params).violations)
    n = r.network
    return {
        "seed": seed,
        "loss": loss,
        "status": r.status,
        "feasible": r.feasible,
        "rounds": n["rounds"],
        "kept_round": r.iterations,
        "eta_total_db": r.eta_total_db,
        "objective": r.objective,
        "messages_sent": n["messages_sent"],
        "messages_lost": n["messages_lost"],
        "messages_late": n["messages_late"],
        "round_timeouts": n["round_timeouts"],
        "uavs_lost": len(n["uavs_lost"]),
        "safety_breaks": breaks,
        "wall_s": n["wall_s"],
    }


def summarise(rows: list[dict], rates: list[float]) -> str:
    clean = {r["seed"]: r["feasible"] for r in rows if r["loss"] == 0}
    lines = [
        "| loss | feasible | feasible where loss-free is | mean rounds | mean rounds (feasible) | "
        "mean eta_t dB (feasible) | mean objective (feasible) | messages lost/sent | safety breaks | "
        "UAVs counted lost | mean wall s |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for loss in rates:
        sub = [r for r in rows if r["loss"] == loss]
        ok = [r for r in sub if r["feasible"]]
        kept = sum(r["feasible"] for r in sub if clean.get(r["seed"]))
        lost = sum(r["messages_lost"] for r in sub)
        sent = sum(r["messages_sent"] for r in sub)

        def mean(key: str, among: list[dict]) -> str:
            values = [r[key] for r in among if r[key] is not None and math.isfinite(r[key])]
            return f"{statistics.fmean(values):.2f}" if values else "-"

        lines.append(
            f"| {loss:.0%} | {len(ok)}/{len(sub)} | {kept}/{sum(clean.values())} | {mean('rounds', sub)} | "
            f"{mean('rounds', ok)} | {mean('eta_total_db', ok)} | {mean('objective', ok)} | {lost}/{sent} | "
            f"{sum(r['safety_breaks'] for r in sub)} | {sum(r['uavs_lost'] for r in sub)} | {mean('wall_s', sub)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--targets", type=int, default=8)
    parser.add_argument("--area", type=float, default=1000.0, help="side of the square area [m]")
    parser.add_argument("--rates", default="0,0.1,0.3,0.5")
    parser.add_argument("--method", choices=["djrc", "djrc+"], default="djrc")
    parser.add_argument("--max-iter", type=int, default=None, help="default: 1000 for djrc, 200 (its own) for djrc+")
    parser.add_argument("--one-shot", action="store_true", help="send each broadcast once per round")
    parser.add_argument("--round-timeout", type=float, default=0.05, help="[s], with --one-shot")
    parser.add_argument("--dead-after", type=int, default=10, help="with --one-shot")
    parser.add_argument("--transport", choices=list(TRANSPORTS), default="udp")
    parser.add_argument("--out", type=Path, default=None, help="CSV of every run")
    args = parser.parse_args()
    rates = [float(x) for x in args.rates.split(",")]
    rows = []
    for seed in range(args.seeds):
        for loss in rates:
            rows.append(one_run(seed, args.targets, loss, args))
            row = rows[-1]
            print(
                f"seed {seed:2d} loss {loss:.0%}: {row['status']:>10} {row['rounds']:4d} rounds "
                f"{row['wall_s']:6.2f} s, {row['safety_breaks']} safety breaks",
                file=sys.stderr,
            )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    protocol = "one-shot" if args.one_shot else "re-send within the round"
    print(
        f"{args.method} over {args.transport}, M = {args.targets}, area {args.area:g} m, {args.seeds} layouts, "
        f"protocol: {protocol}, "
        f"max_iter {args.max_iter if args.max_iter is not None else 'the method default'}\n"
    )
    print(summarise(rows, rates))


if __name__ == "__main__":
    main()
