"""A 3x3 SVD for the MPM's deformation gradients, a quarter to a third of the cost of `ti.svd`.

`ti.svd` (McAdams et al. 2011) runs a fixed five sweeps of approximate Jacobi rotations on F^T F.
Here the rotations are exact (Rutishauser's form of the cyclic Jacobi method, as in Golub & Van
Loan, 8.5), so the sweeps converge quadratically and stop as soon as the off-diagonal is below
f32 resolution: two or three sweeps for the MPM's F, near a rotation. U comes from Gram-Schmidt
on F V, so the singular values are as accurate as F (not square roots of F^T F's eigenvalues).
The solver calls `svd3_pair`, two matrices side by side (~150 ns a matrix against `ti.svd`'s
~600; one alone, `svd3`, ~220). A starting V other than the identity (the last substep's) saves
a sweep when the singular values are well apart, none when F is near a multiple of the
identity, so the solver does not keep one; all measured in `bench_svd.py`.

Conventions match `ti.svd`: U and V are rotations (det +1), the singular values are sorted
descending, and the last one carries the sign of det F.
"""

import taichi as ti

# Off-diagonal of V^T F^T F V against its trace at which the sweeps stop: f32's resolution.
TOLERANCE = 1e-7


@ti.func
def _rotate(A, V, p: ti.template(), q: ti.template()):
    """Zeroes A[p, q] of the symmetric A with an exact Jacobi rotation; V accumulates it."""
    apq = A[p, q]
    d = A[q, q] - A[p, p]
    # The smaller rotation (at most 45 degrees) in Rutishauser's form, which neither overflows
    # nor divides by apq: tan = 2 apq sign(d) / h with h = |d| + sqrt(d^2 + 4 apq^2), so
    # cos = h / sqrt(h^2 + 4 apq^2) and the diagonal moves by tan * apq = sign(d) (r - |d|) / 2.
    # One square root and one reciprocal square root in the chain; the 1e-18 makes A = 0 (h = 0)
    # the identity rotation.
    sign = 1.0 if d >= 0.0 else -1.0
    r = ti.sqrt(d * d + 4.0 * apq * apq)
    h = ti.abs(d) + r + 1e-18
    k = 1.0 / ti.sqrt(h * h + 4.0 * apq * apq)
    c = h * k
    s = 2.0 * apq * sign * k
    shift = 0.5 * sign * (r - ti.abs(d))
    o = ti.static(3 - p - q)  # the third index
    arp, arq = A[o, p], A[o, q]
    A[p, p] -= shift
    A[q, q] += shift
    A[p, q] = 0.0
    A[q, p] = 0.0
    A[o, p] = c * arp - s * arq
    A[p, o] = A[o, p]
    A[o, q] = s * arp + c * arq
    A[q, o] = A[o, q]
    for i in ti.static(range(3)):
        vip, viq = V[i, p], V[i, q]
        V[i, p] = c * vip - s * viq
        V[i, q] = s * vip + c * viq
    return A, V


@ti.func
def _swap_columns(V, S, i: ti.template(), j: ti.template()):
    """Swaps columns i and j of V (negating one, so det V stays +1) and the entries of S."""
    if S[i] < S[j]:
        for k in ti.static(range(3)):
            vki = V[k, i]
            V[k, i] = V[k, j]
            V[k, j] = -vki
        si = S[i]
        S[i] = S[j]
        S[j] = si
    return V, S


@ti.func
def _sweep(A, V):
    """One cyclic Jacobi sweep: each off-diagonal entry zeroed once."""
    A, V = _rotate(A, V, 0, 1)
    A, V = _rotate(A, V, 0, 2)
    A, V = _rotate(A, V, 1, 2)
    return A, V


@ti.func
def _converged(A, scale):
    """Whether the off-diagonal part is below f32 resolution of the diagonal (`scale`)."""
    return ti.abs(A[0, 1]) + ti.abs(A[0, 2]) + ti.abs(A[1, 2]) <= scale


@ti.func
def _finish(F, A, V):
    """U, Sigma, V from the diagonalised A = V^T F^T F V."""
    # Sort by the squared singular values, so U's Gram-Schmidt starts from the best-conditioned
    # column (a bubble sort of three).
    S2 = ti.Vector([A[0, 0], A[1, 1], A[2, 2]])
    V, S2 = _swap_columns(V, S2, 0, 1)
    V, S2 = _swap_columns(V, S2, 1, 2)
    V, S2 = _swap_columns(V, S2, 0, 1)
    # Re-orthonormalise V: a V carried from substep to substep as the next start would collect
    # rounding over a trajectory's ~10^4 substeps, and even after a few rotations from I it halves
    # the worst |V^T V - I| (1.4e-6 -> 9e-7 in bench_svd.py) at no time we could measure.
    v0 = ti.Vector([V[0, 0], V[1, 0], V[2, 0]]).normalized()
    v1 = ti.Vector([V[0, 1], V[1, 1], V[2, 1]])
    v1 = (v1 - v0.dot(v1) * v0).normalized()
    v2 = v0.cross(v1)
    # U by Gram-Schmidt on F V: its columns are sigma_i u_i up to the rotations' residual.
    b0, b1, b2 = F @ v0, F @ v1, F @ v2
    s0 = b0.norm()
    u0 = ti.Vector([1.0, 0.0, 0.0])
    if s0 > 1e-30:
        u0 = b0 / s0
    w1 = b1 - u0.dot(b1) * u0
    s1 = w1.norm()
    u1 = ti.Vector([0.0, 0.0, 0.0])
    if s1 > 1e-30 * ti.max(s0, 1.0):
        u1 = w1 / s1
    else:
        # F has rank one or less: any unit vector normal to u0 completes U.
        a = ti.Vector([0.0, 1.0, 0.0]) if ti.abs(u0[0]) > 0.5 else ti.Vector([1.0, 0.0, 0.0])
        u1 = (a - u0.dot(a) * u0).normalized()
    u2 = u0.cross(u1)
    s2 = u2.dot(b2)  # negative when det F is
    U = ti.Matrix.cols([u0, u1, u2])
    V = ti.Matrix.cols([v0, v1, v2])
    sig = ti.Matrix([[s0, 0.0, 0.0], [0.0, s1, 0.0], [0.0, 0.0, s2]])
    return U, sig, V


