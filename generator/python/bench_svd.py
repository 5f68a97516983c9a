"""The cost and accuracy of the solver's 3x3 SVD in a serial Taichi loop, as the solver makes it
once per sand or snow particle per substep (the MPM's largest part, issue 2):

    .venv/bin/python generator/python/bench_svd.py

It prints CPU-ns per call and the worst reconstruction error |U S V^T - F| and departure from
orthogonality |V^T V - I| for Taichi's `ti.svd` (5 approximate Jacobi sweeps from the identity,
fewer as a comparison) and for `hgbench_svd.svd3` (exact rotations, from the identity or
warm-started from the previous substep's V), on deformation gradients near the identity, and
once more along a 20,000-substep trajectory that carries V from substep to substep.
"""

import os
import sys
import time

os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "0"
import taichi as ti  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from hgbench_svd import svd3, svd3_pair  # noqa: E402

N, REPS, TRAJECTORY = 4096, 30, 20000


def main():
    ti.init(arch=ti.cpu, cpu_max_num_threads=1, log_level=ti.ERROR, offline_cache=False)
    # Taichi's own 3x3 SVD with its sweep count exposed (ti.svd fixes 5 for f32).
    from taichi._funcs import _svd3d

    F = ti.Matrix.field(3, 3, ti.f32, N)  # this substep's deformation gradients
    V_prev = ti.Matrix.field(3, 3, ti.f32, N)  # the last substep's right singular vectors
    checksum = ti.field(ti.f32, ())
    worst = ti.Vector.field(2, ti.f32, ())

    @ti.kernel
    def fill(spread: ti.f32, step: ti.f32):
        eye = ti.Matrix.identity(ti.f32, 3)
        for p in range(N):
            last = eye + spread * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])
            _, _, V = ti.svd(last)
            V_prev[p] = V
            F[p] = (eye + step * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])) @ last

    def kernel(method, sweeps):
        @ti.func
        def errors(F, U, S, V, e, o):
            eye = ti.Matrix.identity(ti.f32, 3)
            e = ti.max(e, (U @ S @ V.transpose() - F).norm())
            o = ti.max(o, (V.transpose() @ V - eye).norm() + (U.transpose() @ U - eye).norm())
            return e, o

        @ti.kernel
        def run(reps: ti.i32):
            if reps >= 0:  # serial, like the solver's frame kernel
                acc, e, o = 0.0, 0.0, 0.0
                eye = ti.Matrix.identity(ti.f32, 3)
                for _ in range(reps):
                    if ti.static(method == "exact, pairs"):
                        for q in range(N // 2):
                            U, S, V, U1, S1, V1 = svd3_pair(F[2 * q], F[2 * q + 1], sweeps)
                            acc += S[0, 0] + U[0, 1] + V[2, 2] + S1[0, 0] + U1[0, 1] + V1[2, 2]
                            if reps == 1:  # the error pass; the timed passes measure the SVD alone
                                e, o = errors(F[2 * q], U, S, V, e, o)
                                e, o = errors(F[2 * q + 1], U1, S1, V1, e, o)
                    else:
                        for p in range(N):
                            U, S, V = (
                                ti.Matrix.zero(ti.f32, 3, 3),
                                ti.Matrix.zero(ti.f32, 3, 3),
                                ti.Matrix.zero(ti.f32, 3, 3),
                            )
                            if ti.static(method == "ti.svd"):
                                U, S, V = _svd3d(F[p], ti.f32, sweeps)
                            elif ti.static(method == "exact, cold"):
                                U, S, V = svd3(F[p], eye, sweeps)
                            else:
                                U, S, V = svd3(F[p], V_prev[p], sweeps)
                            acc += S[0, 0] + U[0, 1] + V[2, 2]
                            if reps == 1:
                                e, o = errors(F[p], U, S, V, e, o)
                checksum[None] = acc
                if reps == 1:
                    worst[None] = [e, o]

        return run

    methods = (
        [("ti.svd", s) for s in (5, 4)]
        + [("exact, cold", s) for s in (3, 6)]
        + [("exact, warm", s) for s in (2, 6)]
        + [("exact, pairs", 6)]
    )
    for spread, step in ((0.05, 1e-3), (1e-4, 1e-3), (0.5, 1e-2)):
        fill(spread, step)
        print(f"F = (I + {step:g} noise)(I + {spread:g} noise):")
        for method, sweeps in methods:
            run = kernel(method, sweeps)
            run(1)  # compile, and the errors
            t0 = time.process_time()
            run(REPS)
            ns = 1e9 * (time.process_time() - t0) / (REPS * N)
            e, o = worst[None]
            print(
                f"  {method:12s} {'' if method == 'ti.svd' else 'up to'} {sweeps} sweeps: {ns:4.0f} CPU-ns per call, "
                f"worst |USV^T - F| {e:.1e}, |U^TU - I| + |V^TV - I| {o:.1e}"
            )

    trajectory()


def trajectory():
    """A snow-like particle over many substeps of a random velocity gradient, V carried along:
    F <- (I + C) F, its SVD, then the plasticity clamp of the singular values."""
    worst = ti.Vector.field(2, ti.f32, ())

    @ti.kernel
    def run(sweeps: ti.template()):
        e, o = 0.0, 0.0
        eye = ti.Matrix.identity(ti.f32, 3)
        ti.loop_config(serialize=True)
        for _ in range(64):
            F, V = eye, eye
            for _step in range(TRAJECTORY):
                C = 4e-3 * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])
                F = (eye + C) @ F
                U, S, V = svd3(F, V, sweeps)
                e = ti.max(e, (U @ S @ V.transpose() - F).norm())
                o = ti.max(o, (V.transpose() @ V - eye).norm())
                for d in ti.static(range(3)):
                    S[d, d] = ti.min(ti.max(S[d, d], 1.0 - 2.5e-2), 1.0 + 7.5e-3)
                F = U @ S @ V.transpose()
        worst[None] = [e, o]

    for sweeps in (2, 5):
        run(sweeps)
        e, o = worst[None]
        print(
            f"64 trajectories of {TRAJECTORY} substeps, warm, up to {sweeps} sweeps: "
            f"worst |USV^T - F| {e:.1e}, |V^TV - I| {o:.1e}"
        )


if __name__ == "__main__":
    main()
