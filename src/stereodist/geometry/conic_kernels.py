"""Compiled kernels of :mod:`stereodist.geometry.conic` (:mod:`stereodist.jit`).

The per-disc work of :func:`~stereodist.geometry.conic.true_centre_pixels` (undistort
~60 edge points, fit a conic, two normals, the pole, one projection) is a few hundred
small operations: one compiled call per disc (:func:`true_centre_k`). The helpers
are compiled functions too, called by the Python functions of ``conic`` and by the
red circles' refinement (:func:`hf_fit`).

Kept apart from the Python code that calls them: numba's on-disk cache is keyed by
this file's modification time, so editing the callers does not recompile these.

Shapes are documented per function; degenerate input gives NaNs or ok = False, never
an exception.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.lens_kernels import project_normalised_k, undistort_exact_k
from stereodist.jit import kernel


@kernel
def hf_fit(p: NDArray, keep: NDArray) -> tuple:
    """Fitzgibbon's direct least-squares ellipse fit in Halir & Flusser's stable form,
    on the points ``p[keep]`` ((N, 2), (N,) bool), in coordinates centred on their
    mean and scaled to unit rms distance.

    Returns (ok, mx, my, s, A, B, C, D, E, F): the mean, the scale and the conic
    ``A x'² + B x'y' + C y'² + D x' + E y' + F = 0`` of x' = (x - mx) / s,
    y' = (y - my) / s; ok False (and NaNs) when fewer than 5 points or no ellipse fits.
    """
    nan = np.nan
    n = 0
    sx = 0.0
    sy = 0.0
    for i in range(p.shape[0]):
        if keep[i]:
            n += 1
            sx += p[i, 0]
            sy += p[i, 1]
    if n < 5:
        return False, nan, nan, nan, nan, nan, nan, nan, nan, nan
    mx = sx / n
    my = sy / n
    ss = 0.0
    for i in range(p.shape[0]):
        if keep[i]:
            dx = p[i, 0] - mx
            dy = p[i, 1] - my
            ss += dx * dx + dy * dy
    s = math.sqrt(ss / n)
    if not s > 0:
        s = 1.0
    inv = 1.0 / s
    # the moments of the design matrix [x², xy, y², x, y, 1] (Dᵀ D)
    x4 = x3y = x2y2 = xy3 = y4 = 0.0
    x3 = x2y = xy2 = y3 = 0.0
    x2 = xy = y2 = x1 = y1 = 0.0
    for i in range(p.shape[0]):
        if keep[i]:
            x = (p[i, 0] - mx) * inv
            y = (p[i, 1] - my) * inv
            xx, xy_, yy = x * x, x * y, y * y
            x4 += xx * xx
            x3y += xx * xy_
            x2y2 += xx * yy
            xy3 += xy_ * yy
            y4 += yy * yy
            x3 += xx * x
            x2y += xx * y
            xy2 += x * yy
            y3 += yy * y
            x2 += xx
            xy += xy_
            y2 += yy
            x1 += x
            y1 += y
    S1 = np.array([[x4, x3y, x2y2], [x3y, x2y2, xy3], [x2y2, xy3, y4]])
    S2 = np.array([[x3, x2y, x2], [x2y, xy2, xy], [xy2, y3, y2]])
    S3 = np.array([[x2, xy, x1], [xy, y2, y1], [x1, y1, float(n)]])
    S3i, ok = _inv3(S3)
    if not ok:
        return False, nan, nan, nan, nan, nan, nan, nan, nan, nan
    T = np.empty((3, 3))  # -S3⁻¹ S2ᵀ
    for i in range(3):
        for j in range(3):
            T[i, j] = -(S3i[i, 0] * S2[j, 0] + S3i[i, 1] * S2[j, 1] + S3i[i, 2] * S2[j, 2])
    M = np.empty((3, 3))  # S1 + S2 T
    for i in range(3):
        for j in range(3):
            M[i, j] = S1[i, j] + (S2[i, 0] * T[0, j] + S2[i, 1] * T[1, j] + S2[i, 2] * T[2, j])
    Mp = np.empty((3, 3))
    for k in range(3):
        Mp[0, k] = 0.5 * M[2, k]
        Mp[1, k] = -M[1, k]
        Mp[2, k] = 0.5 * M[0, k]
    lam = _eig3_real(Mp)
    for e in range(3):
        v, okv = _eigvec3(Mp, lam[e])
        if okv and 4.0 * v[0] * v[2] - v[1] * v[1] > 0:
            D = T[0, 0] * v[0] + T[0, 1] * v[1] + T[0, 2] * v[2]
            E = T[1, 0] * v[0] + T[1, 1] * v[1] + T[1, 2] * v[2]
            F = T[2, 0] * v[0] + T[2, 1] * v[1] + T[2, 2] * v[2]
            return True, mx, my, s, v[0], v[1], v[2], D, E, F
    return False, nan, nan, nan, nan, nan, nan, nan, nan, nan


@kernel
def _inv3(A: NDArray) -> tuple:
    """(inverse of the (3, 3) ``A`` by its adjugate, ok); ok False when singular."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    out = np.empty((3, 3))
    if not (det != 0 and math.isfinite(det)):
        return out, False
    k = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = c00 * k, (c * h - b * i) * k, (b * f - c * e) * k
    out[1, 0], out[1, 1], out[1, 2] = c01 * k, (a * i - c * g) * k, (c * d - a * f) * k
    out[2, 0], out[2, 1], out[2, 2] = c02 * k, (b * g - a * h) * k, (a * e - b * d) * k
    return out, True