@ti.func
def svd3(F, V_start, max_sweeps: ti.template()):
    """U, Sigma, V of F (Sigma a diagonal matrix), from V_start (a rotation) as the first guess."""
    B = F @ V_start
    A = B.transpose() @ B
    V = V_start
    scale = TOLERANCE * A.trace()
    for _ in range(max_sweeps):
        if _converged(A, scale):
            break
        A, V = _sweep(A, V)
    return _finish(F, A, V)


@ti.func
def svd3_pair(F0, F1, max_sweeps: ti.template()):
    """svd3 of two matrices at once, from the identity. A sweep is a chain of square roots, each
    waiting on the last; two independent chains side by side keep the core busy
    while one waits (the solver's loops are serial, so this is its only parallelism)."""
    A0 = F0.transpose() @ F0
    A1 = F1.transpose() @ F1
    V0 = ti.Matrix.identity(ti.f32, 3)
    V1 = ti.Matrix.identity(ti.f32, 3)
    scale0, scale1 = TOLERANCE * A0.trace(), TOLERANCE * A1.trace()
    for _ in range(max_sweeps):
        if _converged(A0, scale0) and _converged(A1, scale1):
            break
        A0, V0 = _sweep(A0, V0)
        A1, V1 = _sweep(A1, V1)
    U0, S0, V0 = _finish(F0, A0, V0)
    U1, S1, V1 = _finish(F1, A1, V1)
    return U0, S0, V0, U1, S1, V1


# The kinds of F the accuracy check draws: singular values (largest first) of U diag V^T, with
# U and V random rotations; a negative last value is an inverted element (det F < 0).
ACCURACY_CASES = {
    "near the identity": (1.0, 1.0, 1.0),
    "snow's plastic limits": (1.0075, 1.0, 0.975),
    "two equal values": (1.3, 1.3, 0.6),
    "stretched and squashed": (5.0, 1.0, 0.2),
    "inverted": (1.2, 0.9, -0.5),
    "flattened to a plane": (1.0, 0.5, 0.0),
    "zero": (0.0, 0.0, 0.0),
}


def accuracy(samples, max_sweeps=6):
    """Worst errors of `svd3` and `svd3_pair` over 2 x `samples` F of each of ACCURACY_CASES,
    each perturbed by 1e-4 noise (so `near the identity` is not exactly I). A dict per case of
    the reconstruction error |U S V^T - F| / max(|F|, 1), |U^T U - I| + |V^T V - I|,
    |det U - 1| + |det V - 1|, and how far the singular values are from sorted
    (s0 >= s1 >= |s2|; 0 when they are). Needs ti.init."""
    values = ti.Vector.field(3, ti.f32, ())
    worst = ti.Vector.field(4, ti.f32, ())

    @ti.func
    def draw():
        R1, _s1, R2 = ti.svd(ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)]))
        s = values[None]
        F = R1 @ ti.Matrix([[s[0], 0.0, 0.0], [0.0, s[1], 0.0], [0.0, 0.0, s[2]]]) @ R2.transpose()
        return F + 1e-4 * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])

    @ti.func
    def errors(e, F, U, S, V):
        eye = ti.Matrix.identity(ti.f32, 3)
        e[0] = ti.max(e[0], (U @ S @ V.transpose() - F).norm() / ti.max(F.norm(), 1.0))
        e[1] = ti.max(e[1], (U.transpose() @ U - eye).norm() + (V.transpose() @ V - eye).norm())
        e[2] = ti.max(e[2], ti.abs(U.determinant() - 1.0) + ti.abs(V.determinant() - 1.0))
        e[3] = ti.max(e[3], ti.max(S[1, 1] - S[0, 0], ti.abs(S[2, 2]) - S[1, 1], 0.0))
        return e

    @ti.kernel
    def run(n: ti.i32):
        e = ti.Vector([0.0, 0.0, 0.0, 0.0])
        ti.loop_config(serialize=True)
        for _ in range(n):
            # Both entry points: the pair the solver uses, and the single one.
            F, G = draw(), draw()
            U, S, V, U1, S1, V1 = svd3_pair(F, G, max_sweeps)
            e = errors(e, F, U, S, V)
            e = errors(e, G, U1, S1, V1)
            U, S, V = svd3(F, ti.Matrix.identity(ti.f32, 3), max_sweeps)
            e = errors(e, F, U, S, V)
        worst[None] = e

    result = {}
    for name, s in ACCURACY_CASES.items():
        values[None] = s
        run(samples)
        w = worst[None]
        result[name] = {"reconstruction": w[0], "orthogonality": w[1], "determinant": w[2], "unsorted": w[3]}
    return result
