"""The network choices the paper leaves open (methods.nets.NetConfig): each builds what it says and
is recorded in every method's config; the defaults are the paper's, then the official code's."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from torch import nn

from harness.api import Dataset
from harness.registry import METHODS
from harness.specs import Budget
from methods.nets import TF_DIM, TF_HEADS, EncoderBlock, NetConfig, Network

OBS = (2, 5)


def net(arch="mlp_sieve", **choices):
    torch.manual_seed(0)
    return Network(arch, OBS, out_dim=3, action_dim=3, timestep=True, n_timesteps=50,
                   net=NetConfig(**choices))


def call(n, b=4):
    torch.manual_seed(1)
    return n(torch.randn(b, *OBS), torch.randn(b, 3), torch.randint(1, 51, (b,)))


def test_every_method_config_carries_the_network_choices():
    builtin = [n for n in METHODS.names() if METHODS.get(n).__module__.startswith("methods.")]
    assert len(builtin) == 12  # (other tests register plug-in methods of their own)
    for name in builtin:
        cfg = METHODS.get(name).Config()
        assert isinstance(cfg, NetConfig), name
        assert {f.name for f in dataclasses.fields(NetConfig)} <= set(dataclasses.asdict(cfg)), name


def test_defaults_are_the_papers_then_the_official_codes():
    assert NetConfig() == NetConfig(sieve_block="batchnorm", t_encoder="sin_mlp", tf_head_dim=0,
                                    tf_norm="layer_pre", tf_readout="all", action_scaling="zscore",
                                    ema_decay=0.0)
    assert METHODS.get("kmeans_residual").Config().residual_weight == 100.0
    assert METHODS.get("diffusion_bc").Sampler().variance == "beta"


@pytest.mark.parametrize("field,value", [("sieve_block", "layernorm"), ("t_encoder", "fourier"),
                                         ("tf_norm", "rms"), ("tf_readout", "mean"), ("tf_head_dim", -1)])
def test_a_bad_choice_names_the_field_and_the_valid_ones(field, value):
    with pytest.raises(ValueError, match=field):
        NetConfig(**{field: value})
    with pytest.raises(ValueError, match=field):
        METHODS.get("mse").Config(**{field: value})


def test_sieve_batchnorm_block_normalises_and_scales_its_residuals():
    bn, plain = net(sieve_block="batchnorm"), net(sieve_block="plain")
    assert sum(isinstance(m, nn.BatchNorm1d) for m in bn.modules()) == 3
    assert not any(isinstance(m, nn.BatchNorm1d) for m in plain.modules())
    assert bn.res_scale == pytest.approx(1 / math.sqrt(2)) and plain.res_scale == 1.0
    # in training mode each hidden layer's pre-activation is batch-normalised
    seen = []
    bn.norms[1].register_forward_hook(lambda m, i, o: seen.append(o.detach()))
    bn.train()
    call(bn, b=64)
    assert seen[0].mean(0).abs().max() < 1e-4 and (seen[0].std(0, unbiased=False) - 1).abs().max() < 1e-2
    bn.eval()  # and at batch 1 in eval mode it runs on the running statistics
    assert call(bn, b=1).shape == (1, 3)


def test_sin_mlp_timestep_encoder_reads_tau_over_T():
    n = net(t_encoder="sin_mlp")
    first = n.t_embed[0]
    assert isinstance(first, nn.Linear) and first.in_features == 1 and first.bias is None
    seen = []
    first.register_forward_hook(lambda m, i, o: seen.append(i[0].detach()))
    n(torch.randn(2, *OBS), torch.randn(2, 3), torch.tensor([10, 50]))
    np.testing.assert_allclose(seen[0].squeeze(-1).numpy(), [0.2, 1.0])
    assert net(t_encoder="embedding").t_embed[0].in_features == 128


def test_transformer_head_size_normalisation_and_readout():
    std = net("transformer")
    block = std.blocks[0]
    assert block.qkv.out_features == 3 * TF_DIM and block.head_dim == TF_DIM // TF_HEADS
    assert net("transformer", tf_head_dim=64).blocks[0].qkv.out_features == 3 * TF_HEADS * 64
    assert isinstance(net("transformer", tf_norm="batch_post").blocks[0].norm1, nn.BatchNorm1d)
    n_tokens = std.pos.shape[1]
    assert std.out.in_features == n_tokens * TF_DIM
    assert net("transformer", tf_readout="last").out.in_features == TF_DIM
    for choices in ({}, {"tf_head_dim": 64}, {"tf_norm": "batch_post"}, {"tf_readout": "last"}):
        assert call(net("transformer", **choices)).shape == (4, 3)


def test_the_standard_block_is_torchs_pre_norm_encoder_layer():
    """layer_pre at width / heads is exactly nn.TransformerEncoderLayer(norm_first=True) with the same
    weights."""
    torch.manual_seed(0)
    ref = nn.TransformerEncoderLayer(TF_DIM, TF_HEADS, 4 * TF_DIM, dropout=0.0, activation="gelu",
                                     batch_first=True, norm_first=True).eval()
    ours = EncoderBlock(TF_DIM, TF_HEADS, TF_DIM // TF_HEADS, "layer_pre").eval()
    with torch.no_grad():
        ours.qkv.weight.copy_(ref.self_attn.in_proj_weight)
        ours.qkv.bias.copy_(ref.self_attn.in_proj_bias)
        ours.proj.weight.copy_(ref.self_attn.out_proj.weight)
        ours.proj.bias.copy_(ref.self_attn.out_proj.bias)
        for a, b in ((ours.mlp[0], ref.linear1), (ours.mlp[2], ref.linear2), (ours.norm1, ref.norm1),
                     (ours.norm2, ref.norm2)):
            a.weight.copy_(b.weight)
            a.bias.copy_(b.bias)
        x = torch.randn(5, 4, TF_DIM)
        torch.testing.assert_close(ours(x), ref(x), atol=1e-5, rtol=1e-5)


def test_the_sampling_variance_is_a_sampler_option_of_one_trained_model():
    cls = METHODS.get("diffusion_bc")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(256, *OBS)).astype(np.float32)
    data = Dataset("toy", obs, np.tanh(obs[:, -1, :3]).astype(np.float32), "fp")
    m = cls(cls.Config(), OBS, 3, "mlp_sieve", seed=0)
    m.fit(data, Budget(name="smoke", epochs=2, batch_size=64, lr=1e-3))
    s = m.schedule
    torch.testing.assert_close(s.sigmas["beta"][1:] ** 2, s.beta[1:])
    assert (s.sigmas["posterior"][2:] < s.sigmas["beta"][2:]).all()
    beta = m.sample(obs[:8], n=16, seed=3, sampler={"variance": "beta"})
    post = m.sample(obs[:8], n=16, seed=3, sampler={"variance": "posterior"})
    assert beta.std(1).mean() > post.std(1).mean()  # more noise in the last steps: wider samples
    np.testing.assert_array_equal(beta, m.sample(obs[:8], n=16, seed=3))  # the default is beta
    with pytest.raises(ValueError, match="variance must be beta or posterior"):
        m.sample(obs[:1], sampler={"variance": "ddim"})


def _written_out_attend(self, x: torch.Tensor) -> torch.Tensor:
    """softmax(q k^T / sqrt(d)) v per head in three plain operations (the reference)."""
    b, n, _ = x.shape
    q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
    y = ((q @ k.transpose(-1, -2)) * self.head_dim ** -0.5).softmax(-1) @ v
    return self.proj(y.transpose(1, 2).reshape(b, n, self.heads * self.head_dim))


def test_the_transformer_trains_along_the_same_loss_curve_as_written_out_attention(monkeypatch):
    """The attention's pairwise form is the same function as softmax(q k^T / sqrt(d)) v, in value and
    gradient: the same seed trains along the same losses."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(512, *OBS)).astype(np.float32)
    data = Dataset("toy", obs, np.tanh(obs[:, -1, :3]).astype(np.float32), "fp")
    cls = METHODS.get("diffusion_bc")
    budget = Budget(name="smoke", epochs=100, batch_size=64, lr=1e-3, max_steps=40)

    def losses() -> np.ndarray:
        curve = []
        m = cls(cls.Config(), OBS, 3, "transformer", seed=0)
        m.fit(data, budget, progress=lambda step, total, loss: curve.append(loss))
        return np.array(curve)

    ours = losses()
    monkeypatch.setattr(EncoderBlock, "attend", _written_out_attend)
    reference = losses()
    assert len(ours) == 40 and ours[-1] < ours[0]
    np.testing.assert_allclose(ours, reference, rtol=1e-4, atol=1e-6)
    for head_dim in (4, 64):  # the function itself, at the standard and the official code's head size
        block = EncoderBlock(TF_DIM, TF_HEADS, head_dim, "layer_pre")
        x = torch.randn(7, 4, TF_DIM, requires_grad=True)
        torch.testing.assert_close(EncoderBlock.attend(block, x), _written_out_attend(block, x))


