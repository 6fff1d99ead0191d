"""Where the policy server's memory goes as a trial runs on (issue 8, the soak's memory growth).

The 30-minute soak measured pice_policy_server's resident set growing by
4.6 MiB (265 updates). This runs the real node class in this process
(``PolicyServerNode``, saving after every request as in the graph) and feeds
it ``--requests`` impedance-update requests built from a linear system like
one phase (x' = 0.8 x + B u + noise, per phase), far more than a trial makes
(135 updates), and reports every ``--every`` requests:

- the resident set size (a first pass, untraced: ``tracemalloc``'s own
  bookkeeping would add about twice the heap it traces);
- the Python heap (a second pass on a fresh node, traced) and, at its end,
  the allocation sites (file:line) that hold the heap's growth since the
  first report, largest first. What the node keeps by design is
  the samples (every evaluation uses all of them: Algorithm 2 on all data so
  far), the policy events and the answered requests (so that a request
  repeated after a restart is answered again, not recorded twice).

The fitted slopes (KiB of heap per request, MiB of RSS per 1000 requests)
tell how long a session can run.

Run: .venv/bin/python benchmarks/policy_server_memory.py [--requests 2000] [--every 250]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import rclpy
from pice_tuner.policy_server_node import PolicyServerNode
from soak import rss_mib  # the soak's per-process RSS, a sibling script
from std_msgs.msg import Float64MultiArray


def feed(node: PolicyServerNode, requests: int, every: int, seed: int, trace: bool
         ) -> tuple[np.ndarray, list[tracemalloc.StatisticDiff], float]:
    """Send ``requests`` requests to ``node``; rows (index, heap MiB, RSS MiB) every ``every``.

    Each request carries the four phases' samples of the previous update of a
    linear system x' = 0.8 x + B u + noise (B random per phase), and the state
    to act on. With ``trace`` the heap is traced and the allocation sites of
    its growth since request ``every`` are returned too.
    """
    rng = np.random.default_rng(seed)
    B = rng.normal(0.0, 0.05, size=(4, 2, 3))
    x = rng.normal(0.0, 0.2, size=(4, 2))
    u = np.zeros((4, 3))
    msg = Float64MultiArray()
    rows, first = [], None
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    for index in range(requests + 1):
        if index % every == 0:
            gc.collect()
            heap = tracemalloc.get_traced_memory()[0] / 2**20 if trace else float("nan")
            rows.append((index, heap, rss_mib(os.getpid())))
            if trace and index == every:
                first = tracemalloc.take_snapshot()
        if index == requests:
            break
        x_next = 0.8 * x + np.einsum("pij,pj->pi", B, u) + rng.normal(0.0, 0.05, size=(4, 2))
        samples = []
        if index > 0:
            g = (x_next**2 * [1.0, 0.5]).sum(axis=1)
            samples = [[p, *x[p], *u[p], g[p], *x_next[p]] for p in range(4)]
        msg.data = [float(index), 0.0, *x_next.ravel(), *np.ravel(samples)]
        node._on_request(msg)
        u = np.asarray(node._answered[index][1:]).reshape(4, 3)
        x = x_next
    wall = time.perf_counter() - t0
    growth = tracemalloc.take_snapshot().compare_to(first, "lineno") if first is not None else []
    tracemalloc.stop()
    return np.array(rows), growth, wall


def slope(rows: np.ndarray, column: int) -> float:
    """Fitted growth of ``column`` per request, from the second report on (past start-up)."""
    late = rows[1:]
    return float(np.polyfit(late[:, 0], late[:, column], 1)[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=2000)
    parser.add_argument("--every", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-save", action="store_true",
                        help="do not save after every request (the graph's server saves)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="policy_memory_"))
    save = "''" if args.no_save else str(folder / "bank.npz")
    rclpy.init(args=["--ros-args", "-p", f"save_path:={save}", "-p", "resume:=false"])
    node = PolicyServerNode()
    rss_rows, _, wall = feed(node, args.requests, args.every, args.seed, trace=False)
    version = node.bank.version
    node.destroy_node()
    node = PolicyServerNode()  # resume is off: a fresh bank
    heap_rows, growth, _ = feed(node, args.requests, args.every, args.seed, trace=True)
    node.destroy_node()
    rclpy.shutdown()
    print(f"{'requests':>8} {'RSS MiB':>8} {'heap MiB':>9}")
    for (index, _, rss), (_, heap, _) in zip(rss_rows, heap_rows, strict=True):
        print(f"{index:8.0f} {rss:8.1f} {heap:9.2f}")
    print(f"heap growth from request {args.every} to {args.requests}, by allocation site:")
    for stat in growth[:8]:
        frame = stat.traceback[0]
        print(f"  {stat.size_diff / 1024:9.1f} KiB in {stat.count_diff:6d} blocks  "
              f"{Path(frame.filename).name}:{frame.lineno}")
    print(f"RSS {slope(rss_rows, 2) * 1000:.2f} MiB per 1000 requests, traced heap "
          f"{slope(heap_rows, 1) * 1024:.2f} KiB per request; policy version {version}; "
          f"{args.requests} requests in {wall:.0f} s ({'no saving' if args.no_save else 'saving each'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
