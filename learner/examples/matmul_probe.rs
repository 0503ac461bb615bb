//! Probe: flex's matmul GFLOP/s on the DDPG update's shapes, next to MKL's in the same run.
//!
//! `cargo run --release -p imagine-learner --example matmul_probe -- [THREADS] [--no-torch]`
//! (THREADS: rayon threads, default 1). Each shape is timed as the update runs it — forward
//! `x·W`, weight gradient `xᵀ·dy` and input gradient `dy·Wᵀ` of a per-object layer over the
//! 4,608 object rows of a B = 1536 batch, with the transposed operands as strided views — as
//! the minimum of 30 calls after a warm-up, with the learner's allocator settings. Then, when
//! `python3 -c 'import torch'` works, `learner/benches/mkl_probe.py` times the same products
//! with PyTorch (MKL) at the same thread count, and the table prints flex as a share of MKL:
//! the machine changes between sessions, so only the ratio measured together means anything.
//!
//! `-- T --per-core` times T copies of each product at once, one per thread, each a
//! single-thread gemm (its own one-thread rayon pool): how the learner's gradient shards use
//! T cores (`learner.grad_shards`), where gemm never splits one product across threads. Both
//! sides run the same way (MKL: T Python threads, one MKL thread each), every call started
//! together behind a barrier; the GFLOP/s column is the copies' sum. MKL's single product on T
//! threads, what PyTorch does with T threads, is printed beside it.
use burn::prelude::*;
use std::process::Command;
use std::sync::Barrier;
use std::time::Instant;

/// One product of the update: rows, inner size, columns, and which operand is transposed.
struct Shape {
    what: &'static str,
    m: usize,
    k: usize,
    n: usize,
    lhs_t: bool,
    rhs_t: bool,
}

const SHAPES: [Shape; 5] = [
    Shape {
        what: "per-object layer, forward x·W",
        m: 4608,
        k: 256,
        n: 252,
        lhs_t: false,
        rhs_t: false,
    },
    Shape {
        what: "per-object layer, weight grad xᵀ·dy",
        m: 256,
        k: 4608,
        n: 252,
        lhs_t: true,
        rhs_t: false,
    },
    Shape {
        what: "per-object layer, input grad dy·Wᵀ",
        m: 4608,
        k: 252,
        n: 256,
        lhs_t: false,
        rhs_t: true,
    },
    Shape {
        what: "critic first layer, forward",
        m: 1536,
        k: 261,
        n: 256,
        lhs_t: false,
        rhs_t: false,
    },
    Shape {
        what: "one shard's layer (B = 256 × 3)",
        m: 768,
        k: 256,
        n: 252,
        lhs_t: false,
        rhs_t: false,
    },
];
const REPS: usize = 30;

impl Shape {
    /// The product's floating-point operations, in GFLOP (a multiply-add is two).
    fn gflop(&self) -> f64 {
        2.0 * (self.m * self.k * self.n) as f64 / 1e9
    }
}

/// The summed GFLOP/s of `copies` single-thread products of shape `s` run at once, each
/// call started together (so no copy is timed while the others are idle).
fn flex_per_core_gflops(s: &Shape, copies: usize) -> f64 {
    let start = Barrier::new(copies);
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..copies)
            .map(|_| {
                scope.spawn(|| {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .expect("a one-thread rayon pool");
                    pool.install(|| flex_ms_synced(s, &Device::flex(), &start))
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| s.gflop() / w.join().expect("a probe thread panicked") * 1e3)
            .sum()
    })
}

fn flex_ms(s: &Shape, dev: &Device) -> f64 {
    flex_ms_synced(s, dev, &Barrier::new(1))
}

