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
use burn::prelude::*;
use std::process::Command;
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

fn flex_ms(s: &Shape, dev: &Device) -> f64 {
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
            let t = Instant::now();
            drop(a.clone().matmul(b.clone()));
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

/// PyTorch's milliseconds per shape, or why there are none.
fn mkl_ms(threads: usize) -> Result<Vec<f64>, String> {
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
        .arg(REPS.to_string());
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
    let ms: Vec<f64> = text
        .lines()
        .filter_map(|l| l.strip_prefix("ms ")?.parse().ok())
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
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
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
    println!(
        "# matmul probe: burn 0.22.1 flex (gemm 0.19, kernels: {simd}), {threads} thread(s), \
         min of {REPS} calls, allocator tuned: {tuned}"
    );
    let dev = Device::flex();
    let flex: Vec<f64> = SHAPES.iter().map(|s| flex_ms(s, &dev)).collect();
    let mkl = if args.iter().any(|a| a == "--no-torch") {
        Err("--no-torch".to_string())
    } else {
        mkl_ms(threads)
    };
    if let Err(why) = &mkl {
        println!("# MKL not measured ({why}); `pip install torch` to compare in the same run");
    }
    println!(
        "{:>16}  {:<38} {:>9} {:>9} {:>9} {:>7}",
        "m×k×n", "product", "flex ms", "flex GF/s", "MKL GF/s", "flex/MKL"
    );
    for (i, s) in SHAPES.iter().enumerate() {
        let gflop = 2.0 * (s.m * s.k * s.n) as f64 / 1e9;
        let dims = format!("{}×{}×{}", s.m, s.k, s.n);
        let (mkl_gf, ratio) = match &mkl {
            Ok(ms) => (
                format!("{:.1}", gflop / ms[i] * 1e3),
                format!("{:.0} %", 100.0 * ms[i] / flex[i]),
            ),
            Err(_) => ("-".into(), "-".into()),
        };
        println!(
            "{dims:>16}  {:<38} {:>9.3} {:>9.1} {mkl_gf:>9} {ratio:>7}",
            s.what,
            flex[i],
            gflop / flex[i] * 1e3
        );
    }
}
