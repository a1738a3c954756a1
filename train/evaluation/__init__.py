"""``csd eval``: a trained checkpoint turned into the paper's results, as JSON and PNG files.

Commands (each takes ``--checkpoint``, ``--device``, ``--out DIR``, ``--num-envs``, ``--steps``):

* ``speed`` (:mod:`.speed`): N trajectories with skills drawn from the run's skill prior; histogram of the
  episode-mean base speed over 0–3 m/s (the paper's Fig. 2), its mean, std and the fraction below 0.5 m/s.
* ``coverage`` (:mod:`.coverage`): skills on a circle with magnitudes from R/M to R (the appendix pattern;
  discrete skills: each in turn); the skills, the latent paths φ(s_t), the XY base paths; occupied
  1 m × 1 m cells and travelled distances.
* ``goal`` (:mod:`.goal`): zero-shot goal tracking with z_des = φ(s_des) − φ(s_t) (:mod:`csd.goal`), closed
  loop (or ``--open-loop``), goals from a CSV file, a ring or random, single or in sequences (ours, lsd
  and metra).
* ``compare`` (:mod:`.compare`): speed, coverage and goal metrics of several checkpoints in one table and one
  figure; ``--xy`` their XY paths on one shared scale.
* ``curves`` (:mod:`.compare`): the mean and max travelled distance per episode over training (env steps),
  from the runs' TensorBoard logs (the appendix figure), several runs in one figure.
* ``export`` (:mod:`.export`): policy, encoder and goal-tracking controller to ONNX and TorchScript
  (:mod:`csd.export`), and an inference-only checkpoint that the other commands read.

Everything about the env (ANYmal-C or the point mass) and the networks comes from the checkpoint
(:mod:`.loading`). All worlds run in parallel; more trajectories than worlds run in successive batches
(:mod:`.rollouts`). A rollout is one episode: the env is built with ``episode_length = --steps``, so no
world times out early, and samples after a world's episode ended (a fall) are masked out of every metric.
The command line is :mod:`.cli`; the figures are drawn by :mod:`tools.plots`.
"""
