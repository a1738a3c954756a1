"""The fast learning path computes what the stock path computes: rsl-rl's PPO update and the encoder update.

Both paths update the same point-mass runner from the same weights on the same rollouts (collected
once, by the stock runner, and copied), with the same permutations (``torch.randperm`` is replaced by
a fixed list, since the stock PPO update also draws action samples it discards and so shifts the
random stream). Mini-batches of uneven sizes (160 rows into 3) make the graphed path capture one
graph per size.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math

import pytest
import torch
from rsl_rl.modules import MLP

from csd import config as C
from csd.learn.encoder import SkillEncoder
from csd.learn.sync_free import LR_MIN, WARMUP_STEPS, adaptive_learning_rate
from csd.learn.mlp import mlp_forward
from csd.learn.objectives import skill_prior
from csd.learn.skill_ppo import MEAN_LR
from csd.env.pointmass import PointMassEnv
from train.skill_runner import SkillRunner, build_run

ENVS = 16
STEPS = 10
EPISODE = 7  # episodes end inside the rollout, so time-out bootstrapping is in the data
ITERATIONS = 2

CASES = [("ours", "adaptive", 8e-3), ("lsd", "adaptive", 1e-7), ("metra", "fixed", 8e-3)]
ROLLOUT_LOGS = {"weighted_intrinsic_reward", "extrinsic_reward", "encoder_live_units"}


def _cfg(method: str, schedule: str, desired_kl: float, fast: bool, tf32: bool = False, **objective) -> C.TrainConfig:
    # LSD's r_int = Δφᵀz carries φ's rounding, times ‖z‖, into the next rollout's rewards. A ReLU φ's units that are
    # off give exact zeros on both paths; leaky ones give rounding that differs between the two, which the
    # adaptive schedule at a KL of 1e-7 amplifies. So LSD compares at ReLU, the others at the default leaky ReLU.
    activation = "relu" if method == "lsd" else C.SkillConfig().encoder_activation
    return C.TrainConfig(
        seed=0,
        skill=C.SkillConfig(encoder_hidden=(32, 16), encoder_activation=activation),
        objective=C.ObjectiveConfig(method=method, encoder_epochs=3, encoder_mini_batches=3, **objective),
        ppo=C.PPOConfig(actor_hidden=(32, 16), critic_hidden=(32, 16), num_steps_per_env=STEPS, num_learning_epochs=4,
                        num_mini_batches=3, schedule=schedule, desired_kl=desired_kl, fast_update=fast,
                        tf32_updates=tf32),
    )


def _runner(cfg: C.TrainConfig, device: str) -> SkillRunner:
    prior = skill_prior(cfg.skill, cfg.objective.method)
    env = PointMassEnv(ENVS, episode_length=EPISODE, skill_dim=prior.width, device=device)
    cfg = dataclasses.replace(cfg, device=device, env=C.EnvConfig(num_envs=ENVS, episode_length=EPISODE))
    runner = build_run(cfg, env=env, seed=0)
    runner.alg.train_mode()
    return runner


class _FixedPermutations:
    """Stands in for ``torch.randperm``: the k-th call returns the k-th of a fixed list of permutations."""

    def __init__(self, n: int) -> None:
        g = torch.Generator().manual_seed(123)
        self.perms = [torch.randperm(n, generator=g) for _ in range(64)]
        self.calls = itertools.count()

    def __call__(self, n: int, *args, device=None, **kwargs) -> torch.Tensor:
        perm = self.perms[next(self.calls)]
        assert perm.numel() == n
        return perm.to(device)


def _collect(runner: SkillRunner, seed: int) -> None:
    """One rollout into the runner's storage, with seeded action noise, and its returns."""
    alg, env = runner.alg, runner.env
    torch.manual_seed(seed)
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(STEPS):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)


def _copy_rollout(src: SkillRunner, dst: SkillRunner) -> None:
    s, d = src.alg.storage, dst.alg.storage
    for name in ("observations", "actions", "rewards", "dones", "values", "actions_log_prob", "returns", "advantages"):
        setattr(d, name, getattr(s, name).clone())
    d.distribution_params = tuple(p.clone() for p in s.distribution_params)
    d.step = s.step
    dst.alg.next_states.copy_(src.alg.next_states)
    # Spectral normalisation's power iterations ran in the source's reward pass.
    for b_dst, b_src in zip(dst.alg.encoder.buffers(), src.alg.encoder.buffers(), strict=True):
        b_dst.copy_(b_src)


