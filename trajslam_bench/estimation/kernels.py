"""Numba-compiled kernels of the filter's two per-observation hot paths.

At the sizes of a closed-loop tick (tens of landmarks, a handful of observations) the numpy
forms in :mod:`.association` and :meth:`.NumpyCorrection.update` spend most of their time in
per-call overhead, not arithmetic. The kernels here do the same maths as scalar loops:

* :func:`mahalanobis_to_landmarks` / :func:`mahalanobis_state`: squared Mahalanobis distance
  of one observation to every landmark (same semantics as
  :func:`.association.mahalanobis_to_landmarks`);
* :func:`sparse_update`: the robot + one-landmark EKF correction with the ``P -= W W^T``
  downdate of :meth:`.NumpyCorrection.update`.

The numpy code stays the reference. The backends agree to round-off, not bit for bit: sums
run in another order than in BLAS, and numpy's vectorised ``arctan2`` (used by the numpy
distances) is not libm's ``atan2`` (used here and by the numpy update) to the last ulp.

No ``fastmath``: the results keep IEEE semantics (NaN and inf propagate as in numpy, no
reassociation, no contraction into fused multiply-adds), which is also what keeps the
downdate bit-symmetric.

The kernels are compiled for explicit signatures when this module is imported, so no call
pays for compilation. That costs about 4 s once; with ``cache=True`` the machine code is
written next to this file (``__pycache__``) and later processes load it in about 0.2 s
(plus 0.2 s to import numba). :data:`COMPILE_SECONDS` records what this import spent on
compiling or loading. :data:`HAVE_NUMBA` is ``False`` when
numba cannot be imported; the filter then uses its numpy path.
"""

from __future__ import annotations

import math
import time

import numpy as np

from trajslam_bench.compiled import HAVE_NUMBA, numba

__all__ = ["HAVE_NUMBA", "COMPILE_SECONDS", "mahalanobis_to_landmarks", "UPDATE_OK", "UPDATE_NOT_PD",
           "UPDATE_COINCIDENT", "UPDATE_INFO_SIZE"]

#: status codes in ``info[0]`` after :func:`sparse_update`
UPDATE_OK = 0
UPDATE_NOT_PD = 1
UPDATE_COINCIDENT = 2
#: length of the ``info`` array :func:`sparse_update` writes:
#: ``status, s00, s01, s10, s11, trace_K, nis``
UPDATE_INFO_SIZE = 7

_TINY = float(np.finfo(float).tiny)
_PI = math.pi
_TWO_PI = 2.0 * math.pi
# a landmark closer to the robot than this (squared) has no usable bearing Jacobian
_COINCIDENT_Q = 1e-18

COMPILE_SECONDS = 0.0

