"""The experiments ``kneesim experiment`` runs, by name, with a line each for ``--help``.

A module of its own, with no imports, so that the command line can offer the names without
importing :mod:`kneesim.experiments.suite` (which loads the plant, the controllers and the
tuner). The suite registers one function per name (:data:`kneesim.experiments.suite.EXPERIMENTS`);
a test checks that the two name the same experiments.
"""

SUMMARIES: dict[str, str] = {
    "offline-convergence": "seed Fig. 4a: offline convergence",
    "offline-data-size": "seed Fig. 4b: phases succeeding vs data size",
    "online-vs-pretrained": "seed Table I, Figs. 5-7",
    "robustness": "seed Fig. 8: AB2 level ground, TF2 treadmill",
    "subject-matrix": "beyond the seed: Table I on every subject and task",
    "drl-compare": "thesis Tables V-VII: PPO+IL vs PPO-CMA+IL",
    "population": "issue 23: tuning success over a folder of subjects",
}
# What ``all`` runs: the seed's experiments 1-4 and the matrix beyond them (the DRL comparison,
# hours of training, runs on its own).
SEED_EXPERIMENTS = ("offline-convergence", "offline-data-size", "online-vs-pretrained", "robustness",
                    "subject-matrix")
