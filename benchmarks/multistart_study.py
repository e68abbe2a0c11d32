"""Every start of the optimum polished, on the reproduction's layouts: the data to judge a stop rule.

For each layout of ``uavjrc reproduce`` with the optimum (N <= 20; the heuristics' answers as warm
starts, as ``experiments/tasks.py`` runs it) the optimum polishes *every* start (``patience=0``) in
its default order, and records per start: the audited objective and feasibility of the start as
is and of its best polished answer, and the CPU time it took. ``--replay`` then replays stop rules
on these records and reports, per rule, the starts polished and the layouts where the rule would
have kept a lower objective than polishing every start.

Usage::

    .venv/bin/python benchmarks/multistart_study.py --seeds 20 --out /tmp/starts.json [--workers 2]
    .venv/bin/python benchmarks/multistart_study.py --replay /tmp/starts.json [more.json ...]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from uavjrc import Scenario, solve_batch
from uavjrc.core.channel import make_channel
from uavjrc.experiments.definitions import make_config
from uavjrc.solvers.optimal import Optimal


def point_layouts(n: int, p: float, noise: float | None, seeds: list[int]) -> list[dict[str, Any]]:
    """Every start of the optimum on the layouts ``seeds`` of one point, polished."""
    params = {"p_total_w": p, **({} if noise is None else {"noise_psd_w_per_hz": noise})}
    scenarios = [Scenario.random(n, s).with_params(**params) for s in seeds]
    opts = Optimal.Options.parse({"patience": 0})
    warm: list[dict[str, Any]] = [{} for _ in scenarios]
    for method in opts.seed_methods:
        for done, res in zip(warm, solve_batch(scenarios, method), strict=True):
            done[method] = res
    out = []
    for seed, sc, done in zip(seeds, scenarios, warm, strict=True):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            opt = Optimal(sc, opts, make_channel(None), warm_starts=done)
            opt.setup()
            starts = []
            while opt.has_next():
                before, c = len(opt.candidates), time.process_time()
                opt.next()
                cands = opt.candidates[before:]
                pol = [x for x in cands if x.report.get("polished")]
                feas = [x for x in pol if x.feasible]
                best = max(feas, key=lambda x: x.objective) if feas else None
                starts.append(
                    {
                        "label": cands[0].label,
                        "as_is": cands[0].objective,
                        "as_is_feasible": cands[0].feasible,
                        "polished": best.objective if best else None,
                        "cpu_s": time.process_time() - c,
                    }
                )
        out.append({"n": n, "p": p, "noise": noise, "seed": seed, "large": opt.large(), "starts": starts})
    return out


def collect(first: int, seeds: int, workers: int) -> list[dict[str, Any]]:
    """Seeds ``first`` .. ``first + seeds - 1`` of every point with the optimum."""
    cfg = make_config(seeds=100, include_optimal=True)
    groups: dict[tuple[Any, ...], list[int]] = {}
    for t in cfg.tasks():
        if "optimal" in t.methods and first <= t.seed < first + seeds:
            groups.setdefault((t.n_targets, t.p_total_w, t.noise_psd_w_per_hz), []).append(t.seed)
    jobs = [(n, p, d, s[i : i + 5]) for (n, p, d), s in groups.items() for i in range(0, len(s), 5)]
    with ProcessPoolExecutor(workers) as pool:
        return [r for part in pool.map(point_layouts, *zip(*jobs, strict=True)) for r in part]


# --- replay ------------------------------------------------------------------------------------

Layout = dict[str, Any]
Rule = Callable[[Layout], list[int]]


def values(start: dict[str, Any]) -> list[float]:
    """The feasible audited objectives a start contributes (as is, polished)."""
    out = [start["as_is"]] if start["as_is_feasible"] else []
    return out + ([start["polished"]] if start["polished"] is not None else [])


def replay_order(
    layout: Layout, order: list[int], always: int, patience: int, agree: int = 0, hopeless: int = 0
) -> list[int]:
    """The starts (indices) a rule polishes: ``order``, the first ``always`` of them in any case.

    As ``Optimal.next``: stop once ``patience`` (> 0) starts in a row have not raised the best
    feasible objective by more than 1e-6 relative, or (``agree`` > 0) once that many polished
    answers lie within 1e-6 relative of the best, or (``hopeless`` > 0) once that many starts gave
    no feasible candidate at all.
    """
    starts = layout["starts"]
    best, idle, done = -math.inf, 0, []
    for i in order:
        done.append(i)
        top = max([best, *values(starts[i])])
        improved = top > best + 1e-6 * abs(best) if math.isfinite(best) else math.isfinite(top)
        best, idle = (top, 0) if improved else (best, idle + 1)
        if hopeless and not math.isfinite(best) and len(done) >= hopeless:
            break
        if len(done) < always:
            continue
        polished = [starts[j]["polished"] for j in done if starts[j]["polished"] is not None]
        if agree and math.isfinite(best) and sum(v >= best - 1e-6 * abs(best) for v in polished) >= agree:
            break
        if patience and idle >= patience:
            break
    return done


def today(layout: Layout, hopeless: int = 0) -> list[int]:
    """Today's rule (replaying ``Optimal.next``): patience 6; from M = 11 patience 3 after the always-polished.

    ``hopeless`` > 0 adds the stop after that many starts without any feasible candidate.
    """
    n = len(layout["starts"])
    if layout["large"]:
        return replay_order(layout, list(range(n)), n - min(8, layout["n"]), 3, hopeless=hopeless)
    return replay_order(layout, list(range(n)), 0, 6, hopeless=hopeless)


def promising_first(layout: Layout) -> list[int]:
    """The starts feasible as they are, best audited objective first, then the others in today's order."""
    starts = layout["starts"]
    feasible = sorted((i for i, s in enumerate(starts) if s["as_is_feasible"]), key=lambda i: -starts[i]["as_is"])
    return feasible + [i for i in range(len(starts)) if i not in feasible]


