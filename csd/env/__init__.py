"""The env side: the env contract (:mod:`csd.env.contract`), the ANYmal-C env on its Newton scene, the point mass,
the registry that builds one by its kind, and the skill distributions and hooks the envs draw z with.

Nothing here imports :mod:`csd.learn` (``tests/test_imports.py``).
"""