if numba is not None:  # HAVE_NUMBA
    _start = time.perf_counter()
    _f8 = numba.float64
    _vec = _f8[::1]
    _mat = _f8[:, ::1]
    # the filter's P is a view of a larger buffer (non-contiguous) until the map fills it;
    # an exact signature for both layouts keeps the dispatcher on its fast path (a call
    # that needs a layout conversion costs microseconds)
    _mats = (_mat, _f8[:, :])

    @numba.njit(cache=True)
    def _distances(px, py, pth, lx, ly, P, R, z0, z1):
        m = lx.shape[0]
        out = np.empty(m)
        pxx, pxy, pxt = P[0, 0], P[0, 1], P[0, 2]
        pyx, pyy, pyt = P[1, 0], P[1, 1], P[1, 2]
        ptx, pty, ptt = P[2, 0], P[2, 1], P[2, 2]
        r00, r01, r10, r11 = R[0, 0], R[0, 1], R[1, 0], R[1, 1]
        for j in range(m):
            dx = lx[j] - px
            dy = ly[j] - py
            q = dx * dx + dy * dy
            if not q > 0.0:
                # a landmark on the robot: floor q as the batched numpy form does
                q = _TINY
            r = math.sqrt(q)
            # H_j restricted to (x, y, theta, l_x, l_y): row a = (-c, -s, 0, c, s),
            # row b = (s / r, -c / r, -1, -s / r, c / r) with (c, s) the unit offset
            a0, a1, a3, a4 = -dx / r, -dy / r, dx / r, dy / r
            b0, b1, b3, b4 = dy / q, -dx / q, -dy / q, dx / q
            c = 3 + 2 * j
            # cross block from the robot rows only (documented semantics)
            qx0, qx1 = P[0, c], P[0, c + 1]
            qy0, qy1 = P[1, c], P[1, c + 1]
            qt0, qt1 = P[2, c], P[2, c + 1]
            l00, l01, l10, l11 = P[c, c], P[c, c + 1], P[c + 1, c], P[c + 1, c + 1]
            # robot block: Hr Prr Hr^T, with the theta column of row a zero
            ua0 = a0 * pxx + a1 * pyx
            ua1 = a0 * pxy + a1 * pyy
            ua2 = a0 * pxt + a1 * pyt
            ub0 = b0 * pxx + b1 * pyx - ptx
            ub1 = b0 * pxy + b1 * pyy - pty
            ub2 = b0 * pxt + b1 * pyt - ptt
            rr00 = ua0 * a0 + ua1 * a1
            rr01 = ua0 * b0 + ua1 * b1 - ua2
            rr10 = ub0 * a0 + ub1 * a1
            rr11 = ub0 * b0 + ub1 * b1 - ub2
            # cross: Hr Prl Hl^T (and its transpose)
            ca0 = a0 * qx0 + a1 * qy0
            ca1 = a0 * qx1 + a1 * qy1
            cb0 = b0 * qx0 + b1 * qy0 - qt0
            cb1 = b0 * qx1 + b1 * qy1 - qt1
            x00 = ca0 * a3 + ca1 * a4
            x01 = ca0 * b3 + ca1 * b4
            x10 = cb0 * a3 + cb1 * a4
            x11 = cb0 * b3 + cb1 * b4
            # landmark block: Hl Pll Hl^T
            va0 = a3 * l00 + a4 * l10
            va1 = a3 * l01 + a4 * l11
            vb0 = b3 * l00 + b4 * l10
            vb1 = b3 * l01 + b4 * l11
            s00 = rr00 + x00 + x00 + (va0 * a3 + va1 * a4) + r00
            s01 = rr01 + x01 + x10 + (va0 * b3 + va1 * b4) + r01
            s10 = rr10 + x10 + x01 + (vb0 * a3 + vb1 * a4) + r10
            s11 = rr11 + x11 + x11 + (vb0 * b3 + vb1 * b4) + r11
            sb = 0.5 * (s01 + s10)
            det = s00 * s11 - sb * sb
            if det > 0.0 and s00 > 0.0:
                y0 = z0 - r
                y1 = (z1 - (math.atan2(dy, dx) - pth) + _PI) % _TWO_PI - _PI
                out[j] = (s11 * y0 * y0 - 2.0 * sb * y0 * y1 + s00 * y1 * y1) / det
            else:
                out[j] = np.inf
        return out

    @numba.njit([_vec(_vec, _mat, p, _mat, _f8, _f8) for p in _mats], cache=True)
    def _mahalanobis_kernel(pose, landmarks, P, R, z0, z1):
        return _distances(pose[0], pose[1], pose[2], landmarks[:, 0], landmarks[:, 1], P, R, z0, z1)

    @numba.njit([_vec(_vec, p, _mat, _f8, _f8) for p in _mats], cache=True)
    def mahalanobis_state(x, P, R, z0, z1):
        """Squared Mahalanobis distances of ``z = (z0, z1)`` to every landmark of the state.

        Args:
            x: state ``(3 + 2m,)`` laid out as in :class:`.EKFSLAM`.
            P: covariance, at least ``(3 + 2m) x (3 + 2m)``.
            R: ``(2, 2)`` observation noise.
            z0, z1: range and (wrapped) bearing.

        Returns:
            ``(m,)`` array of ``d^2``, ``inf`` where ``S_j`` is not positive definite.
        """
        return _distances(x[0], x[1], x[2], x[3::2], x[4::2], P, R, z0, z1)

    # one returned array, not four: boxing each array returned to Python costs about a
    # microsecond, more than the arithmetic of a small map
    @numba.njit([_mat(_vec, p, _mat, numba.intp, _f8, _f8, _vec) for p in _mats], cache=True)
    def sparse_update(x, P, R, slot, z0, z1, info):
        """EKF correction of the state ``x`` (``(n,)``) and covariance ``P`` in place by one
        observation ``(z0, z1)`` of landmark ``slot`` (the sparse update of
        :meth:`.NumpyCorrection.update`).

        ``info`` (length :data:`UPDATE_INFO_SIZE`) receives ``status, s00, s01, s10, s11,
        trace_K, nis``. With status :data:`UPDATE_COINCIDENT` (the landmark estimate is on the
        robot) or :data:`UPDATE_NOT_PD` (``S`` not positive definite; ``s**`` hold ``S``) the
        state is left untouched and an empty array is returned.

        Returns:
            ``(n + 5, 2)`` array: rows ``[0, n)`` the gain ``K``, ``[n, n + 2)`` the
            symmetrised innovation covariance ``S``, ``[n + 2, n + 4)`` its inverse, row
            ``n + 4`` the innovation ``y``.
        """
        n = x.shape[0]
        i = 3 + 2 * slot
        dx = x[i] - x[0]
        dy = x[i + 1] - x[1]
        q = dx * dx + dy * dy
        if q <= _COINCIDENT_Q:
            info[0] = UPDATE_COINCIDENT
            return np.empty((0, 2))
        r = math.sqrt(q)
        a0, a1, a2, a3, a4 = -dx / r, -dy / r, 0.0, dx / r, dy / r
        b0, b1, b2, b3, b4 = dy / q, -dx / q, -1.0, -dy / q, dx / q
        # PHt = P[:, idx] @ Hs^T; its two columns are kept as separate vectors so that the
        # downdate's inner loop runs over contiguous memory
        ph0 = np.empty(n)
        ph1 = np.empty(n)
        for k in range(n):
            p0, p1, p2, p3, p4 = P[k, 0], P[k, 1], P[k, 2], P[k, i], P[k, i + 1]
            ph0[k] = p0 * a0 + p1 * a1 + p2 * a2 + p3 * a3 + p4 * a4
            ph1[k] = p0 * b0 + p1 * b1 + p2 * b2 + p3 * b3 + p4 * b4
        s00 = a0 * ph0[0] + a1 * ph0[1] + a2 * ph0[2] + a3 * ph0[i] + a4 * ph0[i + 1] + R[0, 0]
        s01 = a0 * ph1[0] + a1 * ph1[1] + a2 * ph1[2] + a3 * ph1[i] + a4 * ph1[i + 1] + R[0, 1]
        s10 = b0 * ph0[0] + b1 * ph0[1] + b2 * ph0[2] + b3 * ph0[i] + b4 * ph0[i + 1] + R[1, 0]
        s11 = b0 * ph1[0] + b1 * ph1[1] + b2 * ph1[2] + b3 * ph1[i] + b4 * ph1[i + 1] + R[1, 1]
        info[1], info[2], info[3], info[4] = s00, s01, s10, s11
        sa, sb, sd = s00, 0.5 * (s01 + s10), s11
        det = sa * sd - sb * sb
        if not (sa > 0.0 and det > 0.0 and math.isfinite(det)):
            info[0] = UPDATE_NOT_PD
            return np.empty((0, 2))
        info[0] = UPDATE_OK
        # S = L L^T; W = PHt L^-T gives W W^T = PHt S^-1 PHt^T
        l11 = math.sqrt(sa)
        l21 = sb / l11
        l22 = math.sqrt(det / sa)
        si00, si01, si11 = sd / det, -sb / det, sa / det
        m00, m10 = 1.0 / l11, 0.0
        m01, m11 = -l21 / (l11 * l22), 1.0 / l22
        y0 = z0 - r
        y1 = (z1 - (math.atan2(dy, dx) - x[2]) + _PI) % _TWO_PI - _PI
        out = np.empty((n + 5, 2))
        K = out[:n]
        w0 = np.empty(n)
        w1 = np.empty(n)
        for k in range(n):
            h0, h1 = ph0[k], ph1[k]
            k0 = h0 * si00 + h1 * si01
            k1 = h0 * si01 + h1 * si11
            K[k, 0] = k0
            K[k, 1] = k1
            w0[k] = h0 * m00 + h1 * m10
            w1[k] = h0 * m01 + h1 * m11
            x[k] += k0 * y0 + k1 * y1
        x[2] = (x[2] + _PI) % _TWO_PI - _PI
        # entry (r, c) and its mirror are the same two products summed in the same order,
        # so a symmetric P stays bit-symmetric
        for rr in range(n):
            u0, u1 = w0[rr], w1[rr]
            for cc in range(n):
                P[rr, cc] -= u0 * w0[cc] + u1 * w1[cc]
        info[5] = K[0, 0] + K[1, 1]
        info[6] = (sd * y0 * y0 - 2.0 * sb * y0 * y1 + sa * y1 * y1) / det
        out[n, 0], out[n, 1], out[n + 1, 0], out[n + 1, 1] = sa, sb, sb, sd
        out[n + 2, 0], out[n + 2, 1], out[n + 3, 0], out[n + 3, 1] = si00, si01, si01, si11
        out[n + 4, 0], out[n + 4, 1] = y0, y1
        return out

    @numba.njit([numba.void(_vec, _vec, p) for p in _mats], cache=True)
    def reframe(x, before, P):
        """:func:`.invariant.reframe` as a loop: ``P += u b^T + b u^T`` with ``u`` the 90
        degree rotation of every position's move from ``before`` to ``x`` and ``b = P[:, 2]
        + P[2, 2] u / 2``; each entry and its mirror are the same two products summed in
        swapped order, so ``P`` stays bit-symmetric."""
        n = x.shape[0]
        u = np.zeros(n)
        u[0] = -(x[1] - before[1])
        u[1] = x[0] - before[0]
        for k in range(3, n, 2):
            u[k] = -(x[k + 1] - before[k + 1])
            u[k + 1] = x[k] - before[k]
        half = 0.5 * P[2, 2]
        b = np.empty(n)
        for k in range(n):
            b[k] = P[k, 2] + half * u[k]
        for rr in range(n):
            ur, br = u[rr], b[rr]
            for cc in range(n):
                P[rr, cc] += ur * b[cc] + br * u[cc]

    @numba.njit(cache=True)
    def _predict_covariance(x, P, v, w, dt, q, cx):
        """The euler predict of :meth:`.NumpyCorrection.predict` in scalars (round-off apart):
        ``P_rr' = G P_rr G^T + V q V^T + Cx`` (symmetrised), ``P_rm' = G P_rm``."""
        n = x.shape[0]
        th = x[2]
        c, s = math.cos(th), math.sin(th)
        g02, g12 = -dt * v * s, dt * v * c
        gp = np.empty((3, 3))
        for k in range(3):
            gp[0, k] = P[0, k] + g02 * P[2, k]
            gp[1, k] = P[1, k] + g12 * P[2, k]
            gp[2, k] = P[2, k]
        vv = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        prr = np.empty((3, 3))
        for i in range(3):
            vq0 = vv[i, 0] * q[0, 0] + vv[i, 1] * q[1, 0]
            vq1 = vv[i, 0] * q[0, 1] + vv[i, 1] * q[1, 1]
            prr[i, 0] = (gp[i, 0] + g02 * gp[i, 2]) + ((vq0 * vv[0, 0] + vq1 * vv[0, 1]) + cx[i, 0])
            prr[i, 1] = (gp[i, 1] + g12 * gp[i, 2]) + ((vq0 * vv[1, 0] + vq1 * vv[1, 1]) + cx[i, 1])
            prr[i, 2] = gp[i, 2] + ((vq0 * vv[2, 0] + vq1 * vv[2, 1]) + cx[i, 2])
        for i in range(3):
            for j in range(3):
                P[i, j] = 0.5 * (prr[i, j] + prr[j, i])
        for k in range(3, n):
            a, b = P[0, k] + g02 * P[2, k], P[1, k] + g12 * P[2, k]
            P[0, k], P[1, k] = a, b
            P[k, 0], P[k, 1], P[k, 2] = a, b, P[2, k]
        x[0] = x[0] + dt * v * c
        x[1] = x[1] + dt * v * s
        x[2] = (th + dt * w + _PI) % _TWO_PI - _PI

    @numba.njit(numba.void(_vec, _mat, _mat, _f8[:, :, ::1], _mat, _f8, numba.boolean[:, ::1], _mat, _mat, _mat,
                           _vec), cache=True)
    def simulate_trace(x, P, u, qs, cx, dt, seen, ranges, bearings, R, totals):
        """The filter's covariance along a known mean motion, with zero-innovation updates.

        For each tick ``k``: the euler predict with the corrected odometry ``u[k]`` and its
        noise ``qs[k]`` (2x2) and ``cx`` (3x3), then :func:`sparse_update` by the
        observation ``(ranges[k, j], bearings[k, j])`` of every landmark ``j`` with
        ``seen[k, j]``, in slot order. ``x`` and ``P`` (C-contiguous) are changed in place.

        ``totals`` (length 3) receives ``status`` (:data:`UPDATE_OK`, or the first failing
        update's status), the sum over the ticks of ``trace(P)`` after each, and the final
        ``trace(P)``. On a failed update the simulation stops there.
        """
        n = x.shape[0]
        info = np.empty(UPDATE_INFO_SIZE)
        total = 0.0
        trace = 0.0
        for k in range(u.shape[0]):
            _predict_covariance(x, P, u[k, 0], u[k, 1], dt, qs[k], cx)
            for j in range(seen.shape[1]):
                if seen[k, j]:
                    b = (bearings[k, j] + _PI) % _TWO_PI - _PI
                    sparse_update(x, P, R, j, ranges[k, j], b, info)
                    if info[0] != UPDATE_OK:
                        totals[0], totals[1], totals[2] = info[0], total, trace
                        return
            trace = 0.0
            for i in range(n):
                trace += P[i, i]
            total += trace
        totals[0], totals[1], totals[2] = UPDATE_OK, total, trace

    COMPILE_SECONDS = time.perf_counter() - _start
    del _start
    __all__ += ["mahalanobis_state", "sparse_update", "reframe", "simulate_trace"]


