"""What message signing costs the runtime: wall time with the HMAC tags on and off, at M = 50.

Runs ``run_swarm`` in-process (one event loop, so every tag of every agent is
computed and checked on one core) alternately with the run's key and with the
benchmark's switch that turns tags off (``uavjrc.runtime.swarm.make_key``
returning None: the tag is 32 zero bytes and nobody checks it), ``--repeats``
times each, and reports the median wall time of each, their ratio, and the
time of the tag alone (seal + verify of the run's datagrams, timed apart)
as a share of the signed run's wall time.

    .venv/bin/python benchmarks/runtime_signing.py --targets 50 --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import time

from uavjrc import Params, Scenario
from uavjrc.runtime import run_swarm
from uavjrc.runtime import swarm as swarm_module
from uavjrc.runtime.messages import Bounds, Signer, Verifier
from uavjrc.runtime.transports import TRANSPORTS


def one_run(sc: Scenario, signed: bool, args: argparse.Namespace) -> tuple[float, int]:
    real = swarm_module.make_key
    if not signed:
        swarm_module.make_key = lambda: None
    try:
        t0 = time.perf_counter()
        r = run_swarm(sc, args.method, max_iter=args.max_iter, transport=args.transport)
        wall = time.perf_counter() - t0
    finally:
        swarm_module.make_key = real
    assert r.network["signed"] is signed
    return wall, r.network["messages_sent"]


def tag_cost_s(n_messages: int, bounds: Bounds) -> float:
    """Seconds to seal and verify ``n_messages`` reports with a key, minus the same without one."""
    fields = {
        "round": 4,
        "boot": 0,
        "position": [100.0, 200.0, 40.0],
        "gamma": 0.5,
        "target": [100.0, 200.0],
        "rcs_m2": 1.0,
        "weight": 0.02,
        "acted": True,
        "stuck": False,
    }

    batch = min(n_messages, 2000)

    def run(key: bytes | None) -> float:
        signer, verifier = Signer(key, "uav/3"), Verifier(key, "fbs", 0, bounds)
        t0 = time.perf_counter()
        for _ in range(batch):
            assert verifier.accept(signer.seal("fbs", 0, "report", fields)) is not None
        return time.perf_counter() - t0

    # the fastest of several interleaved batches of each: on a loaded machine, the least disturbed
    signed = min(run(b"k" * 32) for _ in range(7))
    unsigned = min(run(None) for _ in range(7))
    return max(signed - unsigned, 0.0) * n_messages / batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--area", type=float, default=2000.0, help="side of the square area [m]")
    parser.add_argument("--method", choices=["djrc", "djrc+"], default="djrc")
    parser.add_argument("--max-iter", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--transport", choices=list(TRANSPORTS), default="udp")
    args = parser.parse_args()
    sc = Scenario.random(args.targets, args.seed, Params(x_max_m=args.area, y_max_m=args.area))
    walls: dict[bool, list[float]] = {True: [], False: []}
    messages = 0
    for _ in range(args.repeats):
        for signed in (True, False):
            wall, messages = one_run(sc, signed, args)
            walls[signed].append(wall)
    on, off = statistics.median(walls[True]), statistics.median(walls[False])
    p = sc.params
    bounds = Bounds.for_area((p.x_min_m, p.x_max_m), (p.y_min_m, p.y_max_m), p.h_max_m, args.targets, 1000, 1.0)
    tags = tag_cost_s(messages, bounds)
    print(f"{args.method} over {args.transport}, M = {args.targets}, <= {args.max_iter} rounds, {messages} messages")
    print(f"signed   median {on:.3f} s  runs {', '.join(f'{w:.3f}' for w in walls[True])}")
    print(f"unsigned median {off:.3f} s  runs {', '.join(f'{w:.3f}' for w in walls[False])}")
    print(f"wall time signed / unsigned: {on / off:.3f} ({(on - off) / on:+.1%} of the signed run)")
    print(f"the tags alone (seal + verify of {messages} messages, timed apart): {tags:.4f} s = {tags / on:.2%} of it")


if __name__ == "__main__":
    main()