@kernel
def _eig3_real(A: NDArray) -> NDArray:
    """(3,) the eigenvalues of the (3, 3) ``A`` (real when ``A`` is similar to a
    symmetric matrix, as the direct fit's ``C⁻¹ M``), descending: the roots of the
    characteristic cubic (trigonometric form; the real parts when rounding makes two
    roots complex)."""
    tr = A[0, 0] + A[1, 1] + A[2, 2]
    c1 = (
        A[0, 0] * A[1, 1]
        - A[0, 1] * A[1, 0]
        + A[0, 0] * A[2, 2]
        - A[0, 2] * A[2, 0]
        + A[1, 1] * A[2, 2]
        - A[1, 2] * A[2, 1]
    )
    det = (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )
    # λ³ + a λ² + b λ + c = 0
    a, b, c = -tr, c1, -det
    Q = (a * a - 3.0 * b) / 9.0
    R = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0
    out = np.empty(3)
    if Q > 0 and R * R < Q * Q * Q:
        sq = math.sqrt(Q)
        th = math.acos(min(max(R / (sq * Q), -1.0), 1.0))
        out[0] = -2.0 * sq * math.cos(th / 3.0) - a / 3.0
        out[1] = -2.0 * sq * math.cos((th + 2.0 * math.pi) / 3.0) - a / 3.0
        out[2] = -2.0 * sq * math.cos((th - 2.0 * math.pi) / 3.0) - a / 3.0
    else:
        u = -math.copysign(1.0, R) * (abs(R) + math.sqrt(max(R * R - Q * Q * Q, 0.0))) ** (1 / 3)
        v = Q / u if u != 0 else 0.0
        out[0] = (u + v) - a / 3.0
        out[1] = out[2] = -0.5 * (u + v) - a / 3.0
    # descending
    if out[0] < out[1]:
        out[0], out[1] = out[1], out[0]
    if out[1] < out[2]:
        out[1], out[2] = out[2], out[1]
    if out[0] < out[1]:
        out[0], out[1] = out[1], out[0]
    return out


@kernel
def _eigvec3(A: NDArray, lam: float) -> tuple:
    """(unit eigenvector (3,) of the (3, 3) ``A`` for its simple eigenvalue ``lam``, ok):
    the longest cross product of two rows of ``A - lam I``."""
    r = A.copy()
    for k in range(3):
        r[k, k] -= lam
    best = np.zeros(3)
    bn = 0.0
    for i, j in ((0, 1), (0, 2), (1, 2)):
        x = r[i, 1] * r[j, 2] - r[i, 2] * r[j, 1]
        y = r[i, 2] * r[j, 0] - r[i, 0] * r[j, 2]
        z = r[i, 0] * r[j, 1] - r[i, 1] * r[j, 0]
        nn = x * x + y * y + z * z
        if nn > bn:
            bn = nn
            best[0], best[1], best[2] = x, y, z
    if not (bn > 0 and math.isfinite(bn)):
        return best, False
    scale = 1.0 / math.sqrt(bn)
    best *= scale
    return best, True


