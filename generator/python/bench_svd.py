"""The cost of one `ti.svd` call in a serial Taichi loop, as the solver makes it once per sand or
snow particle per substep (~75% of the MPM's time here). For work on a cheaper SVD (issue 2):

    .venv/bin/python generator/python/bench_svd.py
"""

import os
import time

os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "0"
import taichi as ti  # noqa: E402

N, REPS = 4096, 50


def main():
    ti.init(arch=ti.cpu, cpu_max_num_threads=1, log_level=ti.ERROR, offline_cache=False)
    F = ti.Matrix.field(3, 3, ti.f32, N)
    out = ti.field(ti.f32, ())

    @ti.kernel
    def fill():
        for p in range(N):  # deformation gradients near the identity, as in a substep
            F[p] = ti.Matrix.identity(ti.f32, 3) + 0.05 * ti.Matrix([[ti.random() - 0.5 for _ in range(3)] for _ in range(3)])

    @ti.kernel
    def svds(reps: ti.i32):
        if reps >= 0:  # serial, like the solver's frame kernel
            acc = 0.0
            for _ in range(reps):
                for p in range(N):
                    U, s, V = ti.svd(F[p])
                    acc += s[0, 0] + U[0, 1] + V[2, 2]
            out[None] = acc

    @ti.kernel
    def loads(reps: ti.i32):
        if reps >= 0:
            acc = 0.0
            for _ in range(reps):
                for p in range(N):
                    G = F[p]
                    acc += G[0, 0] + G[0, 1] + G[2, 2]
            out[None] = acc

    fill()
    for kernel in (loads, svds):
        kernel(1)  # compile
        t0 = time.process_time()
        kernel(REPS)
        print(f"{kernel.__name__}: {1e9 * (time.process_time() - t0) / (REPS * N):.0f} CPU-ns per particle")


if __name__ == "__main__":
    main()