/// Min ms of [`REPS`] calls, each started behind `start` (a barrier of one when alone).
fn flex_ms_synced(s: &Shape, dev: &Device, start: &Barrier) -> f64 {
    let operand = |rows, cols, t: bool| {
        let dims = if t { [cols, rows] } else { [rows, cols] };
        let x = Tensor::<2>::random(dims, burn::tensor::Distribution::Default, dev);
        if t { x.transpose() } else { x }
    };
    let (a, b) = (operand(s.m, s.k, s.lhs_t), operand(s.k, s.n, s.rhs_t));
    for _ in 0..3 {
        drop(a.clone().matmul(b.clone()));
    }
    (0..REPS)
        .map(|_| {
            start.wait();
            let t = Instant::now();
            drop(a.clone().matmul(b.clone()));
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

/// PyTorch's milliseconds per shape (one per copy when `copies` > 1: that many concurrent
/// single-thread products), or why there are none.
fn mkl_ms(threads: usize, copies: usize) -> Result<Vec<Vec<f64>>, String> {
    // From the repository root first: a probe binary carried to another machine (the device
    // check's kit, deploy/device_check.sh) finds the script there, not at its build path.
    let here = "learner/benches/mkl_probe.py";
    let script = if std::path::Path::new(here).is_file() {
        here
    } else {
        concat!(env!("CARGO_MANIFEST_DIR"), "/benches/mkl_probe.py")
    };
    let mut cmd = Command::new("python3");
    cmd.arg(script)
        .arg("--threads")
        .arg(threads.to_string())
        .arg("--reps")
        .arg(REPS.to_string())
        .arg("--copies")
        .arg(copies.to_string());
    for s in &SHAPES {
        cmd.arg(format!(
            "{}x{}x{}:{}{}",
            s.m, s.k, s.n, s.lhs_t as u8, s.rhs_t as u8
        ));
    }
    let out = cmd.output().map_err(|e| format!("python3: {e}"))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr)
            .lines()
            .last()
            .unwrap_or("")
            .to_string());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let ms: Vec<Vec<f64>> = text
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l
                .strip_prefix("ms ")?
                .split_whitespace()
                .map(|x| x.parse().ok())
                .collect::<Option<_>>()?;
            (v.len() == copies).then_some(v)
        })
        .collect();
    if ms.len() != SHAPES.len() {
        return Err(format!("unexpected output from {script}: {text}"));
    }
    if let Some(info) = text.lines().find_map(|l| l.strip_prefix("info ")) {
        println!("# PyTorch: {info}");
    }
    Ok(ms)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let threads: usize = args.iter().find_map(|a| a.parse().ok()).unwrap_or(1);
    let per_core = args.iter().any(|a| a == "--per-core");
    let no_torch = args.iter().any(|a| a == "--no-torch");
    if let Some(bad) = args
        .iter()
        .find(|a| a.parse::<usize>().is_err() && *a != "--per-core" && *a != "--no-torch")
    {
        eprintln!(
            "matmul_probe: unknown argument {bad} (expected THREADS, --per-core, --no-torch)"
        );
        std::process::exit(2);
    }
    // Per core, each copy has its own one-thread pool; the global one then stays unused.
    rayon::ThreadPoolBuilder::new()
        .num_threads(if per_core { 1 } else { threads })
        .build_global()
        .unwrap();
    let tuned = imagine_learner::tune_allocator();
    #[cfg(target_arch = "x86_64")]
    let simd = if std::arch::is_x86_feature_detected!("avx512f") {
        "avx512f"
    } else {
        "fma (AVX2)"
    };
    #[cfg(not(target_arch = "x86_64"))]
    let simd = "the target's default";
    let how = if per_core {
        format!(
            "{threads} concurrent single-thread copies (one per core, as the gradient shards run)"
        )
    } else {
        format!("{threads} thread(s)")
    };
    println!(
        "# matmul probe: burn 0.22.1 flex (gemm 0.19, kernels: {simd}), {how}, \
         min of {REPS} calls, allocator tuned: {tuned}"
    );
    let dev = Device::flex();
    // flex's GFLOP/s per shape (summed over the copies per core).
    let flex: Vec<f64> = SHAPES
        .iter()
        .map(|s| {
            if per_core {
                flex_per_core_gflops(s, threads)
            } else {
                s.gflop() / flex_ms(s, &dev) * 1e3
            }
        })
        .collect();
    let measure = |copies| {
        if no_torch {
            Err("--no-torch".to_string())
        } else {
            mkl_ms(if copies > 1 { 1 } else { threads }, copies)
        }
    };
    // MKL the same way, and (per core) MKL's one product on all the threads.
    let mkl = measure(if per_core { threads } else { 1 });
    let mkl_threaded = if per_core { Some(measure(1)) } else { None };
    if let Err(why) = &mkl {
        println!("# MKL not measured ({why}); `pip install torch` to compare in the same run");
    }
    let sum_gf = |s: &Shape, ms: &[f64]| ms.iter().map(|m| s.gflop() / m * 1e3).sum::<f64>();
    let cell = |r: &Result<Vec<Vec<f64>>, String>, i: usize| match r {
        Ok(ms) => {
            let gf = sum_gf(&SHAPES[i], &ms[i]);
            (format!("{gf:.1}"), format!("{:.0} %", 100.0 * flex[i] / gf))
        }
        Err(_) => ("-".into(), "-".into()),
    };
    print!("{:>16}  {:<38}", "m×k×n", "product");
    if !per_core {
        print!(" {:>9}", "flex ms");
    }
    print!(
        " {:>9} {:>9} {:>8}",
        if per_core { "flex ΣGF/s" } else { "flex GF/s" },
        if per_core { "MKL ΣGF/s" } else { "MKL GF/s" },
        "flex/MKL"
    );
    if per_core {
        print!(
            " {:>14} {:>9}",
            format!("MKL {threads} threads"),
            "flex/that"
        );
    }
    println!();
    for (i, s) in SHAPES.iter().enumerate() {
        let dims = format!("{}×{}×{}", s.m, s.k, s.n);
        let (mkl_gf, ratio) = cell(&mkl, i);
        print!("{dims:>16}  {:<38}", s.what);
        if !per_core {
            print!(" {:>9.3}", s.gflop() / flex[i] * 1e3);
        }
        print!(" {:>9.1} {mkl_gf:>9} {ratio:>8}", flex[i]);
        if let Some(r) = &mkl_threaded {
            let (gf, ratio) = cell(r, i);
            print!(" {gf:>14} {ratio:>9}");
        }
        println!();
    }
}
