"""Same-session PyTorch reference for the DDPG update's entries of docs/results.md
(#ddpg-engineering; design: docs/ddpg.md): one DDPG update of the `--arch imagine`
MA actor/critic from /work/shared/bench/torch_ddpg.py (frozen critic in the actor loss, the
script's fastest 'imagine' configuration), timed per update, wall and process CPU time.

usage: python3 torch_ddpg_imagine.py [--iters 12] [--threads 2] [--batch 1536 --batch 256]
                                     [--device cpu|cuda] [--baseline-dir DIR]

--device cuda moves the four networks, their optimisers' parameters and the batch to the GPU
and synchronises before reading each update's clock. --baseline-dir names the folder holding
torch_ddpg.py (default /work/shared/bench; deploy/device_check.sh carries a copy in its kit).
"""
import argparse
import statistics
import sys
import time

ap = argparse.ArgumentParser()
ap.add_argument('--iters', type=int, default=12)
ap.add_argument('--warmup', type=int, default=3)
ap.add_argument('--threads', type=int, default=2)
ap.add_argument('--batch', type=int, action='append')
ap.add_argument('--polyak-every', type=int, default=1)
ap.add_argument('--device', default='cpu', choices=['cpu', 'cuda'])
ap.add_argument('--baseline-dir', default='/work/shared/bench')
args = ap.parse_args()
sys.path.insert(0, args.baseline_dir)
import torch  # noqa: E402
import torch_ddpg as T  # noqa: E402

dev = torch.device(args.device)
if args.device == 'cuda' and not torch.cuda.is_available():
    sys.exit('torch_ddpg_imagine.py: --device cuda, but torch sees no CUDA device')
sync = torch.cuda.synchronize if args.device == 'cuda' else (lambda: None)
torch.manual_seed(0)
torch.set_num_threads(args.threads)
where = torch.cuda.get_device_name(0) if args.device == 'cuda' else torch.backends.cpu.get_cpu_capability()
print(f'# torch {torch.__version__} {where} device={args.device} threads={args.threads} '
      f'arch=imagine objloop=0 freeze_critic=1 polyak_every={args.polyak_every}')
for B in args.batch or [1536, 256]:
    agent = T.DDPG('imagine', False, True, args.polyak_every)
    # Module.to moves each parameter's data in place, so the optimisers (no state before their
    # first step) and the Polyak lists keep pointing at the moved parameters.
    for net in (agent.actor, agent.critic, agent.actor_t, agent.critic_t):
        net.to(dev)
    agent.idx = agent.idx.to(dev)
    o, o2, g, a, r = (t.to(dev) for t in T.batch(B))
    wall, cpu = [], []
    for i in range(args.warmup + args.iters):
        sync()
        t0, c0 = time.perf_counter(), time.process_time()
        agent.update(o, o2, g, a, r)
        sync()
        t1, c1 = time.perf_counter(), time.process_time()
        if i >= args.warmup:
            wall.append((t1 - t0) * 1e3)
            cpu.append((c1 - c0) * 1e3)
    fl = T.ddpg_flops_analytic(B, 'imagine', True)['total']
    print(f'torch {args.device} B={B:5d} wall min {min(wall):8.2f} med {statistics.median(wall):8.2f} ms  '
          f'cpu med {statistics.median(cpu):8.2f} ms  {fl / 1e9:.3f} GFLOP/update')
