//! Probe: flex matmul throughput for the DDPG shapes, 1 vs N rayon threads.
use burn::prelude::*;
use std::time::Instant;
fn main() {
    let th: usize = std::env::args().nth(1).map_or(2, |v| v.parse().unwrap());
    rayon::ThreadPoolBuilder::new()
        .num_threads(th)
        .build_global()
        .unwrap();
    let dev = Device::flex();
    for (m, k, n) in [
        (4608, 256, 252),
        (256, 4608, 252),
        (4608, 252, 256),
        (1536, 261, 256),
        (768, 256, 252),
    ] {
        let a = Tensor::<2>::random([m, k], burn::tensor::Distribution::Default, &dev);
        let b = Tensor::<2>::random([k, n], burn::tensor::Distribution::Default, &dev);
        let _ = a.clone().matmul(b.clone()).into_data();
        let reps = 20;
        let t = Instant::now();
        for _ in 0..reps {
            let _ = a.clone().matmul(b.clone()).into_data();
        }
        let s = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "th={th} {m}x{k}x{n}: {:.2} ms {:.1} GFLOP/s",
            s * 1e3,
            2.0 * (m * k * n) as f64 / s / 1e9
        );
    }
}