def _train(runners: dict[str, SkillRunner], monkeypatch, hooked: tuple[str, ...] | None = None
           ) -> dict[str, tuple[list[dict], list[float], list[float]]]:
    """ITERATIONS × (a rollout of the first runner, copied to the others; an update of each). Per runner: the
    loss dicts, the learning rate before each PPO step and λ after each dual step (for the runners in
    ``hooked``, default all: the hooks read the device, which a CUDA graph capture forbids, and would
    run only at capture, not at replay)."""
    logs = {}
    for name, runner in runners.items():
        alg, lrs, lams = runner.alg, [], []
        if hooked is None or name in hooked:
            alg.optimizer.register_step_pre_hook(lambda opt, *_, lrs=lrs: lrs.append(float(opt.param_groups[0]["lr"])))
            alg.lagrange.optimizer.register_step_post_hook(
                lambda *_, alg=alg, lams=lams: lams.append(float(alg.lagrange.value)))
        logs[name] = ([], lrs, lams)
    first, *others = runners.values()
    for it in range(ITERATIONS):
        _collect(first, seed=10 + it)
        for runner in others:
            _copy_rollout(first, runner)
        for name, runner in runners.items():
            monkeypatch.setattr(torch, "randperm", _FixedPermutations(ENVS * STEPS))
            logs[name][0].append(runner.alg.update())
            monkeypatch.undo()
    return logs


def _weights(runner: SkillRunner) -> dict[str, torch.Tensor]:
    alg = runner.alg
    out = {}
    for name, module in (("actor", alg.actor), ("critic", alg.critic), ("encoder", alg.encoder), ("lagrange", alg.lagrange)):
        out |= {f"{name}.{k}": v.detach().cpu().clone() for k, v in module.state_dict().items()}
    return out


def _assert_same_training(a, b, wa, wb, atol: float, later_loss_atol: float | None = None) -> None:
    """Same losses, weights and (where both were recorded) learning rates and λ per step; the losses of
    the updates after the first to ``later_loss_atol`` where given. The rollout's reward means are the
    collecting runner's alone (the others were given its rollout)."""
    (losses_a, lrs_a, lams_a), (losses_b, lrs_b, lams_b) = a, b
    for it, (la, lb) in enumerate(zip(losses_a, losses_b, strict=True)):
        assert la.keys() == lb.keys()
        tol = atol if it == 0 or later_loss_atol is None else later_loss_atol
        for key in la.keys() - ROLLOUT_LOGS:
            assert math.isclose(la[key], lb[key], rel_tol=1e-4, abs_tol=tol), (it, key, la[key], lb[key])
    if lrs_a and lrs_b:
        torch.testing.assert_close(torch.tensor(lrs_a), torch.tensor(lrs_b), rtol=1e-6, atol=0.0)
        torch.testing.assert_close(torch.tensor(lams_a), torch.tensor(lams_b), rtol=1e-5, atol=0.0)
    assert wa.keys() == wb.keys()
    for key in wa:
        torch.testing.assert_close(wa[key], wb[key], rtol=0.0, atol=atol, msg=key)


@pytest.mark.parametrize("method, schedule, desired_kl", CASES)
def test_fast_update_matches_rsl_rl_and_the_stock_encoder_update(method, schedule, desired_kl, monkeypatch):
    stock, fast = (_runner(_cfg(method, schedule, desired_kl, fast), "cpu") for fast in (False, True))
    assert not stock.alg.fast_update and fast.alg.fast_update, fast.alg.fast_update_fallback
    start = _weights(stock)
    logs = _train({"stock": stock, "fast": fast}, monkeypatch)
    a, b = logs["stock"], logs["fast"]
    wa, wb = _weights(stock), _weights(fast)
    _assert_same_training(a, b, wa, wb, atol=1e-5)
    assert math.isclose(stock.alg.learning_rate, fast.alg.learning_rate, rel_tol=1e-6)
    # Not trivially equal: every part moved, and the adaptive schedule moved the learning rate.
    for part in ("actor.mlp", "critic.mlp", "encoder", "lagrange", "actor.obs_normalizer", "critic.obs_normalizer"):
        assert any(not torch.equal(start[k], wa[k]) for k in wa if k.startswith(part)), part
    lrs = a[1]
    assert len(lrs) == ITERATIONS * 4 * 3
    # Each update logs the mean learning rate of its 4 × 3 mini-batch steps (both paths: equal losses above).
    for it, losses in enumerate(a[0]):
        assert losses[MEAN_LR] == pytest.approx(sum(lrs[it * 12:(it + 1) * 12]) / 12, rel=1e-6)
    if schedule == "adaptive":
        assert len(set(lrs)) > 2
    if desired_kl < 1e-6:
        assert min(lrs) == pytest.approx(LR_MIN)  # the floor
    if schedule == "fixed":
        assert lrs == pytest.approx([1e-3] * len(lrs))


