"""The env on CUDA: the captured physics graph stands the robot, matches the CPU path, and the
torch views stay zero-copy. Skipped without CUDA."""

from __future__ import annotations

import pytest
import torch
import warp as wp

from csd.config import EnvConfig
from csd.env.anymal import AnymalEnv
from kernels import observations as obs_k

pytestmark = [pytest.mark.gpu, pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")]
STATE = obs_k.slices(obs_k.STATE_FIELDS)


def test_step_replays_the_captured_physics_and_returns_views():
    """The physics of a step is the graph captured at construction (the Python ``simulate`` runs only
    with ``use_graph`` off), and the step's tensors are CUDA views of the env's buffers, refilled in place."""
    env = AnymalEnv(EnvConfig(num_envs=64), device="cuda:0")
    calls, simulate = [], env.simulate

    def counted() -> None:
        calls.append(1)
        simulate()

    env.simulate = counted
    a = torch.rand(env.num_envs, 12, device="cuda:0") - 0.5
    start = env.get_observations()["state"].clone()
    ptrs = []
    for use_graph in (True, True, False):
        env.use_graph = use_graph
        obs, rew, _, extras = env.step(a)
        ptrs.append(obs["policy"].data_ptr())
        if len(ptrs) == 1:
            assert not calls and not torch.equal(extras["next_state"], start), "the graph moved the worlds"
    assert len(calls) == 1
    assert obs["policy"].device.type == "cuda" and rew.data_ptr() == env.d.reward.ptr
    assert torch.equal(wp.to_torch(env.d.actions), a)
    assert ptrs[2] == ptrs[0] != ptrs[1]


@wp.kernel
def _add_one(x: wp.array(dtype=wp.float32)):
    x[wp.tid()] += 1.0


def test_capture_graph_records_the_launches_of_fn():
    """The graph holds fn's launches (not an empty graph, not launches on another stream): one eager
    call and two replays add three."""
    env = AnymalEnv(EnvConfig(num_envs=4), device="cuda:0")
    x = wp.zeros(8, dtype=wp.float32, device="cuda:0")

    def fn() -> None:
        wp.launch(_add_one, dim=8, inputs=[x], device="cuda:0")

    with wp.ScopedStream(wp.stream_from_torch(torch.cuda.current_stream())):  # the stream env.step works on
        fn()
        graph = env.capture_graph(fn)
        wp.capture_launch(graph)
        wp.capture_launch(graph)
    torch.testing.assert_close(wp.to_torch(x), torch.full((8,), 3.0, device="cuda:0"))


def test_zero_actions_stand_for_an_episode_on_cuda():
    env = AnymalEnv(EnvConfig(num_envs=256), device="cuda:0")
    a = torch.zeros(env.num_envs, 12, device="cuda:0")
    ended_early = torch.zeros(env.num_envs, dtype=torch.bool, device="cuda:0")
    for t in range(env.max_episode_length - 1):
        _, _, done, extras = env.step(a)
        ended_early |= done.bool()
    assert not ended_early.any()
    z = extras["next_state"][:, STATE["base_pos"]][:, 2]
    assert z.min() > 0.45 and z.max() < 0.6
    assert not env.scene.overflow_bits.numpy().any()


def test_cuda_graph_matches_cpu_steps():
    g = torch.Generator().manual_seed(0)
    actions = [torch.rand(4, 12, generator=g) - 0.5 for _ in range(10)]
    out, dones, spawns, resets = {}, {}, {}, {}
    for device in ("cpu", "cuda:0"):
        env = AnymalEnv(EnvConfig(num_envs=4), device=device)
        spawns[device] = env.get_observations()["state"].cpu().clone()
        resets[device] = env.state_dict()["reset_count"].cpu()
        states, done = [], []
        for a in actions:
            obs, _, d, _ = env.step(a.to(device))
            states.append(obs["state"].cpu().clone())
            done.append(d.cpu().clone())
        out[device], dones[device] = torch.stack(states), torch.stack(done)
    # The same seed spawns the same worlds (the CUDA env's warm-up before its graph capture resets the
    # worlds once more, which must not advance the spawn draws).
    torch.testing.assert_close(spawns["cuda:0"], spawns["cpu"], atol=1e-5, rtol=1e-5)
    assert torch.equal(resets["cuda:0"], resets["cpu"])
    # Per step: the largest difference, and in which world and state field, so that a failure tells
    # divergence that grows step by step (rounding amplified by contacts) from a jump (a reset).
    fields = [name for name, width in obs_k.STATE_FIELDS for _ in range(width)]
    diff = (out["cuda:0"] - out["cpu"]).abs()
    report = []
    for t in range(len(actions)):
        w, k = divmod(int(diff[t].argmax()), diff.shape[-1])
        report.append(f"step {t}: {diff[t].max():.2e} (world {w}, {fields[k]})")
    assert torch.equal(dones["cuda:0"], dones["cpu"]), "a world ended on one device only:\n" + "\n".join(report)
    torch.testing.assert_close(out["cuda:0"], out["cpu"], atol=2e-3, rtol=1e-3, msg=lambda m: m + "\n" + "\n".join(report))


def test_a_loaded_state_continues_the_graphed_episodes():
    """The state is restored in place, where the captured physics graph reads it: the resumed env
    continues the saved one's episodes step for step."""
    g = torch.Generator().manual_seed(3)
    actions = [(torch.rand(4, 12, generator=g) - 0.5).cuda() for _ in range(14)]
    env = AnymalEnv(EnvConfig(num_envs=4, episode_length=5), device="cuda:0")
    for a in actions[:7]:
        env.step(a)
    state = env.state_dict()
    resumed = AnymalEnv(EnvConfig(num_envs=4, episode_length=5), device="cuda:0")
    resumed.load_state_dict(state)
    for a in actions[7:]:
        x, y = env.step(a), resumed.step(a)
        assert torch.equal(x[0]["policy"], y[0]["policy"]) and torch.equal(x[1], y[1]) and torch.equal(x[2], y[2])


def test_the_rollout_makes_no_host_sync_before_its_finiteness_check(anymal_runner, stage_marks):
    """``SkillRunner.learn``'s collection with torch's sync debugging set to raise on any synchronising call (a
    `.item()`, a device→host copy; the CPU twin in test_runner.py catches scalar reads only), from the first
    action to the rollout's one read, its finiteness check after the last step."""
    runner = anymal_runner("cuda:0")
    steps = runner.cfg["num_steps_per_env"]
    assert steps > runner.env.max_episode_length  # the rollout crosses episode ends: resets and episode logs
    runner.learn(1)  # lazily built state (normaliser buffers, the first storage slot) outside the check

    def on_enter(name: str, count: int) -> None:
        if name == "act" and count == 1:
            torch.cuda.synchronize()
            torch.cuda.set_sync_debug_mode("error")
        elif name == "check_finite" and count == steps + 1:
            torch.cuda.set_sync_debug_mode("default")

    marks = stage_marks(runner, on_enter=on_enter)
    try:
        runner.learn(1)
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert marks.counts["act"] == steps and marks.counts["check_finite"] == steps + 1