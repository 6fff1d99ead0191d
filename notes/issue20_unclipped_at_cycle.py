"""Issue 20 follow-up: how many samples the unclipped fit keeps where the calibrated preset ends in a cycle.

For each of systems 0-119 (benchmarks/pice_lqr.py) whose calibrated training ends in a cycle,
the number of samples whose next action pi(x') the box leaves unclipped under the cycle's chosen
member (the mask ``saturated_fit: at_cycle`` fits on; it switches only where >= 30 are unclipped).
The chosen member H_k is rebuilt by training k iterations without the cycle rule and final check
(the iterates up to a cycle do not depend on either). Run: .venv/bin/python notes/issue20_unclipped_at_cycle.py
"""

import dataclasses

from pice_tuner.config import load_tuner_config
from pice_tuner.lq_check import make_system
from pice_tuner.offline import train_offline
from pice_tuner.solvers import make_policy

CALIBRATED = load_tuner_config(preset="calibrated").pice_config()
MARGIN = 1e-6 * 2.0  # SATURATION_MARGIN times the box's width

for index in range(120):
    system = make_system(index)
    config = dataclasses.replace(CALIBRATED, r_a_diag=system.config.r_a_diag)
    result = train_offline(system.samples, config=config)
    if not result.cycle:
        continue
    best = min(result.cycle, key=lambda k: result.estimated_costs[k])
    member = train_offline(system.samples, config=dataclasses.replace(
        config, max_offline_iterations=best, cycle_rule="none", final_check="none")).H
    u_next = make_policy(member, config).batch(system.samples.x_next)
    unclipped = int(((u_next > -1.0 + MARGIN) & (u_next < 1.0 - MARGIN)).all(axis=1).sum())
    print(f"#{index:03d} n {len(system.samples):3d} iterations {result.iterations:2d} "
          f"cycle {result.cycle} chosen {best} unclipped {unclipped:3d}/{len(system.samples)} "
          f"cost {system.closed_loop_cost(result.policy.batch) / system.optimal_cost:.3f}x")
