"""The cost of `ti.svd` in a serial Taichi loop, as the solver makes it once per sand or snow
particle per substep (~75% of the MPM's time here), for work on a cheaper SVD (issue 2):

    .venv/bin/python generator/python/bench_svd.py

It prints CPU-ns per call and the worst reconstruction error |U S V^T - F| for the default
(5 Jacobi sweeps), for fewer sweeps, and for sweeps warm-started from the previous substep's V
(the SVD of F V_prev, then V = V_prev W), on deformation gradients near the identity.
"""

import os
import time

os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "0"
import taichi as ti  # noqa: E402

N, REPS = 4096, 30


def main():
    ti.init(arch=ti.cpu, cpu_max_num_threads=1, log_level=ti.ERROR, offline_cache=False)
    # Taichi's own 3x3 SVD with its sweep count exposed (ti.svd fixes 5 for f32).
    from taichi._funcs import _svd3d

    F = ti.Matrix.field(3, 3, ti.f32, N)  # this substep's deformation gradients
    V_prev = ti.Matrix.field(3, 3, ti.f32, N)  # the last substep's right singular vectors
    checksum = ti.field(ti.f32, ())
    worst = ti.field(ti.f32, ())

    @ti.kernel
    def fill(spread: ti.f32, step: ti.f32):
        eye = ti.Matrix.identity(ti.f32, 3)
        for p in range(N):
            last = eye + spread * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])
            _, _, V = ti.svd(last)
            V_prev[p] = V
            F[p] = (eye + step * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])) @ last

    def kernel(sweeps, warm):
        @ti.kernel
        def run(reps: ti.i32):
            if reps >= 0:  # serial, like the solver's frame kernel
                acc, e = 0.0, 0.0
                for _ in range(reps):
                    for p in range(N):
                        U, S, V = ti.Matrix.zero(ti.f32, 3, 3), ti.Matrix.zero(ti.f32, 3, 3), ti.Matrix.zero(ti.f32, 3, 3)
                        if ti.static(warm):
                            U, S, W = _svd3d(F[p] @ V_prev[p], ti.f32, sweeps)
                            V = V_prev[p] @ W
                        else:
                            U, S, V = _svd3d(F[p], ti.f32, sweeps)
                        acc += S[0, 0] + U[0, 1] + V[2, 2]
                        e = ti.max(e, (U @ S @ V.transpose() - F[p]).norm())
                checksum[None] = acc
                worst[None] = e

        return run

    for spread, step in ((0.05, 1e-3), (1e-4, 1e-3)):
        fill(spread, step)
        print(f"F = (I + {step:g} noise)(I + {spread:g} noise):")
        for warm, sweeps in [(False, s) for s in (5, 4, 3, 2)] + [(True, s) for s in (3, 2, 1)]:
            run = kernel(sweeps, warm)
            run(1)  # compile
            t0 = time.process_time()
            run(REPS)
            ns = 1e9 * (time.process_time() - t0) / (REPS * N)
            print(f"  {'warm' if warm else 'cold'}, {sweeps} sweeps: {ns:4.0f} CPU-ns per call, worst |USV^T - F| {worst[None]:.1e}")


if __name__ == "__main__":
    main()
