"""CMA-ES over a person's gains, one process, checkpointed every generation.

The search loop both persons' fits share (``fit_reactive_person.py``, ``fit_reflex_person.py``):
each candidate ``x`` (relative changes, shape ``(n,)``) is turned into gains by the caller's
``gains_from(x, base)`` and scored by ``evaluate(gains)``, which returns the cost (lower is
better) and the per-case walks. The best gains so far go to ``out`` (JSON) whenever they
improve; the optimiser and the best go to ``out.with_suffix(".pkl")`` after each generation, so a
search stopped at any time resumes where it was when run again with the same ``out``.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cma
import numpy as np


def search(evaluate: Callable[[Any], tuple[float, list[dict[str, float]]]],
           gains_from: Callable[[np.ndarray, Any], Any], base: Any, n: int, out: Path, *,
           sigma: float, popsize: int, seed: int, record: dict[str, Any],
           summary: Callable[[list[dict[str, float]]], str]) -> dict[str, Any]:
    """Run (or resume) the search until CMA-ES stops; return the best record.

    ``record`` (the cases, the seconds per walk, ...) is stored with every best, and
    ``summary(walks)`` is printed with each generation's line.
    """
    state_path = out.with_suffix(".pkl")
    if state_path.exists():
        es, best = pickle.loads(state_path.read_bytes())
        print(f"resumed at generation {es.countiter}, best cost {best['cost']:.4f}", flush=True)
    else:
        es = cma.CMAEvolutionStrategy(np.zeros(n), sigma, {"popsize": popsize, "seed": seed, "verbose": -9})
        score, walks = evaluate(base)
        best = {"cost": score, "walks": walks, "gains": dataclasses.asdict(base), "x": [0.0] * n,
                "generation": 0, **record}
        print(f"start: cost {score:.4f} {summary(walks)}", flush=True)
    while not es.stop():
        started = time.time()
        xs = es.ask()
        scores = []
        for x in xs:
            gains = gains_from(np.asarray(x), base)
            score, walks = evaluate(gains)
            scores.append(score)
            if score < best["cost"]:
                best = {"cost": score, "walks": walks, "gains": dataclasses.asdict(gains),
                        "x": [*map(float, x)], "generation": es.countiter + 1, **record,
                        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
                out.write_text(json.dumps(best, indent=1))
        es.tell(xs, scores)
        state_path.write_bytes(pickle.dumps((es, best)))
        print(f"gen {es.countiter}: min {min(scores):.4f} median {np.median(scores):.4f} "
              f"best {best['cost']:.4f} {summary(best['walks'])} ({time.time() - started:.0f} s)", flush=True)
    return best
