"""Warp kernels of the vectorized ANYmal-C environment, one host launcher each.

Every kernel runs one thread per world over per-world 2-D views (``world_count`` rows), takes
plain warp arrays (never Newton objects), writes only into buffers the caller preallocated and
passes scalar parameters as kernel arguments, so every launcher can be captured in a CUDA graph.

* :mod:`kernels.pd` — actions → joint targets, joint-space PD torques.
* :mod:`kernels.observations` — named observation layouts and their packing.
* :mod:`kernels.rewards` — the named extrinsic reward terms.
* :mod:`kernels.terminations` — time-outs, base contact and non-finite worlds.
* :mod:`kernels.reset` — masked, seeded reset of the worlds that are done.
"""
