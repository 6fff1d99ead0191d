"""Issue 7: the seeds' experiments at CI budgets (``--quick``): outputs, consistency, workers, Ray.

The quick budget (3 updates per trial, data sets of a few samples) says nothing
about PICE; these tests check the machinery: the report and CSVs are written
with the expected columns, the numbers agree with each other and with the
caps, failed trials are rows with their error, and the results are the same
in one process, in two worker processes and on a local Ray instance.

The runs start from ``knee_fsm_ic.factory.REFERENCE_IMPEDANCE`` (``initial="default"``):
random feasible draws are the seed's protocol, but how many candidates a
feasible one takes depends on the plant, and CI needs trials that run.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from knee_fsm_ic.impedance import PHASE_NAMES
from kneesim.experiments.runner import LocalBackend, run_task, trial_seed
from kneesim.experiments.suite import QUICK, run_experiment
from pice_tuner.update_loop import END_REASONS

from kneesim import cli


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def data_size_one_worker(quick_all) -> Path:
    """``all --quick``'s offline-data-size run: one worker, trials 1, seed 0, seed preset."""
    return quick_all[0] / "results" / "seed" / "offline-data-size"


def _table_rows(report: str) -> int:
    """Rows of the report's trials table."""
    section = report.split("## Trials", 1)[1].split("\n\n")[1]
    return len(section.splitlines()) - 2


def test_trial_seed_depends_on_experiment_seed_and_index_only():
    assert trial_seed(0, 1) == trial_seed(0, 1)
    assert len({trial_seed(s, i) for s in range(3) for i in range(5)}) == 15
    assert all(0 <= trial_seed(7, i) < 2**31 for i in range(20))


def _boom(spec):
    raise RuntimeError(f"trial {spec['i']} broke")


def _square(spec):
    return {"row": {"y": spec["i"] ** 2}}


def test_failed_task_is_a_row_and_order_is_kept():
    tasks = [(_square, {"i": 0}), (_boom, {"i": 1}), (_square, {"i": 2})]
    results = LocalBackend(2).map(tasks)
    assert [r.get("row", {}).get("y") for r in results] == [0, None, 4]
    assert results[1]["error"] == "RuntimeError: trial 1 broke"
    assert all(r["wall_s"] >= 0 for r in results)
    assert run_task(_boom, {"i": 5})["error"] == "RuntimeError: trial 5 broke"


def test_offline_convergence_via_cli(quick_all):
    """From ``kneesim experiment all --quick``'s run of it (the command line, trials 1, seed 0)."""
    out = quick_all[0] / "results" / "seed" / "offline-convergence"
    rows = read_csv(out / "trials.csv")
    assert list(rows[0]) == ["trial", "seed", "phase", "samples", "iterations", "converged",
                             "final_distance", "error"]
    assert [r["phase"] for r in rows] == list(PHASE_NAMES)
    iterations = read_csv(out / "iterations.csv")
    for r in rows:
        assert r["error"] == ""
        n = int(r["iterations"])
        distances = [float(i["distance"]) for i in iterations if i["phase"] == r["phase"]]
        assert len(distances) == n and 1 <= n <= 50
        assert float(r["final_distance"]) == distances[-1]
        assert (r["converged"] == "1") == (distances[-1] <= 1e-4)
    solvers = read_csv(out / "solvers.csv")
    assert [(r["phase"], r["solver"]) for r in solvers] == [
        (p, s) for p in PHASE_NAMES for s in ("paper schedule", "seed preset", "calibrated preset")]
    for r in solvers:
        assert 1 <= int(r["iterations"]) <= 50 and int(r["cycle"]) >= 0
        assert r["model_cost_ratio"] == "" or float(r["model_cost_ratio"]) >= 1.0 - 1e-6
    report = (out / "report.md").read_text()
    assert "## The seed beside ours" in report and "| offline policy iterations to converge | 6 |" in report
    assert "calibrated preset: median" in report and "fitted to each phase's data" in report
    assert _table_rows(report) == len(rows)
    assert (out / "fig4a_offline_convergence.png").stat().st_size > 0