# Spectral normalisation leaves a few encoder biases with near-zero gradients, where Adam's m/√v turns
# rounding into an update of up to ±lr (8e-3): that case is held to a fraction of one such step.
@pytest.mark.parametrize("method, objective, atol", [("ase", {}, 1e-5), ("cassi", {"ensemble_size": 2}, 1e-5),
                                                     ("dominic", {}, 1e-5), ("lsd", {"lipschitz": "spectral"}, 2e-3)])
def test_the_fast_path_trains_the_other_methods_as_the_stock_path(method, objective, atol, monkeypatch):
    stock, fast = (_runner(_cfg(method, "adaptive", 8e-3, fast, **objective), "cpu") for fast in (False, True))
    assert fast.alg.fast_update, fast.alg.fast_update_fallback
    start = _weights(stock)
    logs = _train({"stock": stock, "fast": fast}, monkeypatch)
    wa, wb = _weights(stock), _weights(fast)
    _assert_same_training(logs["stock"], logs["fast"], wa, wb, atol=atol)
    # The encoder moved (DOMiNiC's successor features by their moving average); λ, unused, did not.
    assert any(not torch.equal(start[k], wa[k]) for k in wa if k.startswith("encoder"))
    assert all(torch.equal(start[k], wa[k]) for k in wa if k.startswith("lagrange"))
    assert logs["stock"][2] == []


def _rsl_rl_rule(lr: float, kl: float, desired_kl: float) -> float:
    """rsl-rl's PPO.update, written out on floats."""
    if kl > desired_kl * 2.0:
        return max(1e-5, lr / 1.5)
    if kl < desired_kl / 2.0 and kl > 0.0:
        return min(1e-2, lr * 1.5)
    return lr


def test_adaptive_learning_rate_is_rsl_rls_rule():
    g = torch.Generator().manual_seed(0)
    desired = 8e-3
    lr = torch.exp(torch.empty(4000).uniform_(math.log(5e-6), math.log(3e-2), generator=g))
    kl = torch.empty(4000).uniform_(0.0, 4 * desired, generator=g)
    kl[:50] = 0.0
    kl[50:100] = desired / 2.0
    kl[100:150] = 2.0 * desired
    kl[150:200] = -1e-3
    got = torch.stack([adaptive_learning_rate(l, k, desired) for l, k in zip(lr, kl)])
    # The thresholds as float32 compares them (a float32 KL against a double threshold rounds it).
    want = torch.tensor([_rsl_rl_rule(float(l), float(k), float(torch.tensor(desired, dtype=torch.float32)))
                         for l, k in zip(lr, kl)], dtype=torch.float64)
    torch.testing.assert_close(got.double(), want, rtol=1e-6, atol=0.0)
    assert (got > lr).any() and (got < lr).any() and (got == lr).any()


