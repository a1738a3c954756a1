"""Constrained skill discovery for legged robots on Newton + Warp + rsl-rl."""
