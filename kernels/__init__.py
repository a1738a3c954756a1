"""Warp kernels of the vectorized ANYmal-C environment, one host launcher each.

Every kernel runs one thread per world (``world_count`` rows), but the contact-force reduction, which runs
one per (world, contact group); each takes plain warp arrays (never Newton objects) and writes only into buffers the caller preallocated, so every launcher can be captured in a
CUDA graph. The env's kernels take the run's constants as one :class:`kernels.constants.RunConstants` and the
buffers of :mod:`kernels.data` bound by name (:func:`kernels.constants.launch`); the scene's
(:mod:`kernels.contacts`) take the arrays their launchers are given.

* :mod:`kernels.layout` — joint, coordinate and degree-of-freedom counts and contact groups, defined once.
* :mod:`kernels.constants` — the run's constants and the launch that binds buffers by name.
* :mod:`kernels.data` — the buffers the kernels bind, each with its shape, dtype and units.
* :mod:`kernels.pd` — actions → joint targets, joint-space PD torques.
* :mod:`kernels.observations` — named observation layouts and their packing.
* :mod:`kernels.rewards` — the named extrinsic reward terms.
* :mod:`kernels.terminations` — time-outs, base contact and non-finite worlds.
* :mod:`kernels.reset` — masked, seeded reset of the worlds that are done.
* :mod:`kernels.contacts` — the scene's contact force per contact group and its solver overflow bits.
"""
