"""The vectorized ANYmal-C env on the CPU device: zero-copy views, shapes, determinism, standing,
masked resets, skills and bad configuration."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
import warp as wp

from csd.config import ControlConfig, EnvConfig
from csd.env.anymal import AnymalEnv
from csd.goal import yaw_of_quat
from kernels import observations as obs_k
from kernels import rewards

STATE = obs_k.slices(obs_k.STATE_FIELDS)


def _env(num_envs: int = 4, **kw) -> AnymalEnv:
    return AnymalEnv(EnvConfig(num_envs=num_envs, **kw), skill_dim=2, device="cpu", seed=3)


def _rollout(env: AnymalEnv, steps: int, seed: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        a = torch.rand(env.num_envs, 12, generator=g) * 2 - 1
        obs, rew, done, extras = env.step(a)
        out.append(torch.cat([obs["policy"], obs["critic"], obs["state"], rew[:, None], done[:, None],
                              extras["next_state"]], dim=1).clone())
    return out


@pytest.fixture(scope="module")
def env() -> AnymalEnv:
    return _env()


def test_step_returns_views_refilled_in_place(env):
    """Nothing is copied out of warp: the rewards, dones and extras alias the env's buffers, the actions
    land in the one the kernels read, and the observations alternate between two sets of buffers."""
    a = torch.rand(env.num_envs, 12) - 0.5
    ptrs = []
    for _ in range(3):
        obs, rew, done, extras = env.step(a)
        assert obs is env.get_observations()
        ptrs.append({k: v.data_ptr() for k, v in obs.items()})
    assert torch.equal(wp.to_torch(env.d.actions), a)
    assert rew.data_ptr() == env.d.reward.ptr and done.data_ptr() == env.d.done.ptr
    assert extras["time_outs"].data_ptr() == env.d.time_out.ptr
    assert extras["next_state"].data_ptr() == env.d.next_state.ptr
    assert env.episode_length_buf.data_ptr() == env.d.episode_length.ptr
    assert ptrs[2] == ptrs[0] and all(ptrs[1][k] != p for k, p in ptrs[0].items())
    # the scene's 2-D views alias Newton's state
    assert env.scene.joint_q_2d.ptr == env.scene.state.joint_q.ptr


def test_observation_shapes_and_groups(env):
    obs = env.get_observations()
    assert obs["policy"].shape == (4, obs_k.POLICY_DIM + 2)
    assert obs["critic"].shape == (4, obs_k.CRITIC_DIM + 2)
    assert obs["state"].shape == (4, obs_k.STATE_DIM)
    assert obs["skill"].shape == (4, 2)
    assert torch.equal(obs["policy"][:, -2:], obs["skill"])


def test_random_actions_no_nan_and_deterministic():
    """Random actions through an episode end (the time-out at step 20, and any fall): finite, the same twice."""
    envs = [_env(episode_length=20) for _ in range(2)]
    a, b = (_rollout(e, 30, seed=0) for e in envs)
    for x, y in zip(a, b, strict=True):
        assert torch.isfinite(x).all()
        assert torch.equal(x, y)
    assert [int(e.d.nonfinite_count.numpy()[0]) for e in envs] == [0, 0]


def test_previous_observation_survives_the_next_step(env):
    first = env.get_observations()
    kept = first["policy"].clone()
    env.step(torch.zeros(env.num_envs, 12))
    assert torch.equal(first["policy"], kept), "the TensorDict rsl-rl holds must not change under it"


def test_zero_actions_stand_for_a_whole_episode():
    env = _env(num_envs=2, episode_length=120)  # 2.4 s: landed from the spawn height after about 25 steps
    heights = []
    for t in range(env.max_episode_length):
        _, rew, done, extras = env.step(torch.zeros(2, 12))
        heights.append(extras["next_state"][:, STATE["base_pos"]][:, 2].clone())
        if t < env.max_episode_length - 1:
            assert not done.any(), f"terminated at step {t}"
    assert done.all() and extras["time_outs"].all(), "the episode's last step ends it by time-out"
    h = torch.stack(heights[25:])
    assert h.min() > 0.45 and h.max() < 0.6


def test_reward_terms_are_named_columns_that_sum_to_the_reward(env):
    _, rew, _, extras = env.step(torch.zeros(env.num_envs, 12))
    terms = wp.to_torch(env.d.terms)
    assert terms.shape == (env.num_envs, len(rewards.TERMS))
    torch.testing.assert_close(terms.sum(1), rew)
    for name in rewards.TERMS:
        assert f"/episode_reward/{name}" in extras["log"]
    assert "/episode/distance_mean" in extras["log"]
    assert float(extras["log"]["/solver/overflow_worlds_max"]) == 0.0


def test_episode_log_is_the_mean_over_the_worlds_that_ended():
    env = _env(num_envs=6, episode_length=4, spawn_xy_range=0.3)
    g = torch.Generator().manual_seed(5)
    env.episode_length_buf.copy_(torch.tensor([0, 1, 2, 3, 1, 2], dtype=env.episode_length_buf.dtype))
    terms = wp.to_torch(env.d.terms)
    for step in range(2):
        before = env.state_dict()
        _, _, done, extras = env.step(torch.rand(env.num_envs, 12, generator=g) - 0.5)
        assert 0 < done.sum() < env.num_envs, step  # a mix of ended and running worlds
        ended = done > 0
        # This step's terms complete the ended episodes' sums (the reset cleared them after the log).
        sums = before["episode_sums"] + terms
        length = before["episode_length"].float() + 1
        time_out = extras["time_outs"]
        xy = extras["next_state"][:, STATE["base_pos"]][:, :2] - before["spawn_xy"]
        dist = torch.linalg.norm(xy[ended], dim=1)
        log = extras["log"]
        for i, name in enumerate(rewards.TERMS):
            torch.testing.assert_close(log[f"/episode_reward/{name}"], sums[ended, i].mean(), msg=name)
        torch.testing.assert_close(log["/episode/distance_mean"], dist.mean())
        torch.testing.assert_close(log["/episode/distance_max"], dist.max())
        torch.testing.assert_close(log["/episode/length_mean"], length[ended].mean())
        torch.testing.assert_close(log["/episode/fall_fraction"], 1.0 - time_out[ended].float().mean())
    assert float(log["/solver/overflow_worlds_max"]) == 0.0


def test_contact_gap_and_buffer_sizes_change_cost_not_dynamics():
    """Newton's default gap (0.1 m) and the worst-case buffers against the defaults: fewer contacts,
    smaller buffers, the same trajectory bit for bit."""
    g = torch.Generator().manual_seed(2)
    actions = [(torch.rand(4, 12, generator=g) - 0.5) * 6 for _ in range(12)]  # flailing: many contacts
    states, contacts, rows = {}, {}, {}
    base = EnvConfig(num_envs=4)
    wide = dataclasses.replace(base.scene, contact_gap=0.1, contact_capacity=0, constraint_capacity=0)
    for name, scene in (("wide", wide), ("default", base.scene)):
        env = AnymalEnv(dataclasses.replace(base, scene=scene), device="cpu")
        out, n = [], 0
        for a in actions:
            obs, _, _, _ = env.step(a)
            out.append(obs["state"].clone())
            n += int(env.scene.solver.mjw_data.nacon.numpy()[0])
        states[name], contacts[name] = torch.stack(out), n
        rows[name] = env.scene.max_constraints_per_world
        assert not env.scene.overflow_bits.numpy().any(), name
    assert contacts["default"] < contacts["wide"] / 2, contacts
    assert rows["default"] < rows["wide"] / 2, rows
    assert torch.equal(states["default"], states["wide"])


def test_overflow_counts_full_buffers_not_iteration_limits():
    base = EnvConfig(num_envs=2)
    g = torch.Generator().manual_seed(4)
    flailing = [(torch.rand(2, 12, generator=g) - 0.5) * 6 for _ in range(6)]
    # One solver and one line-search iteration: the limits are hit, the buffers are not full.
    limited = AnymalEnv(dataclasses.replace(base, scene=dataclasses.replace(base.scene, solver_iterations=1,
                                                                            ls_iterations=1)), device="cpu")
    for a in flailing:
        _, _, _, extras = limited.step(a)
    assert int(limited.scene.observables.overflow.numpy().max()) != 0, "the limits were not hit: no test"
    assert not limited.scene.overflow_bits.numpy().any()
    # Two contacts for four feet on the ground (landed from the spawn height after about 10 steps).
    small = AnymalEnv(dataclasses.replace(base, scene=dataclasses.replace(base.scene, contact_capacity=2)), device="cpu")
    for _ in range(20):
        _, _, _, extras = small.step(torch.zeros(2, 12))
    assert small.scene.overflow_bits.numpy().any()
    assert float(extras["log"]["/solver/overflow_worlds_max"]) == 2.0


def _per_world(env: AnymalEnv) -> dict[str, torch.Tensor]:
    """The env's state, each entry as one row per world (the scene's flat joint and body arrays too)."""
    n = env.num_envs
    return {k: v.reshape(n, v.numel() // n) for k, v in env.state_dict().items() if v.numel() % n == 0}


def test_the_worlds_whose_episode_ends_are_reset_alone():
    """Worlds 1 and 3 brought to the last step of their episode: after it they alone are back at a new
    spawn pose with cleared episode buffers; every buffer of the others is as in a twin env left alone."""
    g = torch.Generator().manual_seed(6)
    actions = [torch.rand(4, 12, generator=g) - 0.5 for _ in range(6)]
    env, twin = _env(num_envs=4, spawn_xy_range=0.5), _env(num_envs=4, spawn_xy_range=0.5)
    for a in actions[:5]:
        env.step(a)
        twin.step(a)
    mask = torch.tensor([False, True, False, True])
    env.episode_length_buf[mask] = env.max_episode_length - 1
    _, _, done, extras = env.step(actions[5])
    twin.step(actions[5])
    assert done.bool().tolist() == mask.tolist() and extras["time_outs"].bool().tolist() == mask.tolist()
    got, kept = _per_world(env), _per_world(twin)
    for name in got:
        assert torch.equal(got[name][~mask], kept[name][~mask]), name
    q = got["scene.joint_q"]
    assert not torch.equal(q[mask], kept["scene.joint_q"][mask])
    torch.testing.assert_close(q[mask, 2], torch.full((2,), env.cfg.spawn_height))
    assert torch.equal(q[mask, :2], got["spawn_xy"][mask]) and not torch.equal(got["spawn_xy"], kept["spawn_xy"])
    assert torch.all(got["episode_length"][mask] == 0) and torch.all(got["episode_sums"][mask] == 0)
    assert torch.equal(got["reset_count"][mask], kept["reset_count"][mask] + 1)
    assert torch.equal(env.get_observations()["state"][~mask], twin.get_observations()["state"][~mask])


def test_base_contact_termination_is_switchable():
    # Put the robot on its back, base on the ground: only a switched-on termination ends the episode.
    for on in (True, False):
        env = _env(num_envs=1, terminate_on_base_contact=on)
        q = wp.to_torch(env.scene.joint_q_2d)
        q[0, 2] = 0.12
        q[0, 3:7] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # (x, y, z, w): half a turn about x
        env.scene.reset_worlds(wp.array([True], dtype=wp.bool, device="cpu"))
        ended = False
        for _ in range(10):
            _, _, done, extras = env.step(torch.zeros(1, 12))
            ended |= bool(done.any() and not extras["time_outs"].any())
        assert ended == on


@pytest.mark.parametrize(
    "bad, field",
    [
        (lambda: ControlConfig(substeps=0), "substeps"),
        (lambda: ControlConfig(kp=-1.0), "kp"),
        (lambda: EnvConfig(reward_terms=("energy", "speed"), reward_weights=(1.0, 1.0)), "reward_terms"),
    ],
)
def test_bad_configuration_is_a_clear_error(bad, field):
    with pytest.raises(ValueError, match=field):
        bad()


def test_sim_dt_must_match_the_scene():
    cfg = EnvConfig(num_envs=1, control=dataclasses.replace(ControlConfig(), sim_dt=0.005))
    with pytest.raises(ValueError, match="sim_dt"):
        AnymalEnv(cfg)


def test_the_skill_hook_draws_for_every_world_then_for_the_reset_ones():
    """A reset world gets a new skill from the hook, the others keep theirs, and the observations of the
    step that ended the episode keep the skill it was taken under."""
    env = _env(num_envs=3)
    calls = []

    def hook(mask: torch.Tensor, z: torch.Tensor) -> None:
        calls.append(mask.clone())
        z[mask] = float(len(calls))

    env.set_skill_hook(hook)
    assert calls[0].all() and torch.all(env.get_observations()["skill"] == 1.0)
    env.episode_length_buf[1] = env.max_episode_length - 1  # world 1 times out at the next step
    held = env.get_observations()
    obs, _, done, extras = env.step(torch.zeros(3, 12))
    assert done.tolist() == [0.0, 1.0, 0.0] and extras["time_outs"].tolist() == [0.0, 1.0, 0.0]
    assert [m.tolist() for m in calls[1:]] == [[False, True, False]]
    assert torch.all(held["skill"] == 1.0), "the ended step keeps the skill it was taken under"
    assert torch.equal(obs["skill"][:, 0], torch.tensor([1.0, 2.0, 1.0]))
    assert torch.equal(obs["policy"][:, -2:], obs["skill"])


def test_a_non_finite_world_is_reset_alone_counted_and_recovers():
    env, twin = _env(num_envs=3), _env(num_envs=3)
    for _ in range(3):
        env.step(torch.zeros(3, 12))
        twin.step(torch.zeros(3, 12))
    wp.to_torch(env.scene.joint_qd_2d)[1, 7] = float("nan")
    _, rew, done, extras = env.step(torch.zeros(3, 12))
    twin_obs, _, _, _ = twin.step(torch.zeros(3, 12))
    assert done.tolist() == [0.0, 1.0, 0.0] and extras["time_outs"].tolist() == [0.0, 0.0, 0.0]
    assert int(env.d.nonfinite_count.numpy()[0]) == 1
    assert torch.isfinite(rew).all()
    kept = [0, 2]
    assert torch.equal(env.get_observations()["state"][kept], twin_obs["state"][kept]), "other worlds untouched"
    for _ in range(20):
        obs, rew, done, _ = env.step(torch.zeros(3, 12))
        assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
        assert not done.any()
    assert int(env.d.nonfinite_count.numpy()[0]) == 1


class _Draws:
    """A skill hook with its own random stream, whose state a test can save and restore."""

    def __init__(self) -> None:
        self.g = torch.Generator().manual_seed(9)

    def __call__(self, mask: torch.Tensor, z: torch.Tensor) -> None:
        z.copy_(torch.where(mask[:, None], torch.randn(z.shape, generator=self.g) * 5.0, z))


def _record(env: AnymalEnv, actions: list[torch.Tensor]) -> list[torch.Tensor]:
    out = [torch.cat([env.get_observations()[k] for k in ("policy", "critic", "state", "skill")], dim=1).clone()]
    for a in actions:
        obs, rew, done, extras = env.step(a)
        log = torch.stack([torch.as_tensor(v) for v in extras["log"].values()])
        out.append(torch.cat([obs[k] for k in ("policy", "critic", "state", "skill")] + [
            rew[:, None], done[:, None], extras["time_outs"][:, None], extras["next_state"],
            log.expand(env.num_envs, -1)], dim=1).clone())
    return out


def test_a_loaded_state_continues_the_episodes_exactly():
    """N steps, state_dict, M more steps, against a fresh env that loads the state and takes the same M
    steps: the same observations, rewards, dones and logs bit for bit, through resets and new skills."""
    cfg = dict(num_envs=3, episode_length=6, spawn_xy_range=0.4)
    g = torch.Generator().manual_seed(1)
    actions = [torch.rand(3, 12, generator=g) - 0.5 for _ in range(17)]
    env, draws = _env(**cfg), _Draws()
    env.set_skill_hook(draws)
    _record(env, actions[:9])
    state, stream = env.state_dict(), draws.g.get_state()
    expected = _record(env, actions[9:])

    resumed, resumed_draws = _env(**cfg), _Draws()
    resumed.set_skill_hook(resumed_draws)
    resumed.load_state_dict(state)
    resumed_draws.g.set_state(stream)
    got = _record(resumed, actions[9:])
    for t, (x, y) in enumerate(zip(expected, got, strict=True)):
        assert torch.equal(x, y), f"step {t} after the load"
    assert not torch.equal(expected[-1], _record(_env(**cfg), actions[9:])[-1]), "a fresh env differs: no test"


def test_the_state_is_small_and_refused_for_another_env():
    env = _env(num_envs=2)
    state = env.state_dict()
    per_world = sum(v.numel() * v.element_size() for v in state.values()) / env.num_envs
    assert per_world * 4096 < 8e6, f"{per_world:.0f} bytes per world"
    with pytest.raises(ValueError, match="shape"):
        _env(num_envs=3).load_state_dict(state)
    with pytest.raises(ValueError, match="entries"):
        env.load_state_dict({k: v for k, v in state.items() if k != "skill"})


def test_reset_starts_every_episode_again():
    env = _env(num_envs=2, spawn_xy_range=0.5)
    first = wp.to_torch(env.scene.joint_q_2d).clone()
    for _ in range(3):
        env.step(torch.rand(2, 12) - 0.5)
    obs = env.reset()
    assert obs is env.get_observations()
    assert torch.all(env.episode_length_buf == 0)
    q = wp.to_torch(env.scene.joint_q_2d)
    torch.testing.assert_close(q[:, 2], torch.full((2,), env.cfg.spawn_height))
    assert not torch.equal(q, first), "each reset draws a new spawn"


def test_rewind_spawns_what_a_fresh_env_spawns():
    fresh = _env(num_envs=2, spawn_xy_range=0.5)
    constructed = wp.to_torch(fresh.scene.joint_q_2d).clone()
    first = fresh.reset()["state"].clone()
    env = _env(num_envs=2, spawn_xy_range=0.5)
    for _ in range(2):
        env.reset()
        env.step(torch.rand(2, 12) - 0.5)
    assert not torch.equal(env.reset()["state"], first)
    env.rewind(0)
    torch.testing.assert_close(wp.to_torch(env.scene.joint_q_2d), constructed, rtol=0, atol=0)
    torch.testing.assert_close(env.reset()["state"], first, rtol=0, atol=0)
    env.rewind(1)
    torch.testing.assert_close(env.get_observations()["state"], first, rtol=0, atol=0)


def test_set_skills_holds_the_skills_through_resets():
    """Evaluation's way in: every world takes its row of z at once (in the observations too), and a world that
    resets keeps it."""
    env = _env(num_envs=3)
    z = torch.tensor([[1.0, -2.0], [3.0, 4.0], [-5.0, 0.5]])
    obs = env.set_skills(z)
    assert torch.equal(obs["skill"], z) and torch.equal(obs["policy"][:, -2:], z)
    env.episode_length_buf[1] = env.max_episode_length - 1  # world 1 times out at the next step
    obs, _, done, _ = env.step(torch.zeros(3, 12))
    assert done.tolist() == [0.0, 1.0, 0.0]
    assert torch.equal(obs["skill"], z) and torch.equal(env.reset()["skill"], z)


def test_the_pd_loop_drives_newtons_joints_to_the_targets_the_actions_declare():
    """``action_meaning`` is what the PD loop tracks: in free fall (spawned 2 m up, no contact for the 0.42 s of the
    test) each of Newton's joints, read through the scene's canonical index map, settles at
    offset + scale · action, from the nominal pose 0.1 to 0.3 rad away (the legs swing about it for 0.4 s)."""
    env = _env(num_envs=2, spawn_height=2.0)
    meaning = env.action_meaning
    assert meaning.target == "joint_position" and meaning.scale == env.cfg.control.action_scale
    g = torch.Generator().manual_seed(5)
    a = (torch.rand(2, 12, generator=g) * 0.4 + 0.2) * torch.where(torch.rand(2, 12, generator=g) < 0.5, -1.0, 1.0)
    target = torch.tensor(meaning.offset) + meaning.scale * a
    joints = lambda: wp.to_torch(env.scene.joint_q_2d)[:, wp.to_torch(env.scene.joint_q_index).long()]  # noqa: E731
    assert (joints() - target).abs().min() > 0.09
    for _ in range(21):
        env.step(a)
    torch.testing.assert_close(wp.to_torch(env.d.q_target), target, rtol=0.0, atol=1e-6)
    assert float(wp.to_torch(env.d.contact_force).abs().max()) == 0.0  # still falling: nothing but the PD acts
    torch.testing.assert_close(joints(), target, rtol=0.0, atol=0.02)


@pytest.mark.parametrize("unique_quat", [False, True])
def test_a_base_turning_through_yaw_pi_keeps_its_quaternion_continuous_unless_kept_unique(unique_quat):
    """In flight (spawned 2 m up) a base spinning at 3 rad/s about z from yaw π − 0.1 crosses ±π in its second step."""
    env = _env(num_envs=1, spawn_height=2.0, spawn_yaw_range=0.0, unique_quat=unique_quat)
    half = 0.5 * (torch.pi - 0.1)
    wp.to_torch(env.scene.joint_q_2d)[0, 3:7] = torch.tensor([0.0, 0.0, math.sin(half), math.cos(half)])
    wp.to_torch(env.scene.joint_qd_2d)[0, 3:6] = torch.tensor([0.0, 0.0, 3.0])
    quats = torch.stack([env.step(torch.zeros(1, 12))[0]["state"][0, STATE["base_quat"]].clone() for _ in range(5)])
    yaw = yaw_of_quat(quats)
    assert yaw[0] > 3.0 and -3.0 < yaw[-1] < -2.5, "the base turned through ±π"
    steps = torch.linalg.vector_norm(quats.diff(dim=0), dim=1)
    if unique_quat:
        assert steps.max() > 1.9 and (quats[:, 3] >= 0).all()
    else:
        assert steps.max() < 0.1 and quats[-1, 3] < 0, "the simulator's quaternion, on through the other cover"
