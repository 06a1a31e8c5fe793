"""Batched inverse kinematics: the body model's DOFs from camera-frame key points, all frames at once.

:func:`initial_guess` gives a closed-form start (root from the torso, limbs by analytic angles);
:func:`fit_body_model` refines it by box-constrained Levenberg-Marquardt with autograd
Jacobians (or LBFGS), with weak smoothness and prior terms.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
import torch

from torchmocap.geometry.rotations import euler_from_matrix, euler_to_matrix
from torchmocap.synth.families import RetargetError, unit_vectors
from torchmocap.synth.retarget import R_CAMERA_STAGE

__all__ = ["FitResult", "initial_guess", "fit_body_model", "ACC_SCALE_RAD_S2", "ACC_SCALE_MM_S2"]


def _limb_angles(d, e, sign: float, knee: bool):
    """Analytic angles of a 3+1 DOF limb from unit directions (parent frame) of the upper
    segment d [T,3] and the lower segment e [T,3]; the body model's conventions
    (skeleton.py: flex about -y, abduction about sign*x, rotation about sign*z, elbow flex about
    -y (arms) or knee about +y (legs); the segment hangs along -z at zero).
    Returns two candidate solutions [(flex, abd, rot, bend)] (arrays [T])."""
    out = []
    for alt in (False, True):
        sa = np.clip(sign * d[:, 1], -1.0, 1.0)
        a = np.arcsin(sa)
        f = np.arctan2(d[:, 0], -d[:, 2])
        if alt:
            a = np.pi - a
            f = f + np.pi
            f = (f + np.pi) % (2 * np.pi) - np.pi
        Rp = euler_to_matrix(np.stack((-f, sign * a), axis=-1), "YX")
        el = np.einsum("tba,tb->ta", Rp, e)  # R^T e
        bend = np.arccos(np.clip(-el[:, 2], -1.0, 1.0))
        if knee:
            rot = sign * np.arctan2(-el[:, 1], -el[:, 0])
        else:
            rot = sign * np.arctan2(el[:, 1], el[:, 0])
        small = np.sin(bend) < 0.05  # straight limb: rotation unobservable
        rot = np.where(small, 0.0, rot)
        out.append((f, a, rot, bend))
    return out


@dataclass
class FitResult:
    """Batched IK result.

    q: [T, D] float32 fitted DOFs (rad; root translation mm, camera frame), within limits
        (root_yaw wrapped to [-pi, pi)).
    residual_mm: [T, K] distance of each model key point to its target.
    per_joint_mm: mean residual per key point name.
    """

    q: "torch.Tensor"
    residual_mm: "torch.Tensor"
    per_joint_mm: dict[str, float]
    keypoint_names: tuple[str, ...]
    iterations: int
    loss: float


def initial_guess(kp_cam_mm: np.ndarray, model, names=None, face_forward_cam: np.ndarray | None = None) -> np.ndarray:
    """A rough analytic q [T, D] (float64): the root from the pelvis, neck and shoulders, the
    limbs by closed-form angles in the (clamped) torso frame, the neck from the head direction
    (and the face direction when given)."""
    kp = np.asarray(kp_cam_mm, dtype=np.float64)
    names = tuple(names) if names is not None else tuple(model.keypoint_names)
    ix = {n: i for i, n in enumerate(names)}
    col = {n: i for i, n in enumerate(model.dof_names)}
    lo = model.lower.double().cpu().numpy()
    hi = model.upper.double().cpu().numpy()
    T = kp.shape[0]
    q = np.tile(model.rest_pose.double().cpu().numpy(), (T, 1))
    P = lambda n: kp[:, ix[n]]  # noqa: E731
    q[:, [col["root_tx"], col["root_ty"], col["root_tz"]]] = P("pelvis")
    up = unit_vectors(P("neck") - P("pelvis"))
    lr = P("left_shoulder") - P("right_shoulder")
    if "left_hip" in ix and "right_hip" in ix:
        lr = lr + (P("left_hip") - P("right_hip"))
    left = unit_vectors(lr - (lr * up).sum(-1, keepdims=True) * up)
    fwd = np.cross(left, up)
    Rcb = np.stack([fwd, left, up], axis=-1)  # columns: body axes in the camera frame
    Rloc = R_CAMERA_STAGE.T @ Rcb
    yaw, pitch, roll = euler_from_matrix(Rloc, "ZYX").T
    yaw = np.unwrap(yaw)
    pitch = np.clip(pitch, lo[col["root_pitch"]], hi[col["root_pitch"]])
    roll = np.clip(roll, lo[col["root_roll"]], hi[col["root_roll"]])
    q[:, col["root_yaw"]], q[:, col["root_pitch"]], q[:, col["root_roll"]] = yaw, pitch, roll
    Rt = R_CAMERA_STAGE @ euler_to_matrix(np.stack((yaw, pitch, roll), axis=-1), "ZYX")  # torso frame actually used
    to_torso = lambda v: np.einsum("tba,tb->ta", Rt, v)  # noqa: E731

    # Neck: yaw from the face direction, pitch and roll from the head direction.
    h = unit_vectors(to_torso(P("head") - P("neck")))
    ny = np.zeros(T)
    if face_forward_cam is not None and "neck_yaw" in col:
        fl = to_torso(np.asarray(face_forward_cam, dtype=np.float64))
        ny = np.clip(np.arctan2(fl[:, 1], fl[:, 0]), lo[col["neck_yaw"]], hi[col["neck_yaw"]])
    if "neck_yaw" in col:
        hl = np.einsum("tba,tb->ta", euler_to_matrix(ny[:, None], "Z"), h)
        q[:, col["neck_yaw"]] = ny
        q[:, col["neck_roll"]] = -np.arcsin(np.clip(hl[:, 1], -1, 1))
        q[:, col["neck_pitch"]] = np.arctan2(hl[:, 0], hl[:, 2])

    limbs = [("shoulder", "elbow", "wrist", "shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow", False)]
    if "left_hip" in ix and "left_hip_flex" in col:
        limbs.append(("hip", "knee", "ankle", "hip_flex", "hip_abd", "hip_rot", "knee", True))
    for a, b, c, fn, an, rn, bn, knee in limbs:
        for side, sign in (("left", 1.0), ("right", -1.0)):
            d = unit_vectors(to_torso(P(f"{side}_{b}") - P(f"{side}_{a}")))
            e = unit_vectors(to_torso(P(f"{side}_{c}") - P(f"{side}_{b}")))
            cols = [col[f"{side}_{fn}"], col[f"{side}_{an}"], col[f"{side}_{rn}"], col[f"{side}_{bn}"]]
            best, best_v = None, None
            for sol in _limb_angles(d, e, sign, knee):
                v = np.stack(sol, -1)
                viol = (np.maximum(lo[cols] - v, 0) + np.maximum(v - hi[cols], 0)).sum(-1)
                if best is None:
                    best, best_v = v, viol
                else:
                    take = viol < best_v - 1e-9
                    best = np.where(take[:, None], v, best)
                    best_v = np.minimum(viol, best_v)
            q[:, cols] = best
    keep = np.ones(model.D, dtype=bool)
    keep[col["root_yaw"]] = False
    q[:, keep] = np.clip(q[:, keep], lo[keep], hi[keep])
    return q


ACC_SCALE_RAD_S2 = 400.0
ACC_SCALE_MM_S2 = 20000.0
"""Accelerations that cost as much as a 10 mm key point error: weak smoothing that damps IK
jitter and ill-determined DOFs without biasing fast arm motions (a wave: ~50 rad/s^2)."""


def fit_body_model(kp_cam_mm, model, names=None, *, fps: float = 30.0,
                   face_forward_cam=None, face_weight: float = 0.3, smooth_weight: float = 1.0,
                   prior_weight: float = 1e-3, max_iter: int = 40, init=None,
                   joint_weights: dict[str, float] | None = None, method: str = "lm",
                   tol: float = 1e-7, num_threads: int | None = 1) -> FitResult:
    """Batched inverse kinematics of the BodyModel over all frames at once.

    Minimises over q [T, D], within the joint limits (the root yaw is periodic: free, wrapped
    to [-pi, pi) at the end; translations free)::

        sum_t sum_k w_k |kp_k(q_t) - target_tk|^2 / (10 mm)^2                     (key points)
      + face_weight   * sum_t |x_head(q_t) - face_t|^2 (100 mm / 10 mm)^2        (face direction)
      + smooth_weight * sum_t sum_d (d2q_td/dt2 / (ACC_SCALE_RAD_S2 | _MM_S2))^2  (smoothness)
      + prior_weight  * sum_t |q_t - q_init,t|^2 (rad, 100 mm)                   (unobservables)

    started from :func:`initial_guess` (or ``init``). ``method="lm"`` (default): box-constrained
    Levenberg-Marquardt. Its Jacobian comes from autograd through ``model.forward`` (one
    backward pass per key point coordinate, all frames at once: frames are independent); its
    normal equations, block-banded because the smoothness couples neighbouring frames, are
    solved by conjugate gradients preconditioned with the per-frame D x D blocks (batched
    inverses); DOFs at a limit that the gradient pushes outward are held (active set) and steps
    are clamped to the limits. ``max_iter`` LM iterations. ``method="lbfgs"``: torch LBFGS
    (strong Wolfe) on a sigmoid reparametrisation of the limits, ``max_iter`` iterations
    (use 200+).

    kp_cam_mm: [T, K, 3] targets in the camera frame (mm), columns named by ``names`` (default
        the model's key point order); key points the model lacks are ignored.
    face_forward_cam: optional [T, 3] unit face directions (camera frame); drive neck_yaw.
    tol: LM stops when an iteration lowers the loss by less than this fraction.
    num_threads: torch intra-op threads during the fit (restored afterwards); the fit is many
        small tensor operations, for which extra threads only add synchronisation (5x slower
        with 2 threads on a busy 2-core machine). None leaves the setting alone.
    """
    if num_threads is not None and num_threads != torch.get_num_threads():
        before = torch.get_num_threads()
        torch.set_num_threads(num_threads)
        try:
            return fit_body_model(kp_cam_mm, model, names, fps=fps, face_forward_cam=face_forward_cam,
                                  face_weight=face_weight, smooth_weight=smooth_weight,
                                  prior_weight=prior_weight, max_iter=max_iter, init=init,
                                  joint_weights=joint_weights, method=method, tol=tol, num_threads=None)
        finally:
            torch.set_num_threads(before)
    kp = np.asarray(kp_cam_mm, dtype=np.float64)
    names = tuple(names) if names is not None else tuple(model.keypoint_names)
    use = [n for n in model.keypoint_names if n in names]
    if not use:
        raise RetargetError("fit_body_model: no key point names in common with the model")
    if method not in ("lm", "lbfgs"):
        raise ValueError(f"method must be 'lm' or 'lbfgs', got {method!r}")
    ix = {n: i for i, n in enumerate(names)}
    T, D = kp.shape[0], model.D
    col = {n: i for i, n in enumerate(model.dof_names)}
    q_init = initial_guess(kp, model, names, face_forward_cam) if init is None else \
        np.asarray(init.detach().cpu().numpy() if hasattr(init, "detach") else init, dtype=np.float64)

    f64 = torch.float64
    dtype, dev = model.lower.dtype, model.lower.device
    yaw_c = col["root_yaw"]
    trans = [col["root_tx"], col["root_ty"], col["root_tz"]]
    scale = torch.ones(D, dtype=f64, device=dev)
    scale[trans] = 100.0  # variables x = q / scale: translations in units of 100 mm
    lo = model.lower.to(f64) / scale
    hi = model.upper.to(f64) / scale
    lo[yaw_c], hi[yaw_c] = -math.inf, math.inf  # periodic
    x0 = torch.as_tensor(q_init, dtype=f64, device=dev) / scale
    x0 = torch.minimum(torch.maximum(x0, lo), hi)

    sigma = 10.0
    target = torch.as_tensor(kp[:, [ix[n] for n in use]], dtype=f64, device=dev).reshape(T, -1)
    kp_sel = torch.tensor([model.keypoint_names.index(n) for n in use], device=dev)
    wk = torch.tensor([(joint_weights or {}).get(n, 1.0) for n in use], dtype=f64, device=dev)
    wcol = (wk.sqrt() / sigma).repeat_interleave(3)
    face = None
    if face_forward_cam is not None and face_weight > 0 and "head" in model.link_names:
        face = torch.as_tensor(np.asarray(face_forward_cam), dtype=f64, device=dev)
        head_link = model.link_names.index("head")
        target = torch.cat([target, face], 1)
        wcol = torch.cat([wcol, torch.full((3,), math.sqrt(face_weight) * 100.0 / sigma, dtype=f64, device=dev)])
    acc_scale = torch.full((D,), ACC_SCALE_RAD_S2, dtype=f64, device=dev)
    acc_scale[trans] = ACC_SCALE_MM_S2
    # residual weights in x units: smoothness sqrt(w) * fps^2 * scale / acc_scale, prior sqrt(w)
    c_s = math.sqrt(smooth_weight) * fps ** 2 * scale / acc_scale if T >= 3 and smooth_weight > 0 else None
    c_p = math.sqrt(prior_weight) if prior_weight > 0 else 0.0

    def outputs(x):  # [T, M] model outputs matching target's columns
        pose = model.forward((x * scale).to(dtype))
        parts = [pose.keypoints_mm[:, kp_sel].reshape(T, -1)]
        if face is not None:
            parts.append(pose.link_poses[:, head_link, :3, 0])
        return torch.cat(parts, 1).to(f64)

    def d2(v):  # second difference along time [T-2, D]
        return v[2:] - 2 * v[1:-1] + v[:-2]

    def d2t(u):  # adjoint of d2: [T-2, D] -> [T, D]
        out = torch.zeros(T, u.shape[1], dtype=u.dtype, device=u.device)
        out[:-2] += u
        out[1:-1] -= 2 * u
        out[2:] += u
        return out

    def loss_of(x):
        total = (((outputs(x) - target) * wcol) ** 2).sum()
        if c_s is not None:
            total = total + ((d2(x) * c_s) ** 2).sum()
        total = total + c_p ** 2 * ((x - x0) ** 2).sum()
        return total / T

    n_iter = 0
    if method == "lbfgs":
        finite = torch.isfinite(lo)
        span = torch.where(finite, hi - lo, 1.0)
        frac = ((x0 - torch.where(finite, lo, 0.0)) / span).clamp(1e-3, 1 - 1e-3)
        z = torch.where(finite, torch.log(frac) - torch.log1p(-frac), x0).requires_grad_(True)

        def to_x(z):
            return torch.where(finite, torch.where(finite, lo, 0.0) + span * torch.sigmoid(z), z)

        opt = torch.optim.LBFGS([z], lr=1.0, max_iter=max_iter, history_size=30, tolerance_grad=1e-9,
                                tolerance_change=1e-12, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            L = loss_of(to_x(z))
            L.backward()
            return L

        opt.step(closure)
        n_iter = int(opt.state[opt._params[0]].get("n_iter", 0))
        x = to_x(z).detach()
    else:
        x = x0.clone()
        mu = 1e-3
        with torch.no_grad():
            loss = float(loss_of(x))
        w6 = torch.full((T, 1), 6.0, dtype=f64, device=dev)  # diagonal of d2^T d2
        if T >= 3:
            w6[0] = w6[-1] = 1.0
            if T >= 4:
                w6[1] = w6[-2] = 5.0
        eye = torch.eye(D, dtype=f64, device=dev)
        for n_iter in range(1, max_iter + 1):
            # Jacobian of the outputs w.r.t. x, all frames at once: one backward pass per output
            # column (the sum over frames separates them, frames being independent).
            xv = x.detach().requires_grad_(True)
            out = outputs(xv)
            M = out.shape[1]
            if T <= 256:  # one vmapped backward pass (faster for short clips)
                go = torch.eye(M, dtype=f64, device=dev)[:, None, :].expand(M, T, M)
                (J,) = torch.autograd.grad(out, xv, grad_outputs=go, is_grads_batched=True)
                J = J.permute(1, 0, 2)
            else:
                J = torch.empty(T, M, D, dtype=f64, device=dev)
                for m_ in range(M):
                    (g,) = torch.autograd.grad(out[:, m_].sum(), xv, retain_graph=m_ < M - 1)
                    J[:, m_] = g
            with torch.no_grad():
                r = (out.detach() - target) * wcol  # [T, M]
                Jw = J * wcol[None, :, None]
                grad = torch.einsum("tmd,tm->td", Jw, r) + c_p ** 2 * (x - x0)
                diag_h = torch.full((T, D), c_p ** 2, dtype=f64, device=dev)
                if c_s is not None:
                    grad = grad + c_s * d2t(d2(x) * c_s)
                    diag_h = diag_h + w6 * c_s ** 2
                # active set: at a limit with the descent direction pointing outward
                held = ((x <= lo + 1e-9) & (grad > 0)) | ((x >= hi - 1e-9) & (grad < 0))
                free = (~held).to(f64)
                JtJ = Jw.transpose(1, 2) @ Jw  # [T, D, D]
                base = JtJ + torch.diag_embed(diag_h)
                # Marquardt damping with a floor, so weakly constrained DOFs cannot jump
                dg = torch.diagonal(base, dim1=1, dim2=2)
                dg = torch.maximum(dg, 1e-2 * dg.mean())
                fm = free[:, :, None] * free[:, None, :]

                def H(v, lam):
                    v = v * free
                    y = torch.einsum("tde,te->td", JtJ, v) + (lam * dg + c_p ** 2) * v
                    if c_s is not None:
                        y = y + c_s * d2t(d2(c_s * v))
                    return y * free

                accepted = False
                for _ in range(10):
                    P = (base + torch.diag_embed(mu * dg)) * fm + torch.diag_embed(1.0 - free)
                    Pinv = torch.linalg.inv(P)
                    step = _pcg(lambda v: H(v, mu), -grad * free,
                                lambda v: torch.einsum("tde,te->td", Pinv, v) * free)
                    x_new = torch.minimum(torch.maximum(x + step, lo), hi)
                    new_loss = float(loss_of(x_new))
                    if new_loss < loss:
                        accepted = True
                        break
                    mu *= 4.0
            if not accepted:
                break
            rel = (loss - new_loss) / max(loss, 1e-30)
            x, loss = x_new, new_loss
            mu = max(mu / 3.0, 1e-9)
            if rel < tol or loss < 1e-6:  # 1e-6: ~0.01 mm rms per frame
                break

    with torch.no_grad():
        final = float(loss_of(x))
        q = x * scale
        q[:, yaw_c] = torch.remainder(q[:, yaw_c] + math.pi, 2 * math.pi) - math.pi
        q = torch.minimum(torch.maximum(q, model.lower.to(f64)), model.upper.to(f64)).to(dtype)
        kfit = model.keypoints(q)[:, kp_sel].to(f64)
        res = torch.linalg.norm(kfit - target[:, : 3 * len(use)].reshape(T, -1, 3), dim=-1)
    per_joint = {n: float(res[:, i].mean()) for i, n in enumerate(use)}
    return FitResult(q.detach(), res.to(dtype), per_joint, tuple(use), n_iter, final)


def _pcg(A, b, Minv, max_iter: int = 60, rtol: float = 1e-5):
    """Preconditioned conjugate gradients for A x = b on [T, D] tensors (A, Minv callables)."""
    x = torch.zeros_like(b)
    r = b.clone()
    zv = Minv(r)
    p = zv.clone()
    rz = (r * zv).sum()
    b_norm = float(b.norm()) + 1e-30
    for _ in range(max_iter):
        Ap = A(p)
        alpha = rz / (p * Ap).sum()
        x = x + alpha * p
        r = r - alpha * Ap
        if float(r.norm()) < rtol * b_norm:
            break
        zv = Minv(r)
        rz_new = (r * zv).sum()
        p = zv + (rz_new / rz) * p
        rz = rz_new
    return x
