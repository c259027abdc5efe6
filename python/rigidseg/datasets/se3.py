"""Closed-form logarithm and exponential of rigid transforms (SE(3)), vectorised over
leading axes, for the screw interpolation of :func:`rigidseg.datasets.skinning.interpolate_keys`."""

from __future__ import annotations

import numpy as np

__all__ = ["se3_log", "se3_exp", "skew"]


def skew(w: np.ndarray) -> np.ndarray:
    """The cross-product matrices ``(..., 3, 3)`` of vectors ``w`` (``skew(w) @ v = w x v``)."""
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -w[..., 2], w[..., 1]
    k[..., 1, 0], k[..., 1, 2] = w[..., 2], -w[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -w[..., 1], w[..., 0]
    return k


def _project_so3(r: np.ndarray) -> np.ndarray:
    """The nearest rotations (SVD) to matrices ``r`` ``(..., 3, 3)``."""
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def _so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors ``w`` (``|w| <= pi``) of rotations ``r`` ``(..., 3, 3)``; robust near pi."""
    anti = np.stack([r[..., 2, 1] - r[..., 1, 2],
                     r[..., 0, 2] - r[..., 2, 0],
                     r[..., 1, 0] - r[..., 0, 1]], axis=-1)  # 2 sin(theta) k
    cos_t = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    sin_t = 0.5 * np.linalg.norm(anti, axis=-1)
    theta = np.arctan2(sin_t, cos_t)
    w = np.empty(anti.shape)
    small = theta < 1e-4
    # theta / (2 sin theta) ~ 1/2 (1 + theta^2 / 6)
    w[small] = 0.5 * (1.0 + theta[small, None] ** 2 / 6.0) * anti[small]
    mid = (~small) & (theta < 2.0)
    w[mid] = (theta[mid] / (2.0 * sin_t[mid]))[:, None] * anti[mid]
    big = theta >= 2.0
    if np.any(big):
        # symmetric part: (R + R^T)/2 - cos I = (1 - cos) k k^T  -> axis up to sign
        rb, cb = r[big], cos_t[big]
        kk = 0.5 * (rb + np.swapaxes(rb, -1, -2)) - cb[:, None, None] * np.eye(3)
        kk /= (1.0 - cb)[:, None, None]
        col = np.argmax(np.diagonal(kk, axis1=-2, axis2=-1), axis=-1)
        k = kk[np.arange(kk.shape[0]), :, col]
        k /= np.linalg.norm(k, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ij,ij->i", k, anti[big]) < 0.0, -1.0, 1.0)
        w[big] = (sign * theta[big])[:, None] * k
    return w


def _left_jacobian_parts(theta: np.ndarray):
    """Coefficients a, b of V = I + a K + b K^2 (K = skew(w)), stable for small theta."""
    t2 = theta * theta
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0, (safe - np.sin(safe)) / (safe ** 3))
    return a, b


# not rigidseg._core.se3_log/se3_exp: they skip the SO(3) projection and round differently, which moves the truth
def se3_log(t: np.ndarray) -> np.ndarray:
    """Closed-form logarithm of rigid transforms.

    Parameters
    ----------
    t : numpy.ndarray
        ``(..., 4, 4)`` rigid transforms; the rotation part is projected on SO(3) first
        (the shared poses are stored to 6 digits).

    Returns
    -------
    numpy.ndarray
        ``(..., 6)`` twists ``(w, u)`` with ``|w| <= pi``: ``expm([[skew(w), u], [0, 0]]) = t``.
    """
    t = np.asarray(t, dtype=np.float64)
    r = _project_so3(t[..., :3, :3])
    w = _so3_log(r)
    theta = np.linalg.norm(w, axis=-1)
    k = skew(w)
    # V^-1 = I - K/2 + c K^2, c = (1 - theta sin / (2 (1 - cos))) / theta^2
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + theta ** 2 / 720.0,
                 (1.0 - safe * np.sin(safe) / (2.0 * (1.0 - np.cos(safe)))) / (safe * safe))
    vinv = np.eye(3) - 0.5 * k + c[..., None, None] * (k @ k)
    u = np.einsum("...ij,...j->...i", vinv, t[..., :3, 3])
    return np.concatenate([w, u], axis=-1)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Closed-form exponential of twists ``(..., 6)`` ``(w, u)`` -> ``(..., 4, 4)``."""
    xi = np.asarray(xi, dtype=np.float64)
    w, u = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    k = skew(w)
    k2 = k @ k
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    s1 = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(safe) / safe)
    a, b = _left_jacobian_parts(theta)
    r = np.eye(3) + s1[..., None, None] * k + a[..., None, None] * k2
    v = np.eye(3) + a[..., None, None] * k + b[..., None, None] * k2
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = np.einsum("...ij,...j->...i", v, u)
    out[..., 3, 3] = 1.0
    return out
