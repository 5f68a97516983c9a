"""Does this CPU compute bfloat16 natively? bf16 against f32 in libtorch on one thread, at HGN's
shapes: a 512^3 matmul and the pair MLP (k -> 128 -> 128, ReLU) at the row counts of HGN's
particle pairs (8 per particle), particles and coarse cells. Medians of 7 calls after 2 warm-up
calls. On a CPU without AVX512-BF16 or AMX libtorch emulates bf16 (`models::runtime::native_bf16`
then keeps the bench's bf16 points off).

    .venv/bin/python scripts/bf16_probe.py
"""

import time

import torch


def median_seconds(f, calls=7):
    for _ in range(2):
        f()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return sorted(times)[calls // 2]


def main():
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, libtorch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    n = 512
    for dtype in (torch.float32, torch.bfloat16):
        a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
        s = median_seconds(lambda a=a, b=b: a @ b)
        print(f"matmul {n}^3 {str(dtype):15} {2 * n**3 / s / 1e9:7.1f} GFLOP/s")
    for rows, k in [(24000, 259), (24000, 131), (3000, 384), (1200, 384), (150, 384)]:
        ms = {}
        for dtype in (torch.float32, torch.bfloat16):
            x = torch.randn(rows, k, dtype=dtype)
            w1, w2 = torch.randn(k, 128, dtype=dtype), torch.randn(128, 128, dtype=dtype)
            ms[dtype] = 1e3 * median_seconds(lambda x=x, w1=w1, w2=w2: torch.relu(x @ w1) @ w2)
        f, b = ms[torch.float32], ms[torch.bfloat16]
        print(f"MLP [{rows} x {k}] -> 128 -> 128: f32 {f:8.3f} ms, bf16 {b:8.3f} ms, f32 / bf16 {f / b:5.2f}")


if __name__ == "__main__":
    main()
