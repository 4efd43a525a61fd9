"""The teach-time solver: base poses and world points, adjusted together.

``mapping.structure`` builds a route's metric structure with it. The camera model projects
world points into a camera at the mount on a base pose: planar (x, y, yaw), or with the body's
tilt as well (x, y, yaw, pitch, roll), for a walking robot whose camera pitches and rolls by
degrees with each step (``StructureConfig.tilt_sigma_deg``). Each projection comes with the
Jacobians a Levenberg-Marquardt step needs. Pose terms are residuals between poses (odometry
steps, visual yaw and direction constraints, anchors, the tilt's prior), each in units of its
own sigma; ``Problem`` solves poses and points together, the points eliminated by the Schur
complement (each point's 3x3 block is inverted on its own), with a Huber loss on the pixel
residuals and on the robust terms.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from guidenav.mounting import CameraMount
from guidenav.perception.twoview.triangulation import bearings
from guidenav.types import CameraIntrinsics

PLANAR, TILTED = 3, 5  # pose columns: x, y, yaw; and pitch, roll of the body (rad) after them

# -- camera model ---------------------------------------------------------------------------


def rz(yaw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((*np.shape(yaw), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def body_tilt(pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the body's tilt ``Ry(pitch) Rx(roll)``, body -> level robot axes (x forward, y
    left, z up; a positive pitch puts the nose down)."""
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    out = np.zeros((*np.shape(pitch), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cp, sp * sr, sp * cr
    out[..., 1, 1], out[..., 1, 2] = cr, -sr
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = -sp, cp * sr, cp * cr
    return out


class Camera:
    """A camera at the mount on a base pose (x, y, yaw[, pitch, roll]); world z up, the camera at
    mount height (the tilt turns the camera about its centre: the bob it adds is millimetres)."""

    def __init__(self, intrinsics: CameraIntrinsics, mount: CameraMount) -> None:
        self.k = intrinsics
        self.M = mount.camera_to_robot()  # optical -> robot axes
        self.height = mount.height_m

    def centres(self, poses: np.ndarray) -> np.ndarray:
        return np.column_stack([poses[:, 0], poses[:, 1], np.full(len(poses), self.height)])

    def world_rotations(self, poses: np.ndarray) -> np.ndarray:
        """(K, 3, 3) optical -> world."""
        level = rz(poses[:, 2])
        if poses.shape[1] == TILTED:
            level = level @ body_tilt(poses[:, 3], poses[:, 4])
        return level @ self.M

    def _frames(self, poses: np.ndarray, points: np.ndarray):
        """The points in the level robot axes at each pose, the body's level -> body rotation (None
        for planar poses), and the points in the body and the optical frames."""
        q = points - self.centres(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        level = np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]])
        if poses.shape[1] != TILTED:
            return level, None, level, level @ self.M  # M^T applied to each row
        to_body = body_tilt(poses[:, 3], poses[:, 4]).transpose(0, 2, 1)
        body = np.einsum("oij,oj->oi", to_body, level)
        return level, to_body, body, body @ self.M

    def to_camera(self, poses: np.ndarray, points: np.ndarray) -> np.ndarray:
        """World points (O, 3) into the optical frames of the matching poses (O, 3)."""
        return self._frames(poses, points)[3]

    def project(
        self, poses: np.ndarray, points: np.ndarray, jacobians: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Pixels (O, 2), depths (O,), and d(pixel)/d(pose) (O, 2, pose columns) and
        d(pixel)/d(point) (O, 2, 3) (None unless ``jacobians``)."""
        k = self.k
        level, to_body, body, cam = self._frames(poses, points)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        z = cam[:, 2]
        zs = np.where(np.abs(z) > 1e-6, z, 1e-6)
        uv = np.column_stack([k.fx * cam[:, 0] / zs + k.cx, k.fy * cam[:, 1] / zs + k.cy])
        if not jacobians:
            return uv, z, None, None
        n = len(z)
        d_pi = np.zeros((n, 2, 3))
        d_pi[:, 0, 0] = k.fx / zs
        d_pi[:, 0, 2] = -k.fx * cam[:, 0] / zs**2
        d_pi[:, 1, 1] = k.fy / zs
        d_pi[:, 1, 2] = -k.fy * cam[:, 1] / zs**2
        rot = np.zeros((n, 3, 3))  # d level / d point = Rz(-yaw)
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, s, -s, c, 1.0
        d_level_pose = np.zeros((n, 3, 3))
        d_level_pose[:, :, 0] = -rot[:, :, 0]
        d_level_pose[:, :, 1] = -rot[:, :, 1]
        d_level_pose[:, 0, 2] = level[:, 1]
        d_level_pose[:, 1, 2] = -level[:, 0]
        d_uv_body = d_pi @ self.M.T  # cam = M^T body
        if to_body is None:
            return uv, z, d_uv_body @ d_level_pose, d_uv_body @ rot
        # body = Rx(-roll) Ry(-pitch) level: d/dpitch = Rx(-roll) (-e_y x Ry(-pitch) level),
        # d/droll = -e_x x body
        pitched = np.einsum("oij,oj->oi", body_tilt(poses[:, 3], np.zeros(n)).transpose(0, 2, 1), level)
        unroll = body_tilt(np.zeros(n), poses[:, 4]).transpose(0, 2, 1)
        d_pitch = np.einsum(
            "oij,oj->oi", unroll, np.column_stack([-pitched[:, 2], np.zeros(n), pitched[:, 0]])
        )
        d_roll = np.column_stack([np.zeros(n), body[:, 2], -body[:, 1]])
        d_body_pose = np.concatenate(
            [to_body @ d_level_pose, d_pitch[:, :, None], d_roll[:, :, None]], axis=2
        )
        return uv, z, d_uv_body @ d_body_pose, d_uv_body @ (to_body @ rot)

    def rays_world(self, poses: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        return np.einsum("oij,oj->oi", self.world_rotations(poses), bearings(pixels, self.k))


# -- pose-only terms (odometry, visual pair constraints, anchors) ----------------------------


@dataclass
class Terms:
    """One kind of residual on one or two poses: ``fn(pa, pb) -> (T, m)`` residuals in sigmas."""

    a: np.ndarray
    b: np.ndarray  # same as a for one-pose terms
    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    robust: bool = True


def step_in_a(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    dx, dy = pb[:, 0] - pa[:, 0], pb[:, 1] - pa[:, 1]
    c, s = np.cos(pa[:, 2]), np.sin(pa[:, 2])
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def yaw_terms(a, b, measured, sigma) -> Terms:
    return Terms(a, b, lambda pa, pb: (wrap(pb[:, 2] - pa[:, 2] - measured) / sigma)[:, None])


def direction_terms(a, b, direction, sigma) -> Terms:
    def fn(pa, pb):
        d = step_in_a(pa, pb)
        cross = direction[:, 0] * d[:, 1] - direction[:, 1] * d[:, 0]
        dot = np.einsum("ij,ij->i", direction, d)
        return (np.arctan2(cross, dot) / sigma)[:, None]

    return Terms(a, b, fn)


def length_terms(a, b, length, sigma, robust=True) -> Terms:
    return Terms(
        a, b, lambda pa, pb: ((np.linalg.norm(step_in_a(pa, pb), axis=1) - length) / sigma)[:, None], robust
    )


def arc_terms(a, b, measured, sigma) -> Terms:
    """Step direction minus half the yaw change: for a base moving along its heading on an arc,
    a yaw-rate bias shifts both and cancels here, so this holds the odometry's lateral motion
    without its yaw drift."""

    def fn(pa, pb):
        d = step_in_a(pa, pb)
        arc = np.arctan2(d[:, 1], d[:, 0]) - 0.5 * wrap(pb[:, 2] - pa[:, 2])
        return (wrap(arc - measured) / sigma)[:, None]

    return Terms(a, b, fn)


def offset_terms(a, b, offset, sigma) -> Terms:
    return Terms(a, b, lambda pa, pb: (step_in_a(pa, pb) - offset) / sigma[:, None])


def anchor_terms(a, target, sigma_m, sigma_rad) -> Terms:
    def fn(pa, _pb):
        return np.column_stack(
            [
                (pa[:, 0] - target[:, 0]) / sigma_m,
                (pa[:, 1] - target[:, 1]) / sigma_m,
                wrap(pa[:, 2] - target[:, 2]) / sigma_rad,
            ]
        )

    return Terms(a, a, fn, robust=False)


def tilt_terms(count: int, sigma_rad: float) -> Terms:
    """The prior of each keyframe's body tilt (pitch, roll): level on average, within
    ``sigma_rad``; it also fixes what the images alone leave free, the whole route's tilt."""
    index = np.arange(count)
    return Terms(index, index, lambda pa, _pb: pa[:, PLANAR:TILTED] / sigma_rad, robust=False)


def with_tilt(poses: np.ndarray) -> np.ndarray:
    """Planar poses (K, 3) as tilted ones (K, 5), level; tilted poses as they are."""
    if poses.shape[1] == TILTED:
        return poses
    return np.column_stack([poses, np.zeros((len(poses), TILTED - PLANAR))])


def _term_jacobians(term: Terms, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (T, m) and central-difference Jacobians wrt pose a and pose b, (T, m, D) each."""
    pa, pb = poses[term.a], poses[term.b]
    r = term.fn(pa, pb)
    eps = 1e-6
    dof = poses.shape[1]
    ja = np.zeros((*r.shape, dof))
    jb = np.zeros((*r.shape, dof))
    for d in range(dof):
        step = np.zeros(dof)
        step[d] = eps
        ja[:, :, d] = (term.fn(pa + step, pb) - term.fn(pa - step, pb)) / (2 * eps)
        jb[:, :, d] = (term.fn(pa, pb + step) - term.fn(pa, pb - step)) / (2 * eps)
    same = term.a == term.b
    if np.any(same):  # one-pose terms: the function reads pa only
        ja[same] += jb[same]
        jb[same] = 0.0
    return r, ja, jb


def _huber(norms: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """IRLS weights and costs of residual norms (in sigmas)."""
    if not np.isfinite(k):
        return np.ones_like(norms), 0.5 * norms**2
    weights = np.where(norms <= k, 1.0, k / np.maximum(norms, 1e-12))
    costs = np.where(norms <= k, 0.5 * norms**2, k * norms - 0.5 * k * k)
    return weights, costs


# -- the solver: Levenberg-Marquardt over poses and points, points eliminated ---------------


def _tmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Stacked a^T b: (T, m, i), (T, m, j) -> (T, i, j) (a batched matmul beats einsum here)."""
    return np.matmul(a.transpose(0, 2, 1), b)


def _tvec(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Stacked a^T r: (T, m, i), (T, m) -> (T, i)."""
    return np.matmul(a.transpose(0, 2, 1), r[:, :, None])[:, :, 0]


def _vector_index(ix: np.ndarray, dim: int = 3) -> np.ndarray:
    """Flat indices of the ``dim``-vectors of entities ``ix``, (T,) -> (dim T,)."""
    return (dim * ix[:, None] + np.arange(dim)).ravel()


def _block_index(ix: np.ndarray, iy: np.ndarray, n: int, dim: int = 3) -> np.ndarray:
    """Flat indices into an (n, n) matrix of the dim x dim blocks (ix, iy), (T,) -> (dim^2 T,)."""
    rows = dim * ix[:, None, None] + np.arange(dim)[None, :, None]
    cols = dim * iy[:, None, None] + np.arange(dim)[None, None, :]
    return (rows * n + cols).ravel()


class Problem:
    """Poses (K, 3) or, with the tilt, (K, 5) and world points (P, 3), with pixel observations
    and pose terms."""

    def __init__(self, camera: Camera, terms: list[Terms], huber: float, pixel_sigma: float) -> None:
        self.camera, self.terms, self.huber, self.sigma = camera, terms, huber, pixel_sigma
        self.obs_cam = np.zeros(0, np.int64)
        self.obs_pt = np.zeros(0, np.int64)
        self.obs_uv = np.zeros((0, 2))

    def set_observations(self, obs_cam: np.ndarray, obs_pt: np.ndarray, obs_uv: np.ndarray) -> None:
        order = np.argsort(obs_pt, kind="stable")
        self.obs_cam, self.obs_pt, self.obs_uv = obs_cam[order], obs_pt[order], obs_uv[order]
        # every ordered pair of observations of the same point, for the Schur complement
        counts = np.bincount(self.obs_pt) if len(self.obs_pt) else np.zeros(0, np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, np.int64)
        length = counts[self.obs_pt]
        first = starts[self.obs_pt]
        rep = np.repeat(np.arange(len(self.obs_pt)), length)
        offsets = np.arange(len(rep)) - np.repeat(np.cumsum(length) - length, length)
        self.pair_a, self.pair_b = rep, np.repeat(first, length) + offsets

    def cost(self, poses: np.ndarray, points: np.ndarray) -> float:
        total = 0.0
        if len(self.obs_cam):
            uv, z, _, _ = self.camera.project(poses[self.obs_cam], points[self.obs_pt])
            norms = np.linalg.norm(uv - self.obs_uv, axis=1) / self.sigma
            norms = np.where(z > 1e-3, norms, 1e3)
            total += float(_huber(norms, self.huber)[1].sum())
        for term in self.terms:
            norms = np.linalg.norm(term.fn(poses[term.a], poses[term.b]), axis=1)
            total += float(_huber(norms, self.huber if term.robust else np.inf)[1].sum())
        return total

    def solve(
        self, poses: np.ndarray, points: np.ndarray, iterations: int, fixed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        k_count, p_count, dof = len(poses), len(points), poses.shape[1]
        lam = 1e-3
        cost = self.cost(poses, points)
        for _ in range(iterations):
            H, g, V, gp, W = self._normal_equations(poses, points)
            improved = False
            for _attempt in range(8):
                step_c, step_p = self._step(H, g, V, gp, W, lam, k_count, p_count, fixed)
                if step_c is None:
                    lam *= 10.0
                    continue
                new_poses = poses + step_c.reshape(k_count, dof)
                new_poses[:, 2] = wrap(new_poses[:, 2])
                new_points = points + step_p
                new_cost = self.cost(new_poses, new_points)
                if np.isfinite(new_cost) and new_cost < cost:
                    converged = cost - new_cost < 1e-6 * cost
                    poses, points, cost = new_poses, new_points, new_cost
                    lam = max(lam / 3.0, 1e-7)
                    improved = True
                    break
                lam *= 10.0
            if not improved or converged:
                break
        return poses, points

    def _normal_equations(self, poses: np.ndarray, points: np.ndarray):
        """Gauss-Newton blocks: dense pose Hessian and gradient, per-point (3, 3) Hessians and
        gradients, and the per-observation pose-point blocks ``W``."""
        dof = poses.shape[1]
        n = dof * len(poses)
        keys: list[np.ndarray] = []
        values: list[np.ndarray] = []
        grad_keys: list[np.ndarray] = []
        grad_values: list[np.ndarray] = []
        for term in self.terms:
            r, ja, jb = _term_jacobians(term, poses)
            w = _huber(np.linalg.norm(r, axis=1), self.huber if term.robust else np.inf)[0]
            blocks = ((term.a, ja), (term.b, jb))
            for ix, jx in blocks:
                grad_keys.append(_vector_index(ix, dof))
                grad_values.append(_tvec(jx, r * w[:, None]).ravel())
                for iy, jy in blocks:
                    keys.append(_block_index(ix, iy, n, dof))
                    values.append(_tmul(jx, jy * w[:, None, None]).ravel())
        p_count = len(points)
        V = np.zeros((p_count, 3, 3))
        gp = np.zeros((p_count, 3))
        W = np.zeros((0, dof, 3))
        if len(self.obs_cam):
            uv, z, jc, jp = self.camera.project(poses[self.obs_cam], points[self.obs_pt], jacobians=True)
            r = (uv - self.obs_uv) / self.sigma
            jc, jp = jc / self.sigma, jp / self.sigma
            w = _huber(np.linalg.norm(r, axis=1), self.huber)[0] * (z > 1e-3)
            jcw = jc * w[:, None, None]
            keys.append(_block_index(self.obs_cam, self.obs_cam, n, dof))
            values.append(_tmul(jcw, jc).ravel())
            grad_keys.append(_vector_index(self.obs_cam, dof))
            grad_values.append(_tvec(jcw, r).ravel())
            jpw = jp * w[:, None, None]
            V = np.bincount(
                (9 * self.obs_pt[:, None] + np.arange(9)).ravel(),
                _tmul(jpw, jp).ravel(),
                9 * p_count,
            ).reshape(p_count, 3, 3)
            gp = np.bincount(_vector_index(self.obs_pt), _tvec(jpw, r).ravel(), 3 * p_count).reshape(
                p_count, 3
            )
            W = _tmul(jcw, jp)  # (O, pose columns, 3 point)
        H = (
            np.bincount(np.concatenate(keys), np.concatenate(values), n * n).reshape(n, n)
            if keys
            else np.zeros((n, n))
        )
        g = (
            np.bincount(np.concatenate(grad_keys), np.concatenate(grad_values), n)
            if grad_keys
            else np.zeros(n)
        )
        return H, g, V, gp, W

    def _step(self, H, g, V, gp, W, lam, k_count, p_count, fixed):
        dof = W.shape[1]
        n = dof * k_count
        Hd = H + lam * np.diag(np.maximum(np.diag(H), 1e-9)) + 1e-9 * np.eye(n)
        step_p = np.zeros((p_count, 3))
        rhs = -g.copy()
        if p_count:
            Vd = V + lam * (np.eye(3)[None] * np.maximum(np.einsum("pii->pi", V), 1e-9)[:, :, None])
            Vd += 1e-9 * np.eye(3)[None]
            try:
                Vinv = np.linalg.inv(Vd)
            except np.linalg.LinAlgError:
                return None, None
            Y = np.matmul(W, Vinv[self.obs_pt])  # W V^-1 per observation
            blocks = np.matmul(Y[self.pair_a], W[self.pair_b].transpose(0, 2, 1))
            index = _block_index(self.obs_cam[self.pair_a], self.obs_cam[self.pair_b], n, dof)
            Hd = Hd - np.bincount(index, blocks.ravel(), n * n).reshape(n, n)
            rhs += np.bincount(
                _vector_index(self.obs_cam, dof),
                np.matmul(Y, gp[self.obs_pt][:, :, None])[:, :, 0].ravel(),
                n,
            )
        if fixed is not None and np.any(fixed):
            idx = (dof * np.flatnonzero(fixed)[:, None] + np.arange(dof)).ravel()
            Hd[idx, :] = 0.0
            Hd[:, idx] = 0.0
            Hd[idx, idx] = 1.0
            rhs[idx] = 0.0
        try:
            step_c = np.linalg.solve(Hd, rhs)
        except np.linalg.LinAlgError:
            return None, None
        if not np.all(np.isfinite(step_c)):
            return None, None
        if p_count:
            back = -gp - np.bincount(
                _vector_index(self.obs_pt),
                _tvec(W, step_c.reshape(k_count, dof)[self.obs_cam]).ravel(),
                3 * p_count,
            ).reshape(p_count, 3)
            step_p = np.matmul(Vinv, back[:, :, None])[:, :, 0]
        return step_c, step_p