def first_kinds(layout: Layout, kinds: tuple[str, ...]) -> list[int]:
    """The starts whose label (without its number) is in ``kinds`` first, then the rest in today's order."""
    labels = [s["label"].rstrip("0123456789") for s in layout["starts"]]
    head = [i for i, lab in enumerate(labels) if lab in kinds]
    return head + [i for i in range(len(labels)) if i not in head]


SEEDS = ("djrc", "orfc", "froc", "djrc+")


def rules() -> dict[str, Rule]:
    """The stop rules replayed: today's, agreement of k polished answers, and shorter schedules."""
    out: dict[str, Rule] = {"today: patience 6, or 3 after seeds+random from M = 11": today}
    for h in (1, 2, 3, 4):
        out[f"today, and stop after {h} starts without a feasible answer"] = lambda lay, h=h: today(lay, h)
    for k in (2, 3):
        out[f"agree {k}, today's order"] = lambda lay, k=k: replay_order(lay, list(range(len(lay["starts"]))), 0, 0, k)
        out[f"agree {k}, most promising first"] = lambda lay, k=k: replay_order(lay, promising_first(lay), 0, 0, k)
        out[f"agree {k} or patience 6, most promising first"] = lambda lay, k=k: replay_order(
            lay, promising_first(lay), 0, 6, k
        )
    for p in (1, 2, 3):
        out[f"seeds always, then patience {p}"] = lambda lay, p=p: replay_order(lay, first_kinds(lay, SEEDS), 4, p)
        out[f"seeds+random always, then patience {p}"] = lambda lay, p=p: replay_order(
            lay, first_kinds(lay, (*SEEDS, "random")), 6, p
        )
    out["seeds only"] = lambda lay: replay_order(lay, first_kinds(lay, SEEDS), 4, 1, 0)[:4]
    return out


def best_of(layout: Layout, idx: list[int]) -> float:
    """Best feasible audited objective among the starts ``idx`` (-inf if none)."""
    return max([v for i in idx for v in values(layout["starts"][i])], default=-math.inf)


def replay(paths: list[str]) -> None:
    """Print, per rule: mean starts polished, CPU against today's rule, misses against today and every start."""
    layouts = [lay for path in paths for lay in json.loads(Path(path).read_text())]
    print(f"{len(layouts)} layouts; a miss: a best objective lower by more than 1e-6 relative")
    print("| rule | starts polished | CPU vs today | misses vs today | misses vs every start | worst loss vs today |")
    print("|---|---:|---:|---:|---:|---:|")
    everything = list(range(max(len(lay["starts"]) for lay in layouts)))
    for name, rule in rules().items():
        polished = miss_today = miss_all = 0
        cpu = cpu_today = 0.0
        worst = 0.0
        for lay in layouts:
            idx, base = rule(lay), today(lay)
            polished += len(idx)
            cpu += sum(lay["starts"][i]["cpu_s"] for i in idx)
            cpu_today += sum(lay["starts"][i]["cpu_s"] for i in base)
            got, ref = best_of(lay, idx), best_of(lay, base)
            every = best_of(lay, everything[: len(lay["starts"])])
            miss_all += math.isfinite(every) and not got >= every - 1e-6 * abs(every)
            if math.isfinite(ref) and not got >= ref - 1e-6 * abs(ref):
                miss_today += 1
                worst = min(worst, (got - ref) / ref if math.isfinite(got) else -1.0)
        print(
            f"| {name} | {polished / len(layouts):.2f} | {cpu / cpu_today:.2f} | {miss_today} | {miss_all} "
            f"| {10 * math.log10(1 + worst) if worst > -1 else -math.inf:.2f} dB |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out")
    ap.add_argument("--replay", nargs="+", help="record files to replay")
    args = ap.parse_args()
    if args.replay:
        replay(args.replay)
        return
    data = collect(args.first_seed, args.seeds, args.workers)
    Path(args.out).write_text(json.dumps(data))
    print(f"{len(data)} layouts written to {args.out}")


if __name__ == "__main__":
    main()
