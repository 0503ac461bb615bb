"""PyTorch (MKL) side of learner/examples/matmul_probe.rs: times the products it names.

Arguments: --threads N --reps R [--copies C], then one MxKxN:TT per product (TT: whether the
left and the right operand are transposed views). Prints `info ...` once, then `ms X` per
product (minimum of R calls after 3 warm-up calls), in order. With C > 1, C Python threads each
run their own copy of every product at once (torch releases the GIL inside the product; give
--threads 1 for one MKL thread each), every call started together behind a barrier, and the
line is `ms X1 .. XC`, one minimum per copy. Needs `pip install torch`; a baseline only.
"""
import argparse
import threading
import time

import torch

p = argparse.ArgumentParser()
p.add_argument("--threads", type=int, default=1)
p.add_argument("--reps", type=int, default=30)
p.add_argument("--copies", type=int, default=1)
p.add_argument("products", nargs="+")
a = p.parse_args()
blas = "mkl" if torch.backends.mkl.is_available() else "not mkl"
copies = f", {a.copies} concurrent copies" if a.copies > 1 else ""
print(f"info torch {torch.__version__}, BLAS {blas}, {torch.backends.cpu.get_cpu_capability()}, {a.threads} thread(s){copies}")


def best_ms(m, k, n, t, start, out, slot):
    """One copy: its own operands, R calls each started behind `start`; the minimum in ms."""
    # OpenMP's thread count is per calling thread: a new thread starts with all cores.
    torch.set_num_threads(a.threads)
    lhs = torch.rand(k, m).t() if t[0] == "1" else torch.rand(m, k)
    rhs = torch.rand(n, k).t() if t[1] == "1" else torch.rand(k, n)
    for _ in range(3):
        torch.mm(lhs, rhs)
    best = float("inf")
    for _ in range(a.reps):
        start.wait()
        t0 = time.perf_counter()
        torch.mm(lhs, rhs)
        best = min(best, time.perf_counter() - t0)
    out[slot] = best * 1e3


for spec in a.products:
    dims, t = spec.split(":")
    m, k, n = map(int, dims.split("x"))
    start = threading.Barrier(a.copies)
    out = [0.0] * a.copies
    workers = [threading.Thread(target=best_ms, args=(m, k, n, t, start, out, c)) for c in range(a.copies)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    print("ms " + " ".join(f"{x:.4f}" for x in out))
