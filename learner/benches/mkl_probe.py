"""PyTorch (MKL) side of learner/examples/matmul_probe.rs: times the products it names.

Arguments: --threads N --reps R, then one MxKxN:TT per product (TT: whether the left and the
right operand are transposed views). Prints `info ...` once, then `ms X` per product (minimum
of R calls after 3 warm-up calls), in order. Needs `pip install torch`; a baseline only.
"""
import argparse
import time

import torch

p = argparse.ArgumentParser()
p.add_argument("--threads", type=int, default=1)
p.add_argument("--reps", type=int, default=30)
p.add_argument("products", nargs="+")
a = p.parse_args()
torch.set_num_threads(a.threads)
blas = "mkl" if torch.backends.mkl.is_available() else "not mkl"
print(f"info torch {torch.__version__}, BLAS {blas}, {torch.backends.cpu.get_cpu_capability()}, {a.threads} thread(s)")
for spec in a.products:
    dims, t = spec.split(":")
    m, k, n = map(int, dims.split("x"))
    lhs = torch.rand(k, m).t() if t[0] == "1" else torch.rand(m, k)
    rhs = torch.rand(n, k).t() if t[1] == "1" else torch.rand(k, n)
    for _ in range(3):
        torch.mm(lhs, rhs)
    best = float("inf")
    for _ in range(a.reps):
        t0 = time.perf_counter()
        torch.mm(lhs, rhs)
        best = min(best, time.perf_counter() - t0)
    print(f"ms {best * 1e3:.4f}")