def test_data_size_frozen_policies_are_consistent(data_size_one_worker):
    out = data_size_one_worker
    rows = read_csv(out / "trials.csv")
    assert [int(r["samples"]) for r in rows] == list(QUICK.data_sizes)
    updates = read_csv(out / "updates.csv")
    for r in rows:
        assert r["error"] == ""
        assert 0 <= int(r["phases_succeeded"]) <= 4
        assert 1 <= int(r["n_updates"]) <= QUICK.max_updates
        # Frozen: no policy update and no learning, ever.
        assert int(r["n_phases_updated"]) == 0 and r["phases_updated"] == ""
        mine = [u for u in updates if u["samples"] == r["samples"] and u["seed"] == r["seed"]]
        assert len(mine) == int(r["n_updates"])
        assert int(r["resets"]) == sum(int(u["reset"]) for u in mine)
        assert all(u[f"learning_{p}"] == "0" and u[f"policy_update_{p}"] == "0"
                   for u in mine for p in PHASE_NAMES)
    assert (out / "fig4b_data_size.png").exists()


def test_two_workers_give_identical_csvs(tmp_path, data_size_one_worker):
    run_experiment("offline-data-size", tmp_path, trials=1, workers=2, seed=0, quick=True, initial="default")
    for name in ("trials.csv", "updates.csv"):
        assert (tmp_path / name).read_text() == (data_size_one_worker / name).read_text()


def test_ray_local_instance_gives_identical_csvs(tmp_path, data_size_one_worker):
    run_experiment("offline-data-size", tmp_path, trials=1, workers=2, seed=0, quick=True, initial="default",
                   ray="local")
    for name in ("trials.csv", "updates.csv"):
        assert (tmp_path / name).read_text() == (data_size_one_worker / name).read_text()


def test_online_vs_pretrained_table_and_failed_rows(quick_all):
    """From ``kneesim experiment all --quick``'s run of it (trials 1, seed 0, seed preset)."""
    docs, _ = quick_all
    out = docs / "results" / "seed" / "online-vs-pretrained"
    comparisons = json.loads((docs / "results" / "summary.json").read_text())[
        "experiments"]["online-vs-pretrained"]["seed"]["comparisons"]
    rows = read_csv(out / "trials.csv")
    # One AB1 block and one TF1 block, each run twice.
    assert [(r["block"], r["subject"], r["condition"]) for r in rows] == [
        ("B1", "AB1", "pretrained"), ("B1", "AB1", "random"),
        ("B2", "TF1", "pretrained"), ("B2", "TF1", "random")]
    updates = read_csv(out / "updates.csv")
    for r in rows:
        if r["error"]:
            # A failed trial keeps its identity and leaves its measurements empty.
            assert r["n_updates"] == "" and r["success"] == ""
            continue
        n = int(r["n_updates"])
        assert 1 <= n <= QUICK.max_updates
        assert 0 <= int(r["n_phases_updated"]) <= 4
        updated = [i + 1 for i, p in enumerate(PHASE_NAMES) if int(r[f"policy_updates_{p}"]) > 0]
        assert r["phases_updated"] == ",".join(map(str, updated))
        assert r["success"] in ("0", "1")
        mine = [u for u in updates if u["block"] == r["block"] and u["condition"] == r["condition"]]
        assert len(mine) == n
        # Every trial says why it ended (issue 23), and its last update says so too where the
        # loop ended it (a fall or the time guard end between updates).
        assert r["end_reason"] in END_REASONS and r["end_message"]
        assert (r["end_reason"] == "success") == (r["success"] == "1")
        assert [u["end_reason"] for u in mine[:-1]] == [""] * (n - 1)
        if r["end_reason"] in ("success", "cap", "infeasible"):
            assert mine[-1]["end_reason"] == r["end_reason"]
    report = (out / "report.md").read_text()
    matched = sum(c["matched"] for c in comparisons)
    assert f"{matched} of {len(comparisons)} points match" in report
    assert "38 mean (28-43)" in report and _table_rows(report) == len(rows)
    assert all((out / f).exists() for f in ("fig5_profiles.png", "fig6_errors.png", "fig7_impedance.png"))


def test_robustness_rows_and_events(quick_all):
    """From ``kneesim experiment all --quick``'s run of it (trials 1, seed 0, seed preset)."""
    out = quick_all[0] / "results" / "seed" / "robustness"
    rows = read_csv(out / "trials.csv")
    assert [r["condition"] for r in rows] == ["AB2 treadmill (validation)", "AB2 level_ground", "TF2 treadmill"]
    updates = read_csv(out / "updates.csv")
    for r in rows:
        if r["error"]:
            continue
        mine = [u for u in updates if u["condition"] == r["condition"]]
        assert len(mine) == int(r["n_updates"]) <= QUICK.max_updates
        for p in PHASE_NAMES:
            assert int(r[f"policy_updates_{p}"]) == sum(int(u[f"policy_update_{p}"]) for u in mine)
    assert "## What matched and what did not" in (out / "report.md").read_text()


