"""The learning side: the skill-discovery objectives, their encoders, the rsl-rl PPO that adds their reward
(:mod:`csd.learn.skill_ppo`), its policy and encoder updates and the sync-free pieces they are built from."""