@kernel
def conic6(p: NDArray, keep: NDArray) -> NDArray:
    """(6,) conic ``(A, B, C, D, E, F)`` of the direct fit through ``p[keep]`` in
    ``p``'s coordinates (not normalised); NaNs when no ellipse fits."""
    ok, mx, my, s, A, B, C, D, E, F = hf_fit(p, keep)
    out = np.full(6, np.nan)
    if not ok:
        return out
    # undo the normalisation x' = (x - m) / s
    is2 = 1.0 / (s * s)
    A2, B2, C2 = A * is2, B * is2, C * is2
    out[0], out[1], out[2] = A2, B2, C2
    out[3] = D / s - 2 * A2 * mx - B2 * my
    out[4] = E / s - 2 * C2 * my - B2 * mx
    out[5] = A2 * mx * mx + B2 * mx * my + C2 * my * my - D / s * mx - E / s * my + F
    return out


@kernel
def _conic_of(p: NDArray, keep: NDArray) -> NDArray:
    """(3, 3) conic matrix (unit Frobenius norm, negative inside) of the direct fit
    through ``p[keep]`` in ``p``'s coordinates; NaNs when no ellipse fits."""
    c6 = conic6(p, keep)
    M = np.full((3, 3), np.nan)
    if not np.isfinite(c6).all():
        return M
    A2, B2, C2, D2, E2, F2 = c6[0], c6[1], c6[2], c6[3], c6[4], c6[5]
    M[0, 0], M[0, 1], M[0, 2] = A2, 0.5 * B2, 0.5 * D2
    M[1, 0], M[1, 1], M[1, 2] = 0.5 * B2, C2, 0.5 * E2
    M[2, 0], M[2, 1], M[2, 2] = 0.5 * D2, 0.5 * E2, F2
    nrm = 0.0
    for i in range(3):
        for j in range(3):
            nrm += M[i, j] * M[i, j]
    k = 1.0 / math.sqrt(nrm)
    if A2 + C2 < 0:  # an ellipse: A, C of one sign; negative inside
        k = -k
    M *= k
    return M


@kernel
def _jacobi3(C: NDArray) -> tuple:
    """(eigenvalues (3,) ascending, eigenvectors (3, 3) as rows) of the symmetric
    (3, 3) ``C`` (cyclic Jacobi rotations to machine precision)."""
    A = C.copy()
    V = np.eye(3)
    for _sweep in range(60):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        dg = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if not off > 1e-36 * dg:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # A <- Jᵀ A J
                akp, akq = A[k, p], A[k, q]
                A[k, p] = c * akp - s * akq
                A[k, q] = s * akp + c * akq
            for k in range(3):
                apk, aqk = A[p, k], A[q, k]
                A[p, k] = c * apk - s * aqk
                A[q, k] = s * apk + c * aqk
            for k in range(3):  # eigenvectors as columns of V
                vkp, vkq = V[k, p], V[k, q]
                V[k, p] = c * vkp - s * vkq
                V[k, q] = s * vkp + c * vkq
    w = np.array([A[0, 0], A[1, 1], A[2, 2]])
    order = np.argsort(w)
    wo = np.empty(3)
    Vo = np.empty((3, 3))
    for r in range(3):
        wo[r] = w[order[r]]
        for k in range(3):
            Vo[r, k] = V[k, order[r]]
    return wo, Vo


@kernel
def normals_k(C: NDArray) -> tuple:
    """(the two unit normals (2, 3) of :func:`disc_normals`, ok)."""
    w0, V0 = _jacobi3(C)  # ascending
    out = np.full((2, 3), np.nan)
    npos = (w0[0] > 0) + (w0[1] > 0) + (w0[2] > 0)
    w = np.empty(3)
    V = np.empty((3, 3))
    if npos == 1:  # make two eigenvalues positive: negated, still ascending reversed
        for r in range(3):
            w[r] = -w0[2 - r]
            V[r] = V0[2 - r]
    else:
        w[:] = w0
        V[:] = V0
    # w ascending: w[0] < 0 < w[1] <= w[2]; name them l3 < 0 < l2 <= l1
    l3, l2, l1 = w[0], w[1], w[2]
    if not (l1 - l3 != 0):
        return out, False
    a = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    b = math.sqrt(max(l2 - l3, 0.0) / (l1 - l3))
    for m in range(2):
        sa = a if m == 0 else -a
        vx = sa * V[2, 0] + b * V[0, 0]
        vy = sa * V[2, 1] + b * V[0, 1]
        vz = sa * V[2, 2] + b * V[0, 2]
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        if not nv > 0:
            return out, False
        sg = -1.0 / nv if vz > 0 else 1.0 / nv
        out[m, 0], out[m, 1], out[m, 2] = vx * sg, vy * sg, vz * sg
    return out, True


