"""The diffusion study's factors, each a config field with the paper's setting as its default: action scaling,
the schedule's shape and end, the weights' moving average, what the network predicts; the DDIM and
flow-matching samplers; the open-loop diagnosis; the kitchen-ablate suite."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from harness.api import Dataset
from harness.registry import METHODS, SUITES
from harness.specs import Budget
from methods.diffusion import DiffusionBC, DiffusionConfig, DiffusionSampler, Schedule
from methods.flow_matching import EulerTimes, FlowMatching, FlowSampler
from methods.nets import NetConfig

RNG = np.random.default_rng(0)
ACTS = np.stack([RNG.uniform(-1, 0.5, 500), RNG.normal(0.3, 0.1, 500)], axis=1).astype(np.float32)
TINY = Budget(name="smoke", epochs=1, batch_size=64, lr=1e-3, max_steps=20)


def _data(n: int = 256) -> Dataset:
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(n, 3)).astype(np.float32)
    return Dataset("toy", obs, (obs[:, :2] * 0.3 + 0.1 * rng.normal(size=(n, 2))).astype(np.float32), "toy")


def _method(name: str = "mse", **config):
    cls = METHODS.get(name)
    return cls(cls.Config(**config), (3,), 2, "basic_mlp", seed=0, action_box=(-np.ones(2), np.ones(2)))


# --------------------------------------------------------------------------- action scaling
@pytest.mark.parametrize(("kind", "offset", "scale"), [
    ("zscore", ACTS.mean(0), ACTS.std(0)),
    ("none", np.zeros(2), np.ones(2)),
    ("box01", -np.ones(2), 2 * np.ones(2)),  # the box [-1, 1] onto [0, 1]
    ("minmax", (ACTS.max(0) + ACTS.min(0)) / 2, (ACTS.max(0) - ACTS.min(0)) / 2),
])
def test_each_action_scaling_maps_the_actions_as_named(kind, offset, scale):
    m = _method(action_scaling=kind)
    got_offset, got_scale = m.action_scaling(ACTS)
    np.testing.assert_allclose(got_offset.numpy(), offset, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got_scale.numpy(), scale, rtol=1e-4, atol=1e-5)
    scaled = (ACTS - got_offset.numpy()) / got_scale.numpy()
    if kind == "box01":
        assert scaled.min() >= 0 and scaled.max() <= 1
    if kind == "minmax":
        np.testing.assert_allclose(scaled.min(0), -1, atol=1e-4)
        np.testing.assert_allclose(scaled.max(0), 1, atol=1e-4)


def test_a_trained_model_keeps_its_scaling_and_returns_actions_in_the_envs_units():
    m = _method(action_scaling="none")
    m.fit(_data(), TINY)
    assert torch.equal(m.act_mean, torch.zeros(2)) and torch.equal(m.act_std, torch.ones(2))
    m = _method(action_scaling="box01")
    m.fit(_data(), TINY)
    np.testing.assert_allclose(m.act_mean.numpy(), [-1, -1])


def test_box01_without_the_envs_box_and_an_unknown_scaling_are_clear_errors():
    cls = METHODS.get("mse")
    m = cls(cls.Config(action_scaling="box01"), (3,), 2, "basic_mlp")
    with pytest.raises(ValueError, match="action_box"):
        m.action_scaling(ACTS)
    with pytest.raises(ValueError, match="action_scaling must be one of zscore, none, box01, minmax"):
        NetConfig(action_scaling="unit")


# --------------------------------------------------------------------------- schedules and prediction
def test_the_papers_schedule_keeps_most_of_the_action_and_the_others_almost_none():
    assert Schedule(DiffusionConfig()).alpha_bar[-1].item() == pytest.approx(0.603, abs=1e-3)
    assert Schedule(DiffusionConfig(beta_max=0.2)).alpha_bar[-1].item() == pytest.approx(0.0046, abs=2e-4)
    cos = Schedule(DiffusionConfig(schedule="cosine", n_timesteps=100))
    assert cos.alpha_bar[-1].item() < 1e-6
    ab = cos.alpha_bar[1:].double()
    assert torch.all(ab[1:] < ab[:-1])  # strictly decreasing
    # the squared cosine itself:
    # alpha_bar(T/2) = cos^2((0.5 + s) / (1 + s) pi / 2) / cos^2(s / (1 + s) pi / 2)
    f = [math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2 for t in (0.0, 0.5)]
    assert cos.alpha_bar[50].item() == pytest.approx(f[1] / f[0], rel=1e-4)
    with pytest.raises(ValueError, match="schedule must be one of linear, cosine"):
        DiffusionConfig(schedule="quadratic")
    with pytest.raises(ValueError, match="prediction must be one of epsilon, action"):
        DiffusionConfig(prediction="v")


class _Oracle:
    """A stand-in denoiser for data that is one point ``x0``: what a perfect network predicts."""

    def __init__(self, x0: torch.Tensor, schedule: Schedule | None, predicts: str) -> None:
        self.x0, self.s, self.predicts = x0, schedule, predicts

    def context(self, ctx: torch.Tensor) -> torch.Tensor:
        return ctx

    def eps(self, c: torch.Tensor, a: torch.Tensor, tau: int) -> torch.Tensor:
        if self.predicts == "action":
            return self.x0.expand_as(a)
        if self.predicts == "velocity":  # straight paths: v = (x_t - x0) / t
            return (a - self.x0) / (tau / self.s)
        ab = self.s.alpha_bar[tau]
        return (a - ab.sqrt() * self.x0) / (1 - ab).sqrt()


X0 = torch.tensor([0.7, -1.3])


@pytest.mark.parametrize("prediction", ["epsilon", "action"])
@pytest.mark.parametrize("sampler", [DiffusionSampler(), DiffusionSampler(scheme="ddim", steps=5),
                                     DiffusionSampler(scheme="ddim"),
                                     DiffusionSampler(scheme="ddim", steps=1)])
def test_a_perfect_predictor_of_either_kind_lands_on_the_data_with_ddpm_and_ddim(prediction, sampler):
    m = DiffusionBC(DiffusionConfig(prediction=prediction), (3,), 2, "basic_mlp")
    den = _Oracle(X0, m.schedule, prediction)
    out = m.denoise([torch.zeros(64, 4)], torch.Generator().manual_seed(0), sampler, den)
    np.testing.assert_allclose(out.numpy(), X0.expand(64, 2).numpy(), atol=1e-4)


def test_ddim_is_deterministic_given_its_starting_noise_and_ddpm_is_not():
    m = DiffusionBC(DiffusionConfig(), (3,), 2, "basic_mlp")
    s = m.schedule
    ddim = s.plan(10, 0, "beta", "ddim")
    assert len(ddim) == 10 and all(step[3] == 0.0 for step in ddim)  # no noise added
    assert [step[0] for step in ddim] == sorted({round(t) for t in torch.linspace(1, 50, 10).tolist()},
                                                reverse=True)
    assert any(step[3] > 0 for step in s.plan(10, 0, "beta", "ddpm"))
    with pytest.raises(ValueError, match="scheme must be one of ddpm, ddim"):
        DiffusionSampler(scheme="dpm")


def test_an_action_predicting_model_trains_on_the_action_as_its_target():
    m = DiffusionBC(DiffusionConfig(prediction="action"), (3,), 2, "basic_mlp")
    obs, acts = torch.zeros(8, 3), torch.full((8, 2), 0.5)
    m.net.head = lambda ctx, noisy, tau: torch.full_like(noisy, 0.5)  # predicts the action exactly
    assert m.loss(obs, acts, torch.Generator().manual_seed(0)).item() == 0.0


# --------------------------------------------------------------------------- flow matching
def test_euler_plans_land_on_the_time_grid_and_sum_to_the_whole_path():
    times = EulerTimes(2520)
    for n in range(1, 11):
        plan = times.plan(n)
        assert len(plan) == n and plan[0][0] == 2520 and all(s[2] == 1.0 and s[3] == 0.0 for s in plan)
        assert sum(s[1] for s in plan) == pytest.approx(1.0)
        assert all(s[0] * n % 2520 == 0 for s in plan)  # exactly on the grid
    with pytest.raises(ValueError, match="steps must be 1 to 10"):
        FlowSampler(steps=11)


@pytest.mark.parametrize("steps", [1, 3, 10])
def test_euler_steps_on_the_exact_velocity_of_a_straight_path_land_on_the_data(steps):
    m = FlowMatching(FlowMatching.Config(), (3,), 2, "basic_mlp")
    den = _Oracle(X0, None, "velocity")
    den.s = m.config.n_timesteps
    out = m.denoise([torch.zeros(16, 4)], torch.Generator().manual_seed(0), FlowSampler(steps=steps), den)
    np.testing.assert_allclose(out.numpy(), X0.expand(16, 2).numpy(), atol=1e-5)


def test_flow_matching_regresses_the_straight_path_velocity():
    m = FlowMatching(FlowMatching.Config(n_timesteps=10), (3,), 2, "basic_mlp")
    seen = {}

    def head(ctx, x, tau):
        seen.update(x=x, tau=tau)
        return torch.zeros_like(x)

    m.net.head = head
    acts = torch.tensor([[0.5, -0.5]]).repeat(4, 1)
    loss = m.loss(torch.zeros(4, 3), acts, torch.Generator().manual_seed(3))
    t = (seen["tau"].float() / 10).unsqueeze(-1)
    z = (seen["x"] - (1 - t) * acts) / t  # the noise the path was built from
    assert loss.item() == pytest.approx(((z - acts) ** 2).mean().item(), rel=1e-5)


# --------------------------------------------------------------------------- EMA
def test_the_moving_average_is_what_sampling_and_checkpoints_use(tmp_path):
    """Training with ema_decay follows the same trajectory as without (the average never feeds back); the
    final weights are the exponential average of the iterates: e_1 = p_1, e_k = d e_(k-1) + (1 - d) p_k."""
    decay = 0.8
    plain = _method()
    iterates = []
    plain.fit(_data(), TINY, progress=lambda step, total, loss: iterates.append(
        [p.detach().clone() for p in plain.net.parameters()]))
    ema = iterates[0]
    for p in iterates[1:]:
        ema = [decay * e + (1 - decay) * q for e, q in zip(ema, p, strict=True)]
    averaged = _method(ema_decay=decay)
    averaged.fit(_data(), TINY)
    for got, want in zip(averaged.net.parameters(), ema, strict=True):
        torch.testing.assert_close(got.detach(), want, rtol=1e-4, atol=1e-6)
    averaged.save(tmp_path / "m.pt")
    loaded = type(averaged).load(tmp_path / "m.pt")
    for got, want in zip(loaded.net.parameters(), ema, strict=True):
        torch.testing.assert_close(got.detach(), want, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="ema_decay must be in"):
        NetConfig(ema_decay=1.0)


# --------------------------------------------------------------------------- open loop
def test_the_open_loop_diagnosis_scores_timid_samples_as_timid():
    from envs.kitchen.openloop import OpenLoop

    rng = np.random.default_rng(0)
    obs = rng.normal(size=(600, 2, 3)).astype(np.float32)
    acts = np.clip(np.sign(obs[:, -1, :2]) * 0.99 + 0.01 * rng.normal(size=(600, 2)), -1, 1)
    train, held = Dataset("t", obs[:400], acts[:400], "t"), Dataset("h", obs[400:], acts[400:], "h")
    ref = OpenLoop(train, held, -np.ones(2), np.ones(2))
    own = ref.scores(ref.actions)
    assert own["openloop/mean_abs"] == own["openloop/demo_mean_abs"] and own["openloop/w1"] == 0.0
    assert own["openloop/at_bounds"] > 0.3
    timid = ref.scores(0.3 * ref.actions)
    assert timid["openloop/mean_abs"] == pytest.approx(0.3 * own["openloop/mean_abs"])
    assert timid["openloop/at_bounds"] == 0.0 and timid["openloop/w1"] > 0.5
    assert timid["openloop/mode_error"] > own["openloop/mode_error"] + 0.5


# --------------------------------------------------------------------------- the suite
def test_the_ablation_grid_changes_one_factor_at_a_time_from_the_papers_setting():
    from harness.protocol import expand

    suite = SUITES.get("kitchen-ablate")
    jobs = expand(suite, "quick")
    assert len(jobs) == len({j.id for j in jobs}) == 28  # 20 rows, 4 of them at 3 seeds
    base = next(j for j in jobs if j.method == "diffusion_bc")
    assert DiffusionConfig(**base.method_config) == DiffusionConfig()
    default = dataclasses.asdict(DiffusionConfig())
    changed = [{k for k, v in j.method_config.items() if v != default[k]}
               for j in jobs if j.method == "diffusion_bc" and j.seed == 0]
    # one factor at a time (cosine over 100 steps is one schedule), then the best combination
    assert max(len(c) for c in changed[:-1]) <= 2 and changed[-1] == {"schedule", "action_scaling"}
    longer = [j for j in jobs if j.method == "diffusion_bc" and j.budget_config["max_steps"] == 30_000]
    assert len(longer) == 1 and longer[0].budget_config["epochs"] == 1000
    paper = {j.budget_config["max_steps"] for j in expand(suite, "paper") if j.method == "mse"}
    assert paper == {0}  # the paper budget has no step cap: twice as long is twice the epochs


def test_the_tuned_variant_is_the_kitchen_s_diffusion_cells_with_the_study_s_schedule_alone():
    from envs.kitchen.suite import TUNED
    from harness.protocol import expand

    for budget in ("smoke", "quick", "paper"):
        tuned = expand(SUITES.get("kitchen-tuned"), budget)
        paper = {(j.method, j.sampler, j.seed): j
                 for j in expand(SUITES.get("kitchen"), budget, archs=["mlp_sieve"])
                 if j.method in ("diffusion_bc", "diffusion_x", "diffusion_kde")}
        assert len(tuned) == len(paper) > 0
        for j in tuned:
            p = paper[(j.method, j.sampler, j.seed)]
            changed = {k for k, v in j.method_config.items() if v != p.method_config[k]}
            assert changed == set(TUNED) and j.budget_config == p.budget_config
    assert DiffusionConfig().schedule == "linear"  # paper keeps the paper's schedule


def test_the_kitchens_diffusion_cells_scale_actions_as_the_study_chose_and_the_baselines_keep_the_z_score():
    from envs.kitchen.suite import PAPER_SCALING, SCALED
    from harness.protocol import expand

    suites = ("kitchen", "kitchen-cfg", "kitchen-dart", "kitchen-cost", "kitchen-tuned", "timing")
    for name in suites:
        jobs = expand(SUITES.get(name), "paper")
        for j in jobs:
            want = PAPER_SCALING["action_scaling"] if j.method in SCALED else "zscore"
            assert j.method_config["action_scaling"] == want, (name, j.method)
        assert {j.method for j in jobs} & set(SCALED), name
    # the study itself starts from the harness's default, so its screen's runs keep their ids
    ablate = expand(SUITES.get("kitchen-ablate"), "quick")
    assert ablate[0].method_config["action_scaling"] == "zscore"
    assert ablate[0].id == "kitchen-ablate__kitchen-v0__diffusion_bc__mlp_sieve__default__s0__quick__8cedeea4"


def test_the_cost_suite_trains_exactly_as_the_kitchen_so_it_reuses_its_models():
    from harness.protocol import expand

    kitchen = {(j.method, j.arch, j.seed): j for j in expand(SUITES.get("kitchen"), "paper")}
    for j in expand(SUITES.get("kitchen-cost"), "paper"):
        if (j.method, j.arch, j.seed) in kitchen:
            assert j.method_config == kitchen[(j.method, j.arch, j.seed)].method_config, j.method