@pytest.mark.parametrize("activation, output, blocks", [("elu", 5, 1), ("relu", (2, 3), 1), ("relu", 4, 2)])
def test_mlp_forward_matches_the_mlp_and_takes_no_column_sum_in_its_backward(activation, output, blocks, op_log):
    torch.manual_seed(0)
    mlp = MLP(7, output, (33, 17), activation=activation).double()
    x = torch.randn(2 * 129, 7, dtype=torch.float64, requires_grad=True)
    w = torch.randn(2 * 129, *((output,) if isinstance(output, int) else output), dtype=torch.float64)
    grads = []
    for forward in (mlp, lambda inp: mlp_forward(mlp, inp, blocks)):
        mlp.zero_grad()
        x.grad = None
        y = forward(x)
        loss = (y * w).sum()
        with op_log() as log:
            loss.backward()
        ops = [str(f.overloadpacket) for f in log.funcs]
        grads.append((y.detach(), x.grad.clone(), [p.grad.clone() for p in mlp.parameters()], ops))
    (want_y, want_x, want_p, stock_ops), (got_y, got_x, got_p, ops) = grads
    torch.testing.assert_close(got_y, want_y, rtol=1e-12, atol=0.0)
    torch.testing.assert_close(got_x, want_x, rtol=1e-12, atol=1e-12)
    for got, want in zip(got_p, want_p, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    assert "aten.sum" in stock_ops and ops.count("aten.mv") == 3
    assert ops.count("aten.sum") == (0 if blocks == 1 else 3)  # the blocks added row by row, not a column sum


def test_mlp_forward_rejects_uneven_blocks():
    with pytest.raises(ValueError, match="5 rows is not 2 equal blocks"):
        mlp_forward(MLP(3, 2, (4,)), torch.zeros(5, 3), blocks=2)


def test_the_encoders_output_bias_and_the_biases_of_unchanged_states_get_no_gradient():
    """Gradient rows that are exact negatives across Δφ's two ends cancel exactly, in float32 as it trains."""
    torch.manual_seed(0)
    encoder = SkillEncoder(30, 2, (256, 128, 64))
    s = torch.randn(1001, 30) * 3.0
    moved = s + 0.05 * torch.randn_like(s)
    output_bias = encoder.mlp[len(encoder.mlp) - 1].bias
    for s_next in (moved, s.clone()):
        encoder.zero_grad()
        (encoder.transition(s, s_next) * torch.randn(1001, 2) * 50.0).sum().backward()
        assert torch.count_nonzero(output_bias.grad) == 0
    # s′ = s: Δφ does not depend on any bias.
    for layer in encoder.mlp:
        if isinstance(layer, torch.nn.Linear):
            assert torch.count_nonzero(layer.bias.grad) == 0


def test_checkpoints_have_the_stock_layout_and_load_into_either_path(tmp_path, monkeypatch):
    fast = _runner(_cfg("ours", "adaptive", 8e-3, fast=True), "cpu")
    _train({"fast": fast}, monkeypatch)
    path = tmp_path / "model.pt"
    fast.save(path)
    saved = torch.load(path, weights_only=False)
    for key in ("optimizer_state_dict", "encoder_optimizer_state_dict", "lagrange_optimizer_state_dict"):
        (group,) = saved[key]["param_groups"]
        assert isinstance(group["lr"], float) and group["fused"] is None and group["capturable"] is False, key
        assert all(s["step"].device.type == "cpu" for s in saved[key]["state"].values()), key
    assert saved["optimizer_state_dict"]["param_groups"][0]["lr"] == fast.alg.learning_rate
    for flag in (False, True):
        other = _runner(_cfg("ours", "adaptive", 8e-3, fast=flag), "cpu")
        other.load(path)
        assert other.alg.learning_rate == fast.alg.learning_rate
        group = other.alg.optimizer.param_groups[0]
        if flag:
            # The fast path's learning rate is a device tensor that fused Adam reads.
            assert isinstance(group["lr"], torch.Tensor) and group["fused"]
            assert float(group["lr"]) == fast.alg.learning_rate
        for key, value in _weights(fast).items():
            torch.testing.assert_close(_weights(other)[key], value, rtol=0.0, atol=0.0, msg=key)
        _train({"other": other}, monkeypatch)  # the loaded optimisers step


@pytest.mark.parametrize("fast, path", [(True, "fast"), (False, "stock")])
def test_tf32_updates_hold_for_the_updates_only(fast, path):
    """The setting is torch's CUDA one, so the CPU can check where it holds; the path names TF32 on CUDA only."""
    runner = _runner(_cfg("ours", "adaptive", 8e-3, fast=fast, tf32=True), "cpu")
    matmul = torch.backends.cuda.matmul
    before, seen = matmul.fp32_precision, {}

    @contextlib.contextmanager
    def timer(name):
        seen[name] = matmul.fp32_precision
        yield

    runner.alg.stage_timer = timer
    _collect(runner, seed=0)
    runner.alg.update()
    assert before != "tf32"
    assert seen == {"encoder_reward": before, "ppo_update": "tf32", "encoder_update": "tf32"}
    assert matmul.fp32_precision == before
    assert runner.alg.update_path == path


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a CUDA device")
@pytest.mark.parametrize("method, schedule, desired_kl", CASES)
def test_cuda_graphs_match_the_stock_path(method, schedule, desired_kl, monkeypatch, recwarn):
    runners = {name: _runner(_cfg(method, schedule, desired_kl, fast=fast), "cuda")
               for name, fast in (("stock", False), ("graphed", True))}
    runs = _train(runners, monkeypatch, hooked=("stock",))
    weights = {name: _weights(r) for name, r in runners.items()}
    # No capture fell back to eager steps, and autograd never fed a gradient across streams.
    assert not [str(w.message) for w in recwarn if "captur" in str(w.message) or "AccumulateGrad" in str(w.message)]
    assert runners["graphed"].alg.update_path == "fast, graphed, overlapped"
    # Against the stock path the CUDA kernels differ (rsl-rl's foreach Adam and the plain encoder loop's
    # shapes against fused Adam), so rounding differs from the first step on. The first update agrees as on
    # the CPU. In the second, the LSD and METRA encoder losses, means of ±z·Δφ terms (|z| up to 50) that
    # cancel to about 1, came 8.5e-5 and 4.9e-4 apart (H100, 2026-12-15), so they are held to 2e-3 there.
    _assert_same_training(runs["stock"], runs["graphed"], weights["stock"], weights["graphed"], atol=1e-5,
                          later_loss_atol=2e-3)
    graphed, stock = runners["graphed"].alg, runners["stock"].alg
    assert math.isclose(graphed.learning_rate, stock.learning_rate, rel_tol=1e-6)
    assert math.isclose(float(graphed.lagrange.value), float(stock.lagrange.value), rel_tol=1e-5)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a CUDA device")
def test_a_graphed_step_replays_one_capture_per_mini_batch_size_as_the_eager_step_runs():
    from csd.learn.sync_free import MiniBatchStep, fused_adam

    torch.manual_seed(0)
    layers = {name: torch.nn.Linear(4, 3).cuda() for name in ("eager", "graphed")}
    layers["graphed"].load_state_dict(layers["eager"].state_dict())
    steps, calls = {}, {"eager": 0, "graphed": 0}
    for name, layer in layers.items():
        graph = name == "graphed"
        opt = fused_adam(layer.parameters(), 1e-2, capturable=graph)
        sums = torch.zeros((), device="cuda")

        def step(batch, name=name, layer=layer, opt=opt, sums=sums):
            calls[name] += 1
            loss = layer(batch[:, :4]).sub(batch[:, 4:]).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums.add_(loss.detach())

        steps[name] = (MiniBatchStep(step, list(layer.parameters()), [opt], [sums], graph=graph), sums)
    data = torch.randn(160, 7, device="cuda")
    for _ in range(4):
        order = torch.randperm(160, device="cuda")
        for i in range(3):  # mini-batches of 53, 53 and 54 rows
            index = order[i * 160 // 3 : (i + 1) * 160 // 3]
            for step, _ in steps.values():
                step(data, index)
    assert steps["graphed"][0].graphed and not steps["eager"][0].graphed
    # The graphed step ran on the host only to warm up and capture, once per mini-batch size.
    assert calls == {"eager": 12, "graphed": 2 * (WARMUP_STEPS + 1)}
    torch.testing.assert_close(steps["graphed"][1], steps["eager"][1], rtol=1e-6, atol=1e-6)
    for a, b in zip(layers["eager"].parameters(), layers["graphed"].parameters()):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a CUDA device")
def test_the_graphed_updates_are_queued_without_a_host_sync(anymal_runner):
    """The second update's PPO and encoder steps are queued with torch's sync debugging set to raise: a
    sync there would hold the encoder update's queueing until the PPO update has run, and so take away
    their overlap. (The first update captures its graphs.)"""
    runner = anymal_runner("cuda:0")
    alg, checked = runner.alg, []

    @contextlib.contextmanager
    def strict(name):
        if name not in ("ppo_update", "encoder_update") or not alg.update_path.startswith("fast, graphed"):
            yield
            return
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")
        try:
            yield
        finally:
            torch.cuda.set_sync_debug_mode("default")
        checked.append(name)

    alg.stage_timer = strict
    runner.learn(2)
    assert alg.update_path.startswith("fast, graphed, overlapped")
    assert checked == ["ppo_update", "encoder_update"]


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a CUDA device")
def test_a_step_that_cannot_be_captured_runs_eagerly_and_random_draws_still_work():
    from csd.learn.sync_free import MiniBatchStep, fused_adam

    torch.manual_seed(0)
    weights = {name: torch.nn.Linear(4, 1).cuda() for name in ("eager", "fallback")}
    weights["fallback"].load_state_dict(weights["eager"].state_dict())
    steps = {}
    for name, layer in weights.items():
        opt = fused_adam(layer.parameters(), 1e-2, capturable=name == "fallback")

        def step(batch, layer=layer, opt=opt, sync=name == "fallback"):
            loss = layer(batch).square().mean()
            if sync:
                loss.item()  # a host read: capture fails on it
            opt.zero_grad()
            loss.backward()
            opt.step()

        steps[name] = MiniBatchStep(step, list(layer.parameters()), [opt], [], graph=name == "fallback")
    data = torch.randn(32, 4, device="cuda")
    index = torch.arange(16, device="cuda")
    with pytest.warns(RuntimeWarning, match="could not be captured"):
        steps["fallback"](data, index)
    steps["eager"](data, index)
    assert not steps["fallback"].graphed
    torch.randn(8, device="cuda")  # raised "Offset increment outside graph capture" before the generator was reset
    for _ in range(3):
        for s in steps.values():
            s(data, index)
    for a, b in zip(weights["eager"].parameters(), weights["fallback"].parameters()):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)