def _compiled_losses(monkeypatch, method="diffusion_bc", rows=512, compiled=True, **choices):
    """The smoothed losses of 40 steps of a transformer, its head compiled (a long run's) or eager, and the
    model."""
    from methods import training

    monkeypatch.setattr(training, "COMPILE_MIN_STEPS", 40)
    monkeypatch.setenv("HARNESS_COMPILE", "1" if compiled else "0")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(rows, *OBS)).astype(np.float32)
    data = Dataset("toy", obs, np.tanh(obs[:, -1, :3]).astype(np.float32), "fp")
    cls = METHODS.get(method)
    curve = []
    m = cls(cls.Config(**choices), OBS, 3, "transformer", seed=0)
    out = m.fit(data, Budget(name="smoke", epochs=100, batch_size=64, lr=1e-3, max_steps=40),
                progress=lambda step, total, loss: curve.append(loss))
    assert out["train/compiled"] == float(compiled)
    return np.array(curve), m


def test_a_long_transformer_run_trains_its_head_compiled_along_the_eager_loss_curve(monkeypatch):
    """torch.compile of the head (a transformer's training of at least COMPILE_MIN_STEPS steps) is the same
    function: the same seed trains along the eager head's losses, to float rounding; afterwards the network
    is eager again, with the eager network's state dict, and copies and pickles as before."""
    import copy
    import pickle

    from methods.nets import _COMPILED_HEADS

    compiled, m = _compiled_losses(monkeypatch)
    eager, e = _compiled_losses(monkeypatch, compiled=False)
    assert len(compiled) == 40 and compiled[-1] < compiled[0]
    np.testing.assert_allclose(compiled, eager, rtol=1e-4, atol=1e-6)
    assert m.net not in _COMPILED_HEADS
    assert m.net.state_dict().keys() == e.net.state_dict().keys()
    pickle.loads(pickle.dumps(copy.deepcopy(m.net)))
    # the attention's fused form (what Inductor compiles) is the eager form's function, at both head sizes
    for head_dim in (4, 64):
        block = EncoderBlock(TF_DIM, TF_HEADS, head_dim, "layer_pre")
        x = torch.randn(7, 4, TF_DIM)
        torch.testing.assert_close(block.proj(block._attend_fused(x)), EncoderBlock.attend(block, x))