@kernel
def _pole_k(C: NDArray, nx: float, ny: float, nz: float) -> tuple:
    """(u, v, ok): :func:`centre_image`, ``C⁻¹ n`` through the adjugate of the
    symmetric (3, 3) ``C`` (its scale cancels in the division by the third coordinate)."""
    a, b, d = C[0, 0], C[0, 1], C[0, 2]
    c, e, f = C[1, 1], C[1, 2], C[2, 2]
    A00, A01, A02 = c * f - e * e, d * e - b * f, b * e - c * d
    A11, A12, A22 = a * f - d * d, b * d - a * e, a * c - b * b
    det = a * A00 + b * A01 + d * A02
    if not (det != 0 and math.isfinite(det)):
        return np.nan, np.nan, False
    x = A00 * nx + A01 * ny + A02 * nz
    y = A01 * nx + A11 * ny + A12 * nz
    z = A02 * nx + A12 * ny + A22 * nz
    if z == 0:
        return np.nan, np.nan, False
    return x / z, y / z, True


@kernel
def disc_conic_k(q: NDArray, cam: NDArray, max_iter: int) -> NDArray:
    """:func:`disc_conic` on a camera vector: (3, 3), NaNs when no ellipse fits."""
    if q.shape[0] < 5:
        return np.full((3, 3), np.nan)
    u = undistort_exact_k(q, cam, max_iter)
    return _conic_of(u, np.ones(q.shape[0], np.bool_))


@kernel
def true_centre_k(
    eL: NDArray, eR: NDArray, camL: NDArray, camR: NDArray, R: NDArray, max_iter: int
) -> NDArray:
    """(8,): ok (1 or 0), qL (2), qR (2), n_L (3) of :func:`true_centre_pixels`."""
    out = np.full(8, np.nan)
    out[0] = 0.0
    CL = disc_conic_k(eL, camL, max_iter)
    CR = disc_conic_k(eR, camR, max_iter)
    if not (np.isfinite(CL).all() and np.isfinite(CR).all()):
        return out
    nL, okL = normals_k(CL)
    nR, okR = normals_k(CR)
    if not (okL and okR):
        return out
    # the pair of candidates that agree best once the right one is rotated into L (Rᵀ n)
    nRL = np.empty((2, 3))
    for a in range(2):
        for k in range(3):
            nRL[a, k] = nR[a, 0] * R[0, k] + nR[a, 1] * R[1, k] + nR[a, 2] * R[2, k]
    best, bi, bj = -np.inf, 0, 0
    for a in range(2):
        for b in range(2):
            d = nL[a, 0] * nRL[b, 0] + nL[a, 1] * nRL[b, 1] + nL[a, 2] * nRL[b, 2]
            if d > best:
                best, bi, bj = d, a, b
    n0 = nL[bi, 0] + nRL[bj, 0]
    n1 = nL[bi, 1] + nRL[bj, 1]
    n2 = nL[bi, 2] + nRL[bj, 2]
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if not nn > 0:
        return out
    n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
    m0 = R[0, 0] * n0 + R[0, 1] * n1 + R[0, 2] * n2  # R n
    m1 = R[1, 0] * n0 + R[1, 1] * n1 + R[1, 2] * n2
    m2 = R[2, 0] * n0 + R[2, 1] * n1 + R[2, 2] * n2
    uLx, uLy, ok1 = _pole_k(CL, n0, n1, n2)
    uRx, uRy, ok2 = _pole_k(CR, m0, m1, m2)
    if not (ok1 and ok2):
        return out
    qLx, qLy = project_normalised_k(camL, uLx, uLy)
    qRx, qRy = project_normalised_k(camR, uRx, uRy)
    if not (
        math.isfinite(qLx) and math.isfinite(qLy) and math.isfinite(qRx) and math.isfinite(qRy)
    ):
        return out
    out[0] = 1.0
    out[1], out[2], out[3], out[4] = qLx, qLy, qRx, qRy
    out[5], out[6], out[7] = n0, n1, n2
    return out
