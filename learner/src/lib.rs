//! The learner role: replay shards with the modular buffer and batch sampling (`replay`),
//! reward-guided goal substitution with the s_T acceptance tests (`hindsight`), the DDPG update
//! (`ddpg`, its loss terms in `ddpg::losses`), and the process: its state and start
//! (`learner`), the epoch loop of both schedules (`epoch`), the cycle's episodes in lock-step
//! and free-running (`lockstep`, `free_running`), storing and one update (`train`), the end of an epoch (`evaluate`), the records (`record`), the checkpoint
//! (`checkpoint`), its ports (`ports`) and its copy of the reward function (`scorer`).

mod checkpoint;
pub mod ddpg;
mod epoch;
mod evaluate;
mod free_running;
pub mod hindsight;
pub mod learner;
mod lockstep;
pub mod metrics;
mod peers;
mod ports;
mod record;
pub mod replay;
pub mod scorer;
mod train;

#[cfg(test)]
mod memory_tests;
#[cfg(test)]
mod replay_tests;

pub use ddpg::{Batch, Ddpg, DdpgError, PhaseTimes, UpdateOptions, UpdateStats};

/// Keep freed tensor buffers in the process heap (glibc only; a no-op elsewhere).
///
/// burn allocates and frees multi-MB buffers on every operation. With glibc's defaults these
/// come from fresh `mmap`s (or are trimmed back to the OS), so each one is page-faulted and
/// zeroed again: many page faults per update and a visible share of its CPU time in the
/// kernel (profiled: docs/results.md#ddpg-difference-2026-12-13). Raising the mmap and trim
/// thresholds (to 256 MiB / 1 GiB) makes the heap reuse them. Call once at process start,
/// before the first tensor operation. Returns false if glibc refused.
pub fn tune_allocator() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    unsafe {
        // SAFETY: mallopt only changes allocator parameters; it is called before other threads
        // allocate heavily, and glibc serialises it with its arena locks anyway.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30) == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// Give the free pages of every malloc arena back to the OS (glibc only; a no-op elsewhere).
///
/// [`tune_allocator`]'s thresholds keep glibc from ever trimming, which is what the updates
/// want, but an epoch's end leaves transients of the replay's size: encoding a checkpoint
/// takes ≈ 2× its bytes, decoding one on a restart as much. Freed into the heap, their pages
/// stayed resident: at a full run's replay a restored learner held far more after its first
/// checkpoint than the original; trimmed, about as much
/// (docs/results.md#learner-memory-2026-12-24). Called after each checkpoint write and restore;
/// the next update faults its buffers in again, once.
pub fn trim_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free memory; it takes the arenas' locks itself.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Size the global rayon pool, the one gemm uses, for the learner: half the cores.
///
/// Without gradient shards (`learner.grad_shards = 1`, or burn autodiff) each DDPG update runs
/// its critic side and its actor step on two OS threads (concurrent steps), both calling gemm
/// through the global rayon pool. On a 2-core machine a one-thread pool was fastest
/// (docs/results.md#gemm-pool-2026-12-13), so the pool gets half the cores. The sharded host
/// path runs its shards on threads of its own, one per core, each shard's gemm on its thread.
/// RAYON_NUM_THREADS overrides.
pub fn gemm_threads() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / 2).max(1);
    match rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
    {
        Ok(()) => tracing::info!(threads, cores, "gemm thread pool"),
        Err(e) => tracing::warn!("gemm thread pool left as it is: {e}"),
    }
}
