"""Same-session PyTorch reference for docs/ddpg.md: one DDPG update of the `--arch imagine`
MA actor/critic from /work/shared/bench/torch_ddpg.py (frozen critic in the actor loss, the
script's fastest 'imagine' configuration), timed per update, wall and process CPU time.

usage: python3 torch_ddpg_imagine.py [--iters 12] [--threads 2] [--batch 1536 --batch 256]
"""
import argparse
import statistics
import sys
import time

sys.path.insert(0, '/work/shared/bench')
import torch  # noqa: E402
import torch_ddpg as T  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument('--iters', type=int, default=12)
ap.add_argument('--warmup', type=int, default=3)
ap.add_argument('--threads', type=int, default=2)
ap.add_argument('--batch', type=int, action='append')
ap.add_argument('--polyak-every', type=int, default=1)
args = ap.parse_args()
torch.manual_seed(0)
torch.set_num_threads(args.threads)
print(f'# torch {torch.__version__} {torch.backends.cpu.get_cpu_capability()} threads={args.threads} '
      f'arch=imagine objloop=0 freeze_critic=1 polyak_every={args.polyak_every}')
for B in args.batch or [1536, 256]:
    agent = T.DDPG('imagine', False, True, args.polyak_every)
    o, o2, g, a, r = T.batch(B)
    wall, cpu = [], []
    for i in range(args.warmup + args.iters):
        t0, c0 = time.perf_counter(), time.process_time()
        agent.update(o, o2, g, a, r)
        t1, c1 = time.perf_counter(), time.process_time()
        if i >= args.warmup:
            wall.append((t1 - t0) * 1e3)
            cpu.append((c1 - c0) * 1e3)
    fl = T.ddpg_flops_analytic(B, 'imagine', True)['total']
    print(f'torch B={B:5d} wall min {min(wall):8.2f} med {statistics.median(wall):8.2f} ms  '
          f'cpu med {statistics.median(cpu):8.2f} ms  {fl / 1e9:.3f} GFLOP/update')
