"""Batched forward kinematics: a fused FK built from a pytorch-kinematics chain.

pytorch-kinematics is the source of truth for the chain (parsing, topology, joint data); its
``forward_kinematics_tensor`` spends its time in many tiny 4x4 products. The
fused FK here walks the same frames level by level (a Python loop over tree depth only), folds
fixed joints into constant offsets, and rotates with Rodrigues' formula written as
``R_offset (I + sin q [a]x + (1 - cos q) [a]x^2)`` with the three matrices precomputed. It
works particle axis last (``[F, 3, 4, N]``, see ``frames_particles_last``), which the
likelihood's fast path (``torchmocap.body.edge_grid``) consumes directly.
``tests/body/test_kinematics.py`` keeps it equal to pytorch-kinematics, gradients included.
"""

from __future__ import annotations

import pytorch_kinematics as pk
import torch

from torchmocap.geometry.rotations import skew

__all__ = ["FusedFK", "reference_fk", "rotate_particles_last"]


def rotate_particles_last(R: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotations particle last ``R [P, 3, 3, N]`` (e.g. ``frames_particles_last(q)[idx, :, :3]``)
    times constant vectors ``v [P, V, 3]`` -> ``[P, V, 3, N]``, as three broadcast products."""
    R = R[:, None]  # [P, 1, 3, 3, N]
    v = v[:, :, None, :, None]  # [P, V, 1, 3, 1]
    return R[:, :, :, 0] * v[:, :, :, 0] + R[:, :, :, 1] * v[:, :, :, 1] + R[:, :, :, 2] * v[:, :, :, 2]


class FusedFK(torch.nn.Module):
    """Forward kinematics of selected links for a batch of configurations.

    Args:
        chain: a pytorch-kinematics chain.
        dof_names: the column order of ``q`` (may differ from the chain's own order).
        link_names: the links whose world poses are returned, in this order.
    """

    def __init__(self, chain: pk.Chain, dof_names: list[str], link_names: list[str]):
        super().__init__()
        col = {n: i for i, n in enumerate(dof_names)}
        chain_dofs = chain.get_joint_parameter_names()
        if sorted(chain_dofs) != sorted(dof_names):
            raise ValueError(f"chain DOFs {chain_dofs} differ from {dof_names}")
        root = chain.find_frame(chain.get_frame_names(exclude_fixed=False)[0])
        eye = torch.eye(4, dtype=torch.float64)

        # Walk the frame tree breadth first; fold fixed frames into their children's offsets.
        frames = []  # (name, parent_index, static 4x4, dof column or -1, axis, is_revolute)
        queue = [(root, -1, eye)]
        while queue:
            frame, parent, carried = queue.pop(0)
            m = lambda t: eye if t is None else t.get_matrix()[0].to(torch.float64)  # noqa: E731
            static = carried @ m(frame.link.offset) @ m(frame.joint.offset)
            jtype = frame.joint.joint_type
            if jtype == "fixed" and parent != -1:
                for child in frame.children:
                    queue.append((child, parent, static))
                continue
            index = len(frames)
            if parent == -1:
                frames.append((frame.name, -1, static, -1, torch.zeros(3, dtype=torch.float64), False))
            else:
                axis = frame.joint.axis.to(torch.float64).reshape(3)
                frames.append((frame.name, parent, static, col[frame.joint.name], axis, jtype == "revolute"))
            for child in frame.children:
                queue.append((child, index, eye))
        names = [f[0] for f in frames]
        missing = [n for n in link_names if n not in names]
        if missing:
            raise ValueError(f"links {missing} are not movable frames of the chain")

        depth = [0] * len(frames)
        for i, f in enumerate(frames):
            if f[1] >= 0:
                depth[i] = depth[f[1]] + 1
        self.num_levels = max(depth)
        # frames are breadth first, so each level is a contiguous run of indices
        self._level_bounds = []
        for d in range(1, self.num_levels + 1):
            idx = [i for i in range(len(frames)) if depth[i] == d]
            self._level_bounds.append((idx[0], idx[-1] + 1))
            assert idx == list(range(idx[0], idx[-1] + 1))

        A = torch.stack([f[2][:3, :3] for f in frames])
        B = torch.stack([f[2][:3, :3] @ skew(f[4]) for f in frames])
        C = torch.stack([f[2][:3, :3] @ skew(f[4]) @ skew(f[4]) for f in frames])
        t = torch.stack([f[2][:3, 3] for f in frames])
        slide = torch.stack([f[2][:3, :3] @ f[4] for f in frames])  # prismatic direction
        revolute = torch.tensor([f[5] for f in frames])
        B = torch.where(revolute[:, None, None], B, 0)
        C = torch.where(revolute[:, None, None], C, 0)
        slide = torch.where(revolute[:, None], 0, slide)
        # The local 3 x 4 transform of every moving frame (all but the root) is
        # local_const + sin q local_sin + (1 - cos q) local_cos + q local_slide, stored particle
        # axis last ([F - 1, 4, 4, 1]) to broadcast over the particles of the [..., N] layout.
        # Homogeneous 4 x 4 with the bottom row (0 0 0 1) in local_const: one product composes
        # rotation and translation.
        zero = torch.zeros(len(frames), 3, 1, dtype=torch.float64)
        bottom = torch.zeros(len(frames), 1, 4, dtype=torch.float64)
        as_local = lambda m: torch.cat((m, bottom), 1)[1:, :, :, None].float().contiguous()  # noqa: E731
        bottom[:, 0, 3] = 1.0
        self.register_buffer("local_const", as_local(torch.cat((A, t[..., None]), -1)))
        bottom[:, 0, 3] = 0.0
        self.register_buffer("local_sin", as_local(torch.cat((B, zero), -1)))
        self.register_buffer("local_cos", as_local(torch.cat((C, zero), -1)))
        self.register_buffer("local_slide", as_local(torch.cat((torch.zeros_like(A), slide[..., None]), -1)))
        self.register_buffer("dof_col", torch.tensor([max(f[3], 0) for f in frames[1:]]))
        self.register_buffer("parent", torch.tensor([max(f[1], 0) for f in frames]))
        # per level, the parents as a slice (start, stop) when they are consecutive frames (a
        # view, no gather), else None (gathered with the parent indices)
        self._parent_runs = []
        for lo, hi in self._level_bounds:
            par = [max(f[1], 0) for f in frames[lo:hi]]
            consecutive = par == list(range(par[0], par[0] + len(par)))
            single = len(set(par)) == 1
            self._parent_runs.append((par[0], par[0] + 1) if single else
                                     (par[0], par[-1] + 1) if consecutive else None)
        self.register_buffer("out_index", torch.tensor([names.index(n) for n in link_names]))
        self.frame_names = names
        self.link_names = list(link_names)

    def frames_particles_last(self, q: torch.Tensor) -> torch.Tensor:
        """``q [N, D]`` -> world transforms of every frame, ``[F, 3, 4, N]`` (T_world_frame's top
        three rows, particle axis last; frame 0 is the root, ``out_index`` picks the links).

        The particle axis is last so that each 3 x 4 composition is a few elementwise products
        over contiguous rows of N values: ~4x faster on the CPU than batched 3 x 3 matmuls over
        ``[N, J, 3, 3]`` (1.1 vs 4.2 ms at N = 1000, one thread).
        """
        qf = q.to(self.local_const.dtype)
        N = qf.shape[0]
        qj = qf.T[self.dof_col]  # [F - 1, N]
        s, c1 = torch.sin(qj)[:, None, None], (1 - torch.cos(qj))[:, None, None]
        local = self.local_const + s * self.local_sin + c1 * self.local_cos + qj[:, None, None] * self.local_slide
        T = qf.new_empty(len(self.frame_names), 3, 4, N)  # [F, 3, 4, N]
        T[0] = torch.eye(3, 4, dtype=qf.dtype, device=qf.device)[..., None]
        # with autograd, parents are gathered (copies) and levels assigned, as in-place writes
        # into T would invalidate the views that the products saved for backward
        track_grad = torch.is_grad_enabled() and qf.requires_grad
        for (lo, hi), run in zip(self._level_bounds, self._parent_runs):
            if run is None or track_grad:
                par = T[self.parent[lo:hi]]  # [J, 3, 4, N]
            else:  # a view: one parent broadcast over the level, or consecutive parents
                par = T[run[0]:run[1]]
            # T_par (3 x 4) @ local (4 x 4), summed over the inner index
            product = par[:, :, :, None] * local[lo - 1:hi - 1, None]
            if track_grad:
                T[lo:hi] = product.sum(2)
            else:
                torch.sum(product, dim=2, out=T[lo:hi])
        return T

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """``q [N, D]`` -> world poses of the selected links ``[N, L, 4, 4]``."""
        T = self.frames_particles_last(q)[self.out_index].permute(3, 0, 1, 2)  # [N, L, 3, 4]
        bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=T.dtype, device=T.device).expand(*T.shape[:2], 1, 4)
        return torch.cat((T, bottom), dim=-2)


def reference_fk(chain: pk.Chain, q: torch.Tensor, dof_names: list[str], link_names: list[str]) -> torch.Tensor:
    """pytorch-kinematics' own FK of ``link_names`` for ``q [N, D]`` in ``dof_names`` order."""
    order = [dof_names.index(n) for n in chain.get_joint_parameter_names()]
    th = q[:, order].to(dtype=chain.dtype)
    all_frames = chain.forward_kinematics_tensor(th)  # frame-major (F, N, 4, 4)
    idx = torch.tensor([chain.frame_to_idx[n] for n in link_names])
    return all_frames[idx].transpose(0, 1)
