import dataclasses

import pytest

from harness.protocol import ProtocolError, expand
from harness.registry import SUITES
from harness.specs import Budget, Changes, GridEntry, Suite


def test_grid_times_seeds():
    suite = SUITES.get("claw")
    jobs = expand(suite, "quick")
    n_cells = sum(len(g.archs) * len(g.samplers) for g in suite.grid)
    assert len(jobs) == n_cells * 3
    assert {j.seed for j in jobs} == {0, 1, 2}


def test_selection_by_method_arch_and_seeds():
    jobs = expand(SUITES.get("claw"), "quick", methods=["mse"], archs=["mlp_sieve"], seeds=2)
    assert [(j.method, j.arch, j.seed) for j in jobs] == [("mse", "mlp_sieve", 0), ("mse", "mlp_sieve", 1)]


def test_unknown_method_for_the_suite_names_the_valid_ones():
    with pytest.raises(ProtocolError, match=r"unknown method 'diffusion_bcc' for suite claw \(did you mean "
                                            r"'diffusion_bc'\?\); valid methods: mse, mean_var, "):
        expand(SUITES.get("claw"), "quick", methods=["diffusion_bcc"])


def test_unknown_arch_and_bad_seeds():
    with pytest.raises(ProtocolError, match="valid architectures: basic_mlp, mlp_sieve$"):
        expand(SUITES.get("claw"), "quick", archs=["resnet"])
    with pytest.raises(ProtocolError, match="at least 1"):
        expand(SUITES.get("claw"), "quick", seeds=-1)


def test_every_job_carries_its_resolved_config():
    job = expand(SUITES.get("claw"), "paper", methods=["diffusion_bc"])[0]
    cfg = job.resolved()
    assert cfg["method_config"] == {"n_timesteps": 50, "schedule": "linear", "beta_min": 1e-4,
                                    "beta_max": 0.02, "prediction": "epsilon", "sieve_block": "batchnorm",
                                    "t_encoder": "sin_mlp", "tf_head_dim": 0, "tf_norm": "layer_pre",
                                    "tf_readout": "all", "action_scaling": "zscore", "ema_decay": 0.0}
    assert cfg["budget"]["batch_size"] == 32


def test_budget_overrides_apply_to_one_budget_and_are_recorded():
    suite = SUITES.get("claw")
    quick = {j.method: j
             for j in expand(suite, "quick", methods=["ebm_dfo", "diffusion_kde", "mse"], seeds=1)}
    paper = {j.method: j for j in expand(suite, "paper", methods=["ebm_dfo", "mse"], seeds=1)}
    assert quick["ebm_dfo"].method_config["counter_examples"] == 16
    assert quick["ebm_dfo"].budget_config["max_steps"] == 300
    assert paper["ebm_dfo"].method_config["counter_examples"] == 256  # the paper's default
    assert paper["ebm_dfo"].budget_config["max_steps"] == 0
    assert quick["mse"].budget_config["max_steps"] == 0
    assert quick["diffusion_kde"].budget_config["n_eval"] == 30
    assert (quick["mse"].budget_config["epochs"], quick["diffusion_kde"].budget_config["lr"]) == (5, 1e-3)
    assert paper["mse"].budget_config["epochs"] == 100


def test_sampling_variants_share_a_training_key_and_other_methods_do_not():
    from harness.job import train_key

    jobs = expand(SUITES.get("claw"), "quick", archs=["mlp_sieve"], seeds=1)
    keys = {}
    for j in jobs:
        keys.setdefault(train_key(j), []).append((j.method, dict(j.sampler)))
    diffusion = next(v for v in keys.values() if ("diffusion_bc", {}) in v)
    # the paper's sampler and DDIM, Diffusion-X's two M and Diffusion-KDE: one training
    assert sorted(m for m, _ in diffusion) == ["diffusion_bc", "diffusion_bc", "diffusion_kde", "diffusion_x",
                                               "diffusion_x"]
    cfg = next(v for v in keys.values() if v[0][0] == "diffusion_cfg")
    assert [s["w"] for _, s in cfg] == [0.0, 1.0, 2.0, 4.0, 8.0]
    flow = next(v for v in keys.values() if v[0][0] == "flow_matching")
    assert [s["steps"] for _, s in flow] == [2, 10]
    assert all(len(v) == 1 for v in keys.values()
               if v[0][0] not in ("diffusion_bc", "diffusion_cfg", "flow_matching"))


def test_encoder_weights_need_a_resnet_suite_and_an_existing_file(tmp_path):
    import dataclasses

    with pytest.raises(ProtocolError, match="suite claw uses the auto encoder"):
        expand(SUITES.get("claw"), "quick", encoder_weights=str(tmp_path))
    resnet_suite = dataclasses.replace(SUITES.get("claw"), encoder="resnet18")
    with pytest.raises(ProtocolError, match="--encoder-weights: no such file"):
        expand(resnet_suite, "quick", encoder_weights="/nonexistent/resnet.pt")
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"")
    job = expand(resnet_suite, "quick", encoder_weights=str(weights), seeds=1)[0]
    assert job.resolved()["encoder"] == {"name": "resnet18", "weights": str(weights)}