def test_population_takes_a_folder_of_subjects(tmp_path):
    """Issue 23: a folder of sampled subjects, both tasks, both starts, each trial with its end."""
    from gait_sim.population import sample_subjects, write_subjects

    folder = tmp_path / "subjects"
    write_subjects(sample_subjects(1, 4, "tf"), folder)
    assert cli.main(["experiment", "population", "--quick", "--initial", "default", "--subjects", str(folder),
                     "--out", str(tmp_path / "out")]) == 0
    rows = read_csv(tmp_path / "out" / "trials.csv")
    assert [(r["subject"], r["kind"], r["task"], r["start"], r["condition"]) for r in rows] == [
        ("TFs4n000", "TF", task, start, condition) for task in ("treadmill", "level_ground")
        for start in ("default", "subject") for condition in ("pretrained", "random")]
    for r in rows:
        if r["error"]:  # TF1's quick level-ground collection from the default: every update a safety reset
            assert (r["task"], r["condition"]) == ("level_ground", "pretrained")
            assert "collection trials gave" in r["error"]
            continue
        assert r["end_reason"] in END_REASONS
        assert 1 <= int(r["n_updates"]) <= QUICK.max_updates
        assert (r["end_reason"] == "infeasible") == (r["end_message"].startswith("the initial impedance"))
    # Pre-trained and random trials of one start walk the same first window (same start, same plant seed).
    ran = [(a, b) for a, b in zip(rows[::2], rows[1::2], strict=True) if not a["error"]]
    assert len(ran) >= 2
    for pretrained, random in ran:
        assert [pretrained[f"first_P_deg_{n}"] for n in PHASE_NAMES] == [random[f"first_P_deg_{n}"]
                                                                         for n in PHASE_NAMES]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "TF subjects, subject start, pretrained policies: success within 3 updates" in report
    assert "TF subjects: pre-trained needs fewer updates than random" in report
    assert "pre-training on TF1 treadmill" in report and "pre-training on AB1" not in report
    # The seed's experiments keep the seed's subjects; an empty folder is refused before any trial.
    with pytest.raises(ValueError, match="--subjects is for the population experiment"):
        run_experiment("robustness", tmp_path / "r", quick=True, subjects=str(folder))
    (tmp_path / "empty").mkdir()
    assert cli.main(["experiment", "population", "--subjects", str(tmp_path / "empty"),
                     "--out", str(tmp_path / "e")]) == 2


def test_drl_compare_quick(tmp_path):
    run_experiment("drl-compare", tmp_path, trials=1, seed=0, quick=True)
    rows = read_csv(tmp_path / "trials.csv")
    assert [r["agent"] for r in rows] == ["ppo", "ppo-cma"]
    for r in rows:
        assert r["error"] == ""
        assert int(r["env_steps"]) >= QUICK.drl_steps
        # Tables V-VII of the trained agent's evaluation episodes.
        assert 0.005 <= float(r["duration_mean_s"]) <= 10.0 and float(r["reward_mean"]) > 0.0
        assert 0.0 < float(r["angle_sum_deg"]) < 6 * 180.0 and float(r["actuator_sum_nm"]) > 0.0
    curves = read_csv(tmp_path / "iterations.csv")
    assert {c["agent"] for c in curves} == {"ppo", "ppo-cma"}
    assert (tmp_path / "drl_learning_curves.png").exists()
    # Fig. 5's data: per agent, the six joints in the same gait-phase bins, angles within the joints' ranges.
    kinematics = read_csv(tmp_path / "kinematics.csv")
    for agent in ("ppo", "ppo-cma"):
        mine = [k for k in kinematics if k["agent"] == agent]
        bins = {k["percent"] for k in mine}
        assert 0 < len(bins) <= 50 and len(mine) == 6 * len(bins)
        assert all(-100.0 < float(k["angle_deg"]) < 150.0 for k in mine)
    assert (tmp_path / "drl_kinematics.png").exists()


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown experiment"):
        run_experiment("nope", tmp_path)
    with pytest.raises(ValueError, match="trials must be >= 1"):
        run_experiment("robustness", tmp_path, trials=0)
    with pytest.raises(SystemExit):
        cli.main(["experiment", "nope"])
    bad = tmp_path / "targets.yaml"
    bad.write_text("tasks: {treadmill: {peak_angle_deg: [1, 2]}}\n")
    assert cli.main(["experiment", "robustness", "--targets", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