@pytest.mark.slow
@pytest.mark.parametrize(("method", "choices"), [("mse", {}), ("diffusion_bc", {"tf_norm": "batch_post"}),
                                                 ("kmeans_residual", {"tf_readout": "last"})])
def test_the_compiled_head_of_every_kind_follows_the_eager_curve(monkeypatch, method, choices):
    """No action or timestep input (mse), BatchNorm's running statistics inside the compiled head, the last
    token's readout; 520 rows: each epoch ends on a short batch (a second shape, compiled once)."""
    compiled, m = _compiled_losses(monkeypatch, method, rows=520, **choices)
    eager, e = _compiled_losses(monkeypatch, method, rows=520, compiled=False, **choices)
    np.testing.assert_allclose(compiled, eager, rtol=1e-4, atol=1e-6)
    # BatchNorm's running statistics, updated inside the compiled graph: its variances (the running means
    # follow the biases before each norm, which no gradient reaches but rounding, which Adam scales up)
    ours = dict(m.net.named_buffers())
    for name, value in e.net.named_buffers():
        if not name.endswith("running_mean"):
            torch.testing.assert_close(ours[name], value, rtol=1e-4, atol=1e-6)
    assert any(name.endswith("running_var") for name in ours) == (choices.get("tf_norm") == "batch_post")


def test_which_runs_train_their_head_compiled(monkeypatch):
    from methods.training import COMPILE_MIN_STEPS, compiles

    def method(name, arch):
        cls = METHODS.get(name)
        return cls(cls.Config(), OBS, 3, arch, seed=0)

    monkeypatch.delenv("HARNESS_COMPILE", raising=False)
    assert compiles(method("diffusion_bc", "transformer"), COMPILE_MIN_STEPS)
    assert not compiles(method("diffusion_bc", "transformer"), COMPILE_MIN_STEPS - 1)  # a short run
    assert not compiles(method("diffusion_bc", "mlp_sieve"), COMPILE_MIN_STEPS)
    # its gradient penalty differentiates through the network twice: torch.compile has no double backward
    assert not compiles(method("ebm_langevin", "transformer"), COMPILE_MIN_STEPS)
    # a few timed steps of a long run (harness plan) run as the run's do
    m = method("diffusion_bc", "transformer")
    with m.steps_as_in(COMPILE_MIN_STEPS):
        assert m.net.head_compiled
    assert not m.net.head_compiled
    with m.steps_as_in(COMPILE_MIN_STEPS - 1):
        assert not m.net.head_compiled
    monkeypatch.setenv("HARNESS_COMPILE", "0")
    assert not compiles(method("diffusion_bc", "transformer"), COMPILE_MIN_STEPS)