def mahalanobis_to_landmarks(pose, landmarks, P, R, z) -> np.ndarray:
    """Numba form of :func:`.association.mahalanobis_to_landmarks`, with the same arguments,
    result and semantics (``inf`` where ``S_j`` is not positive definite; a landmark on the
    robot handled with ``q`` floored at the smallest normal float).

    Raises:
        RuntimeError: numba is not available (:data:`HAVE_NUMBA` is ``False``).
    """
    if not HAVE_NUMBA:
        raise RuntimeError("numba is not available")
    pose = np.ascontiguousarray(pose, dtype=float).reshape(-1)
    landmarks = np.ascontiguousarray(landmarks, dtype=float).reshape(-1, 2)
    P = np.asarray(P, dtype=float)
    R = np.ascontiguousarray(R, dtype=float)
    m = landmarks.shape[0]
    # the kernel does not bounds-check its reads
    if pose.shape != (3,) or R.shape != (2, 2) or P.ndim != 2 or min(P.shape) < 3 + 2 * m:
        raise ValueError(f"need a (3,) pose, (m, 2) landmarks, a (3 + 2m)-square P and a 2x2 R; got "
                         f"{pose.shape}, {landmarks.shape}, {P.shape}, {R.shape}")
    return _mahalanobis_kernel(pose, landmarks, P, R, float(z[0]), float(z[1]))
