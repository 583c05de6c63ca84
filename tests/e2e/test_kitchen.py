"""The MuJoCo kitchen: simulator slots, demonstrator replay, rollouts, the data command, the smoke suite."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def harness(*args, cwd, **env):
    base = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(cwd), "MPLBACKEND": "Agg",
            "HARNESS_DATA_DIR": str(cwd / "data")}
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], cwd=cwd, env={**base, **env},
                          capture_output=True, text=True, timeout=900, check=False)


def test_mujoco_is_imported_only_when_a_simulator_is_made():
    code = ("import sys, envs, methods, harness.cli\n"
            "from harness.registry import ENVS\n"
            "env = ENVS.get('kitchen-v0')()\n"
            "assert env.obs_shape == (2, 30) and env.action_dim == 9\n"
            "assert 'mujoco' not in sys.modules and 'gymnasium_robotics' not in sys.modules\n"
            "from envs.kitchen.sim import KitchenSim\n"
            "KitchenSim()\n"
            "assert 'mujoco' in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr[-2000:]


def test_slots_behave_exactly_like_separate_envs():
    from envs.kitchen.sim import KitchenSim

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (3, 25, 9))
    separate = []
    for i in range(3):
        sim = KitchenSim()
        states = [sim.reset(50 + i)] + [sim.step(a) for a in actions[i]]
        separate.append(np.array(states))
    batch = KitchenSim(slots=3)
    together = [[batch.reset(50 + i, slot=i)] for i in range(3)]
    for k in range(25):
        for i in range(3):
            together[i].append(batch.step(actions[i, k], slot=i))
    for i in range(3):
        np.testing.assert_array_equal(np.array(together[i]), separate[i])


def test_demonstrations_replay_to_the_same_task_sequence():
    from envs.kitchen.dataset import attempt
    from envs.kitchen.sim import KitchenSim

    sim = KitchenSim()
    # attempts 0, 1 of seed 7 fail (kettle)
    done = [r for r in (attempt(7, i) for i in range(2, 5)) if r["ok"]]
    assert len(done) >= 2
    for r in done:
        assert len(r["completions"]) == 4 and tuple(t for t, _ in r["completions"]) == r["sequence"]
        states = [sim.reset(r["reset_seed"])]
        for a in r["actions"]:
            states.append(sim.step(a))
        assert sim.completions == r["completions"]
        np.testing.assert_array_equal(np.array(states[:-1]), r["states"])
        assert np.abs(r["actions"]).max() <= 1.0


def test_dart_demonstrations_record_the_clean_action_not_the_executed_one():
    """With DART noise the recorded actions no longer replay to the recorded states (what was executed
    was perturbed), yet every recorded state is one the perturbed run really visited, and the expert
    still completes its tasks from the drifted states."""
    from envs.kitchen.dataset import attempt
    from envs.kitchen.sim import KitchenSim

    clean = attempt(7, 2)
    noisy = [r for r in (attempt(7, i, dart=0.05) for i in range(2, 8)) if r["ok"]]
    assert noisy and clean["ok"]
    r = noisy[0]
    assert tuple(t for t, _ in r["completions"]) == r["sequence"]
    if r["index"] == clean["index"]:
        assert not np.array_equal(r["states"][:50], clean["states"][:50])
    sim = KitchenSim()
    states = [sim.reset(r["reset_seed"])]
    for a in r["actions"][:60]:
        states.append(sim.step(a))
    replayed = np.array(states[:-1])
    assert np.abs(replayed - r["states"][:60]).max() > 1e-3  # the labels are not what drove the arm
    np.testing.assert_array_equal(replayed[0], r["states"][0])
    assert np.abs(r["actions"]).max() <= 1.0


def test_attempts_are_deterministic_and_differ_between_indices():
    from envs.kitchen.dataset import attempt

    a, b, c = attempt(3, 0), attempt(3, 0), attempt(3, 1)
    np.testing.assert_array_equal(a["actions"], b["actions"])
    assert a["sequence"] == b["sequence"] and a["reset_seed"] != c["reset_seed"]


def test_rollouts_meet_fixed_initial_conditions_and_record_completions():
    from envs.kitchen.rollout import ROLLOUT_SEED_BASE, rollout
    from envs.kitchen.sim import KitchenSim

    zero = lambda obs, k: np.zeros((len(obs), 9))
    r1, r2 = rollout(zero, 3, steps=20), rollout(zero, 3, steps=20)
    np.testing.assert_array_equal(r1.states, r2.states)
    assert r1.states.shape == (3, 21, 30) and r1.actions.shape == (3, 20, 9)
    np.testing.assert_array_equal(r1.states[1, 0], KitchenSim().reset(ROLLOUT_SEED_BASE + 1))
    assert r1.completions == [[], [], []]
    procs = rollout(zero, 3, steps=20, workers=2)
    np.testing.assert_array_equal(procs.states, r1.states)


def test_data_command_builds_verifies_and_refuses_a_damaged_file(tmp_path):
    first = harness("data", "kitchen", "--demos", "2", "--json", "--workers", "2", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    s = json.loads(first.stdout)
    assert s["demos"] == 2 and s["built_now"] and s["attempts"] >= 2 and s["distinct_sequences"] >= 1
    assert set(s) >= {"first_task_shares", "steps_per_task", "episode_length", "fingerprint"}
    assert Path(s["card"]).is_file()
    again = harness("data", "kitchen", "--demos", "2", cwd=tmp_path)
    assert again.returncode == 0 and again.stdout.startswith("verified cached dataset"), again.stdout
    npz = tmp_path / "data" / "kitchen-scripted-n2-s0" / "demos.npz"
    npz.write_bytes(npz.read_bytes()[:1000])
    bad = harness("data", "kitchen", "--demos", "2", cwd=tmp_path)
    assert bad.returncode == 2 and str(npz) in bad.stderr and "truncated or edited" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_data_command_imports_real_layouts(tmp_path):
    from tests.kitchen_files import write_d4rl

    src = write_d4rl(tmp_path / "kitchen-complete.hdf5")
    r = harness("data", "kitchen", "--import", str(src), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout)
    assert s["name"] == "kitchen-imported" and s["demos"] == 2 and s["source"].startswith("imported d4rl")
    missing = harness("data", "kitchen", "--import", str(tmp_path / "nope.hdf5"), cwd=tmp_path)
    assert missing.returncode == 2 and "nope.hdf5" in missing.stderr


@pytest.mark.slow
@pytest.mark.ci  # 4 minutes: CI runs it after the default suite
def test_kitchen_smoke_suites_run_score_and_report(tmp_path, monkeypatch):
    run = harness("run", "--suite", "kitchen", "--budget", "smoke", "--workers", "2", cwd=tmp_path,
                  HARNESS_KITCHEN_DEMOS="3")
    assert run.returncode == 0, run.stderr[-3000:]
    assert "18 finished, 0 failed" in run.stdout
    cfg = harness("run", "--suite", "kitchen-cfg", "--budget", "smoke", "--workers", "2", cwd=tmp_path,
                  HARNESS_KITCHEN_DEMOS="3")
    assert cfg.returncode == 0, cfg.stderr[-3000:]
    assert "4 finished, 0 failed" in cfg.stdout
    dart = harness("run", "--suite", "kitchen-dart", "--budget", "smoke", "--workers", "2", cwd=tmp_path,
                   HARNESS_KITCHEN_DEMOS="3")
    assert dart.returncode == 0, dart.stderr[-3000:]
    assert "3 finished, 0 failed" in dart.stdout
    # at smoke both sides are small, so every state W is already exact; forced, rescoring recomputes it from
    # the stored rollouts, two runs at once in worker processes (the values are checked below against a direct
    # exact solve)
    again = harness("rescore", "--suite", "kitchen-dart", cwd=tmp_path, HARNESS_KITCHEN_DEMOS="3")
    assert "0 runs rescored, 3 already exact" in again.stdout
    rescore = harness("rescore", "--suite", "kitchen-dart", "--force", "--workers", "2", cwd=tmp_path,
                      HARNESS_KITCHEN_DEMOS="3")
    assert rescore.returncode == 0, rescore.stderr[-3000:]
    assert "3 runs rescored" in rescore.stdout
    # the cost-against-quality samplers evaluate the models the kitchen suite stored, timed at batch 1
    cost = harness("run", "--suite", "kitchen-cost", "--budget", "smoke", "--methods", "mse,diffusion_bc",
                   "--workers", "2", cwd=tmp_path, HARNESS_KITCHEN_DEMOS="3")
    assert cost.returncode == 0, cost.stderr[-3000:]
    # mse, and diffusion_bc sampled 6 ways (T = 10, 20, 50; DDIM 5, 10, 20)
    assert ("2 of 2 trainings loaded from finished runs" in cost.stdout
            and "7 finished, 0 failed" in cost.stdout)
    from harness.tracking import Tracker

    runs = Tracker("sqlite:///" + str(tmp_path / "results" / "mlflow.db")).runs("kitchen")
    cells = {(r.tags["method"], r.tags["arch"]) for r in runs}
    assert len(cells) == 18 and ("ebm_dfo", "mlp_sieve") in cells and ("diffusion_kde", "basic_mlp") in cells
    assert ("mse", "basic_mlp") not in cells and ("ebm_dfo", "transformer") not in cells
    for r in runs:
        assert r.tags["dataset"] == "kitchen-scripted-n3-s0" and r.tags["dataset_fingerprint"]
        assert 0 <= r.metrics["tasks_mean"] <= 7 and r.metrics["eval/env_seconds"] > 0
        assert r.metrics["state_wasserstein"] > 0 and 0 <= r.metrics["coverage"] <= 1
        assert 0 <= r.metrics["tasks_wasserstein"] <= 7 and r.metrics["density"] >= 0
        # the open-loop diagnosis on held-out windows, and the rollouts' own actions
        assert r.metrics["openloop/mean_abs"] > 0 and r.metrics["openloop/demo_mean_abs"] > 0
        assert 0 <= r.metrics["rollout/at_bounds"] <= 1 and r.metrics["rollout/mean_abs_action"] > 0
    art = tmp_path / "results" / "artifacts" / "kitchen"
    log = json.loads(next(art.rglob("rollouts.json")).read_text())
    assert len(log["rollouts"]) == 4 and log["rollouts"][0]["seed"] == 1_000_000
    with np.load(next(art.rglob("rollouts.npz"))) as z:
        assert z["states"].shape == (4, 281, 30) and z["actions"].shape == (4, 280, 9)
    rep = harness("report", cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr[-3000:]
    out = tmp_path / "reports" / "kitchen" / "smoke"
    main = (out / "kitchen_main.md").read_text()
    for text in ("basic_mlp", "diffusion_kde (kde_samples=2)", "State W", "Coverage",
                 "demonstrations sub-sampled", "Levenshtein",
                 "ebm_dfo ran with counter_examples=4, inference_samples=32"):
        assert text in main, text
    assert main.index("| basic_mlp |") < main.index("| mlp_sieve |") < main.index("| transformer |")
    assert "Tasks>=5" in (out / "kitchen_tasks.md").read_text()
    assert "4 tasks" in (out / "kitchen_time_wasserstein.md").read_text()
    paper = (out / "kitchen_paper.md").read_text()
    assert "| transformer | diffusion_x | Tasks>=4 | 0.880 |" in paper  # the paper's value, labelled
    for fig in ("kitchen_time_to_complete", "kitchen_action_samples"):
        assert (out / f"{fig}.png").stat().st_size > 10_000 and (out / f"{fig}.pdf").is_file()
    cfg_table = (tmp_path / "reports" / "kitchen-cfg" / "smoke" / "kitchen_cfg.md").read_text()
    assert all(f"| {w} |" in cfg_table for w in ("0", "1", "4", "8")) and "| demonstrations |" in cfg_table
    assert ("| 8 | Tasks>=4 | 0.080 |"
            in (tmp_path / "reports" / "kitchen-cfg" / "smoke" / "kitchen_cfg_paper.md").read_text())
    assert "| transformer | diffusion_x | Tasks W (counts) |" in paper and "Tasks W (counts)" in main
    # at smoke mse evaluates half-way: its learning curves (kitchen-cfg's runs have none: no figure there)
    curves = out / "kitchen_learning_curves"
    assert curves.with_suffix(".png").stat().st_size > 10_000 and curves.with_suffix(".pdf").is_file()
    assert not (tmp_path / "reports" / "kitchen-cfg" / "smoke" / "kitchen_learning_curves.png").exists()
    mse = next(r for r in runs if r.tags["method"] == "mse")
    half = Tracker("sqlite:///" + str(tmp_path / "results" / "mlflow.db")).curve(mse.run_id, "tasks_mean")
    assert [s for s, _ in half] == [4 * 64]  # step 4 of 8 at batch 64
    for r in runs:  # every kitchen training run logs its loss on the held-out validation demonstrations
        assert r.metrics["train/val_loss"] > 0
    dart_runs = Tracker("sqlite:///" + str(tmp_path / "results" / "mlflow.db")).runs("kitchen-dart")
    assert {r.tags["dataset"] for r in dart_runs} == {"kitchen-scripted-n3-s0-dart0.05"}
    from harness.metrics import wasserstein_points
    from harness.registry import ENVS

    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("HARNESS_KITCHEN_DEMOS", "3")
    demo_states = ENVS.get("kitchen-dart-v0")().load_data().states  # the set the runs built (cached)
    for r in dart_runs:
        assert r.metrics["state_wasserstein_exact"] == 1.0 and "rescored" in r.tags
        with np.load(next((art.parent / "kitchen-dart").rglob(f"{r.run_id}/artifacts/rollouts.npz"))) as z:
            exact = wasserstein_points(z["states"][:, :280].reshape(-1, 30), demo_states)
        assert r.metrics["state_wasserstein"] == pytest.approx(exact, rel=1e-9)
    assert (tmp_path / "reports" / "kitchen-dart" / "smoke" / "kitchen_main.md").is_file()
    index = (tmp_path / "reports" / "index.md").read_text()
    assert "Kitchen dataset card" in index and "Kitchen: time to complete 1-4 tasks" in index
    assert "Kitchen: learning curves" in index
    cost_table = (tmp_path / "reports" / "kitchen-cost" / "smoke" / "kitchen_cost_quality.md").read_text()
    for text in ("| mlp_sieve | diffusion_bc (steps=10) |", "| mlp_sieve | mse |", "ms per action",
                 "| mlp_sieve | diffusion_bc (scheme=ddim, steps=5) |"):
        assert text in cost_table, text
    assert ((tmp_path / "reports" / "kitchen-cost" / "smoke" / "kitchen_cost_quality.png").stat().st_size
            > 10_000)


@pytest.mark.slow
@pytest.mark.ci  # 5 minutes: CI runs it after the default suite
def test_the_diffusion_study_runs_and_reports_one_row_per_setting(tmp_path):
    run = harness("run", "--suite", "kitchen-ablate", "--budget", "smoke", "--workers", "2", cwd=tmp_path,
                  HARNESS_KITCHEN_DEMOS="3")
    assert run.returncode == 0, run.stderr[-3000:]
    assert "20 finished, 0 failed" in run.stdout  # the 3-seed rows run one seed at smoke
    rep = harness("report", "--suite", "kitchen-ablate", cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr[-3000:]
    out = tmp_path / "reports" / "kitchen-ablate" / "smoke"
    table = (out / "kitchen_ablation.md").read_text()
    for text in ("| diffusion_bc | paper |", "| diffusion_bc | action_scaling=none |",
                 "| diffusion_bc | beta_max=0.2 |", "| diffusion_bc | n_timesteps=100, schedule=cosine |",
                 "| diffusion_bc | ema_decay=0.999 |", "| diffusion_bc | epochs=2, max_steps=16 |",
                 "| diffusion_bc | action_scaling=minmax, schedule=cosine |",
                 "| mse | paper |", "| kmeans_residual | lr=0.001, lr_schedule=cosine |",
                 "open-loop mean abs(a)", "0.603"):
        assert text in table, text
    assert table.count("| diffusion_bc |") == 12 and table.count("| kmeans_residual |") == 4
    assert (out / "kitchen_ablation_curves.png").stat().st_size > 10_000


def test_task_orders_follow_the_human_first_task_shares():
    from collections import Counter

    from envs.kitchen.demonstrator import FIRST_TASK, ORDER_WEIGHTS, TASK_ORDERS, sample_sequence

    assert len(set(TASK_ORDERS)) == len(TASK_ORDERS) == 25
    # roughly equal
    assert abs(ORDER_WEIGHTS.sum() - 1) < 1e-12 and ORDER_WEIGHTS.max() / ORDER_WEIGHTS.min() < 1.3
    rng = np.random.default_rng(0)
    seqs = [sample_sequence(rng) for _ in range(4000)]
    first = Counter(s[0] for s in seqs)
    for task, share in FIRST_TASK.items():
        assert abs(first[task] / len(seqs) - share) < 0.025, task
    assert all(len(set(s)) == 4 for s in seqs)
    assert all("hinge cabinet" not in s[:3] for s in seqs)  # the open hinge door blocks the upper cabinets
    assert set(seqs) == set(TASK_ORDERS)
    assert 0.025 < min(Counter(seqs).values()) / len(seqs) and max(Counter(seqs).values()) / len(seqs) < 0.055
    # the default set's attempts (seed 0, attempts 0..565 draw their order first): 58/32/10 within 3 points
    drawn = Counter(sample_sequence(np.random.default_rng([0, i]))[0] for i in range(566))
    for task, share in FIRST_TASK.items():
        assert abs(drawn[task] / 566 - share) < 0.03, (task, drawn[task] / 566)


@pytest.mark.slow
def test_the_default_set_has_25_orders_of_roughly_equal_share(tmp_path):
    """The 566-demonstration default (about 3 minutes on 2 cores): 25 orders, first tasks 58/32/10 within 3
    points."""
    from collections import Counter

    from envs.kitchen import dataset as kd
    from envs.kitchen.demonstrator import FIRST_TASK

    data, built = kd.scripted(root=tmp_path, workers=2)
    assert built and len(data.lengths) == kd.DEFAULT_DEMOS
    orders = Counter(data.task_sequences())
    assert len(orders) == 25
    assert all(0.015 < c / kd.DEFAULT_DEMOS < 0.07 for c in orders.values()), orders
    first = Counter(o[0] for o in data.task_sequences())
    for task, share in FIRST_TASK.items():
        assert abs(first[task] / kd.DEFAULT_DEMOS - share) < 0.03, (task, first[task])
