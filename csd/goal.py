"""Zero-shot goal tracking in the learned latent space (the paper's Sec. "Zero-Shot Goal-Tracking").

The skill that moves the robot from s_t to a goal is the latent displacement
z_des = φ(s_des) − φ(s_t), where s_des equals s_t except for the base position, set to the goal (x, y)
(the height is kept), and, with a goal heading, the base yaw: the orientation is rotated about the
world z axis so that its yaw becomes the goal's while roll and pitch stay. z_des is scaled down onto
the skill ball of radius R when it is longer (the policy has only seen ‖z‖ ≤ R), keeping its direction.
Recomputing it every step closes the loop: the skill shrinks as the goal nears, so the robot slows
down and stops instead of crossing the goal at the speed of the first skill. A run whose skills are unit
vectors (METRA's native prior) gets z_des normalised to unit length, as METRA's goal reaching does with
(φ(g) − φ(s)) / ‖φ(g) − φ(s)‖: its policy has only seen ‖z‖ = 1.

:class:`GoalController` is a plain ``nn.Module`` of tensor ops (it traces to ONNX and TorchScript).
"""

from __future__ import annotations

import torch
from torch import nn


def yaw_of_quat(quat: torch.Tensor) -> torch.Tensor:
    """Yaw [rad] (Z-Y-X decomposition) of quaternions (..., 4) stored (x, y, z, w); shape (...,)."""
    x, y, z, w = quat.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a ⊗ b of quaternions (..., 4) stored (x, y, z, w)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        dim=-1,
    )


def replace_yaw(quat: torch.Tensor, yaw: torch.Tensor, unique: bool = False) -> torch.Tensor:
    """The orientation ``quat`` (..., 4), (x, y, z, w), turned about world z so that its yaw is ``yaw`` (...,).

    Roll and pitch (the tilt) are unchanged because the turn is a pre-multiplication by a rotation about
    the world vertical. The turn is the shorter one (at most π), so the result is the cover of the new
    attitude nearest ``quat``, as a base turning there would integrate it; ``unique``: flipped to w ≥ 0
    instead (``EnvConfig.unique_quat``).
    """
    delta = yaw - yaw_of_quat(quat)
    half = 0.5 * torch.atan2(torch.sin(delta), torch.cos(delta))
    zero = torch.zeros_like(half)
    turn = torch.stack((zero, zero, torch.sin(half), torch.cos(half)), dim=-1)
    q = quat_multiply(turn, quat)
    return torch.where(q[..., 3:4] < 0, -q, q) if unique else q


def clip_to_radius(z: torch.Tensor, radius: float) -> torch.Tensor:
    """``z`` (B, d) scaled down to length ``radius`` where it is longer; direction kept."""
    norm = torch.linalg.vector_norm(z, dim=-1, keepdim=True)
    return z * torch.clamp(radius / norm.clamp_min(1e-12), max=1.0)


class GoalController(nn.Module):
    """z_des = clip_R(φ(s_des) − φ(s_t)) (or its unit vector) for goals (x, y) or (x, y, yaw).

    Args:
        encoder: φ, float (B, S) raw state → (B, d).
        position_columns: (start, stop) of the base position in the state (x, y first; an env's
            ``SkillEnv.base_position``).
        quat_columns: (start, stop) of the base quaternion (x, y, z, w) in the state, or ``None`` when the
            state has none (goals then carry no heading).
        radius: R, the skill radius.
        unit_length: z_des normalised to unit length instead of clipped to R.
        unique_quat: the state's quaternion is kept to w ≥ 0 (the env's ``unique_quat``), and so is s_des's.
    """

    def __init__(
        self,
        encoder: nn.Module,
        position_columns: tuple[int, int],
        quat_columns: tuple[int, int] | None,
        radius: float,
        unit_length: bool = False,
        unique_quat: bool = False,
    ) -> None:
        super().__init__()
        if position_columns[1] - position_columns[0] < 2:
            raise ValueError(f"GoalController.position_columns must span at least x, y, got {position_columns}")
        if quat_columns is not None and quat_columns[1] - quat_columns[0] != 4:
            raise ValueError(f"GoalController.quat_columns must span 4 columns (x, y, z, w), got {quat_columns}")
        if radius <= 0:
            raise ValueError(f"GoalController.radius must be > 0, got {radius}")
        self.encoder = encoder
        self.position_start = int(position_columns[0])
        self.quat_columns = quat_columns
        self.radius = float(radius)
        self.unit_length = unit_length
        self.unique_quat = unique_quat

    def desired_state(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """s_des: ``state`` (B, S) with the base x, y set to ``goal[:, :2]`` and, for (B, 3) goals, the yaw to ``goal[:, 2]``."""
        if goal.shape[-1] not in (2, 3):
            raise ValueError(f"goals must have 2 (x, y) or 3 (x, y, yaw) columns, got {goal.shape[-1]}")
        p = self.position_start
        parts = [state[:, :p], goal[:, :2].to(state.dtype), state[:, p + 2:]]
        s_des = torch.cat(parts, dim=1)
        if goal.shape[-1] == 3:
            if self.quat_columns is None:
                raise ValueError("goal headings need a state with a base quaternion; this state has none")
            q0, q1 = self.quat_columns
            quat = replace_yaw(state[:, q0:q1], goal[:, 2].to(state.dtype), self.unique_quat)
            s_des = torch.cat((s_des[:, :q0], quat, s_des[:, q1:]), dim=1)
        return s_des

    def forward(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """z_des, float (B, d), for raw states (B, S) and goals (B, 2 | 3)."""
        s_des = self.desired_state(state, goal)
        phi = self.encoder(torch.cat((s_des, state), dim=0))
        B = state.shape[0]
        if self.unit_length:
            return torch.nn.functional.normalize(phi[:B] - phi[B:], dim=-1)
        return clip_to_radius(phi[:B] - phi[B:], self.radius)