def test_sampler_and_seed_count_overrides_apply_to_one_budget():
    suite = SUITES.get("kitchen")
    quick = expand(suite, "quick", methods=["diffusion_kde", "ebm_dfo"])
    kde = [j for j in quick if j.method == "diffusion_kde"]
    assert {dict(j.sampler)["kde_samples"] for j in kde} == {4} and len(kde) == 9  # 3 archs x 3 seeds
    assert "kde_samples=4" in kde[0].id
    assert [j.seed for j in quick if j.method == "ebm_dfo"] == [0]  # budget.n_seeds: 1
    paper = expand(suite, "paper", methods=["diffusion_kde", "ebm_dfo"])
    assert all(j.sampler == () for j in paper if j.method == "diffusion_kde")
    dfo = [j for j in paper if j.method == "ebm_dfo"]  # as the paper ran it: once, evaluated at the end
    assert [j.seed for j in dfo] == [0] and list(dfo[0].budget_config["eval_fractions"]) == []
    assert dfo[0].method_config["inference_samples"] == 16000  # the paper's population, not quick's
    assert len(expand(suite, "quick", methods=["ebm_dfo"], seeds=2)) == 2  # --seeds wins
    from harness.job import train_key

    keys = {train_key(j)
            for j in expand(suite, "quick", methods=["diffusion_bc", "diffusion_x", "diffusion_kde"])}
    assert len(keys) == 9  # one diffusion model per architecture and seed, three samplers each


def test_an_unknown_sampler_override_names_the_valid_options():
    import dataclasses

    kitchen = SUITES.get("kitchen")
    bad = dataclasses.replace(kitchen,
                              grid=(GridEntry.of("diffusion_kde", ["mlp_sieve"], budget_overrides={
                                  "quick": Changes.of(sampler={"kde_sample": 4})}),))
    with pytest.raises(ValueError,
                       match=r"diffusion_kde, sampler options: unknown field\(s\) kde_sample.*kde_samples"):
        expand(bad, "quick")


def test_kitchen_paper_budget_is_the_papers_kitchen_appendix():
    jobs = expand(SUITES.get("kitchen"), "paper")
    by = {(j.method, j.arch): j.budget_config for j in jobs}
    for (method, arch), b in by.items():
        # EBM-DFO as the paper ran it: once
        assert b["epochs"] == 500 and b["n_eval"] == 100, (method, arch)
        assert b["n_seeds"] == (1 if method == "ebm_dfo" else 3), (method, arch)
        if method == "kmeans_residual":  # a fixed lr of 1e-4 on every architecture
            assert (b["lr"], b["lr_schedule"]) == (1e-4, "constant"), arch
        elif arch == "transformer":
            assert (b["lr"], b["batch_size"], b["lr_schedule"]) == (5e-4, 1024, "cosine"), method
        else:
            assert (b["lr"], b["batch_size"], b["lr_schedule"]) == (1e-3, 512, "cosine"), (method, arch)
        # every budget's (bfloat16: harness run --precision)
        assert b["precision"] == "float32", (method, arch)
        # learning curves on every model, except Diffusion-KDE's costly samples and EBM-DFO's populations
        # (evaluated at the end)
        assert (b["eval_fractions"]
                == ([] if method in ("diffusion_kde", "ebm_dfo") else [0.0625, 0.125, 0.25, 0.5])), method
    assert by[("kmeans_residual", "transformer")]["batch_size"] == 1024
    cfg = {j.method: j.method_config for j in jobs}
    assert cfg["kmeans"]["n_clusters"] == 64 and cfg["kmeans_residual"]["n_clusters"] == 64
    assert cfg["discretised"]["n_bins"] == 20


def test_architecture_budgets_are_checked():
    import dataclasses

    from harness.specs import per_arch

    suite = SUITES.get("kitchen")
    with pytest.raises(ProtocolError, match="unknown architecture 'transfomer'.*did you mean 'transformer'"):
        expand(dataclasses.replace(suite, arch_budgets=per_arch({"paper": {"transfomer": {"lr": 1.0}}})),
               "paper")
    with pytest.raises(ValueError, match="unknown field.*learning_rate.*valid fields"):
        expand(dataclasses.replace(suite,
                                   arch_budgets=per_arch({"paper": {"transformer": {"learning_rate": 1}}})),
               "paper")


def test_run_options_reach_every_job_but_not_its_id():
    from envs.aim.env import AimEnv
    from harness.specs import RunOptions

    plain = expand(SUITES.get("aim"), "smoke")
    live = expand(SUITES.get("aim"), "smoke", options=RunOptions(realtime=True))
    assert [j.id for j in live] == [j.id for j in plain]
    assert all(j.options.realtime for j in live) and not any(j.options.realtime for j in plain)
    env = AimEnv()
    assert "wall-clock latency" in env.eval_protocol(live[0].options)
    assert "calibrated latency" in env.eval_protocol(plain[0].options)


def test_an_entry_s_own_seed_count_adds_seeds_and_keeps_the_screen_s_ids():
    budgets = (Budget(name="smoke", epochs=1, batch_size=32, max_steps=2, n_eval=4, n_seeds=1),
               Budget(name="quick", epochs=1, batch_size=32, max_steps=4, n_eval=4, n_seeds=1))
    screen = Suite("screen", "claw-v0", "a one-seed screen", (GridEntry.of("mse", ["mlp_sieve"]),), budgets)
    confirmed = dataclasses.replace(screen, grid=(GridEntry.of("mse", ["mlp_sieve"], seeds={"quick": 3}),))
    one = expand(screen, "quick")
    three = expand(confirmed, "quick")
    assert [j.seed for j in one] == [0] and [j.seed for j in three] == [0, 1, 2]
    assert three[0].id == one[0].id  # the screen's run is the confirmation's seed 0
    assert [j.id for j in expand(confirmed, "smoke")] == [j.id for j in expand(screen, "smoke")]
    assert len(expand(confirmed, "quick", seeds=2)) == 2  # --seeds wins
    # a budget.n_seeds change, by contrast, is part of the ids
    changed = dataclasses.replace(screen, grid=(GridEntry.of(
        "mse", ["mlp_sieve"], budget_overrides={"quick": Changes.of(budget={"n_seeds": 3})}),))
    assert expand(changed, "quick")[0].id != one[0].id
    typo = dataclasses.replace(screen, grid=(GridEntry.of("mse", ["mlp_sieve"], seeds={"quik": 3}),))
    with pytest.raises(ProtocolError, match="unknown budget 'quik'.*did you mean 'quick'"):
        expand(typo, "quick")
    with pytest.raises(ValueError, match=r"seeds\['quick'\] must be an int of at least 1"):
        GridEntry.of("mse", ["mlp_sieve"], seeds={"quick": 0})


def test_the_kitchen_screen_confirms_the_baseline_the_best_two_and_min_max_scaling_at_three_seeds():
    jobs = expand(SUITES.get("kitchen-ablate"), "quick")
    extra = [j for j in jobs if j.seed > 0]
    assert len(extra) == 8 and {j.method for j in extra} == {"diffusion_bc"}
    configs = {(j.method_config["action_scaling"], j.method_config["beta_max"], j.method_config["schedule"])
               for j in extra}
    assert configs == {("zscore", 0.02, "linear"), ("minmax", 0.02, "linear"), ("zscore", 0.2, "linear"),
                       ("zscore", 0.02, "cosine")}


def test_an_entry_left_out_of_a_budget_is_not_in_its_grid_and_keeps_its_ids_elsewhere():
    budgets = (Budget(name="smoke", epochs=1, batch_size=32, max_steps=2, n_eval=4, n_seeds=1),
               Budget(name="quick", epochs=1, batch_size=32, max_steps=4, n_eval=4, n_seeds=1))
    both = Suite("two", "claw-v0", "two cells", (GridEntry.of("mse", ["mlp_sieve"]),
                                                  GridEntry.of("discretised", ["mlp_sieve"])), budgets)
    some = dataclasses.replace(both, grid=(both.grid[0], GridEntry.of("discretised", ["mlp_sieve"],
                                                                      budgets=("smoke",))))
    assert [j.method for j in expand(some, "quick")] == ["mse"]
    assert [j.id for j in expand(some, "smoke")] == [j.id for j in expand(both, "smoke")]
    with pytest.raises(ProtocolError, match="method 'discretised' has no cell at budget quick \\(it runs at "
                                            "smoke\\); methods at quick: mse"):
        expand(some, "quick", methods=["discretised"])
    typo = dataclasses.replace(both, grid=(GridEntry.of("mse", ["mlp_sieve"], budgets=("quik",)),))
    with pytest.raises(ProtocolError, match=r"unknown budget 'quik' for suite two, method mse, budgets "
                                            r"\(did you mean 'quick'"):
        expand(typo, "smoke")


def test_the_aim_long_budget_trains_the_cnn_rows_for_several_epochs():
    suite = SUITES.get("aim")
    jobs = expand(suite, "long")
    assert {j.encoder for j in jobs} == {"cnn"}
    assert sorted({j.method for j in jobs}) == sorted(suite.methods())  # every method, CNN only
    assert len(jobs) == 3 * len(suite.methods())
    for job in jobs:
        b = job.budget_config
        assert (b["epochs"], b["batch_size"], b["lr"], b["lr_schedule"], b["n_eval"], b["max_steps"]) == (
            10, 64, 1e-4, "cosine", 60, 0)  # the paper's lr, schedule and 60 episodes
        dfo = job.method == "ebm_dfo"
        assert list(b["eval_fractions"]) == ([] if dfo else [0.5])
        if dfo:
            cfg = job.method_config
            assert (cfg["counter_examples"], cfg["inference_samples"]) == (64, 2048)
    assert {j.encoder for j in expand(suite, "paper")} == {"cnn", "resnet18"}
    with pytest.raises(ValueError, match="unknown budget 'long' for suite claw; valid budgets: smoke, quick, "
                                         "paper"):
        expand(SUITES.get("claw"), "long")
