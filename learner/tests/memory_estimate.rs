//! The launcher's memory check (`imagine_common::config::MemoryNeed`, which cannot link the
//! learner) against the real replay, measured by a counting allocator: a shard reserves
//! exactly `REPLAY_EPISODE_BYTES` per slot, a full one with the most goal lists stays within
//! `REPLAY_LIVE`, and its serialised checkpoint copy within `REPLAY_COPY`. If the replay's
//! layout changes, this fails until the estimate follows.

use imagine_common::alloc_count::{Counting, now, since};
use imagine_common::config::{MemoryNeed, REPLAY_EPISODE_BYTES, REPLAY_LISTS_PER_EPISODE};
use imagine_learner::replay::{BYTES_PER_EPISODE, ReplayShard, noisy_playground_episodes};

#[global_allocator]
static ALLOC: Counting = Counting;

// One test in this binary: the counts are the process's.
#[test]
fn the_memory_estimate_bounds_a_real_replay_shard() {
    assert_eq!(BYTES_PER_EPISODE as u64, REPLAY_EPISODE_BYTES);
    let episodes = noisy_playground_episodes(1);
    let n = 1000u64;
    let reached: Vec<u32> = (0..REPLAY_LISTS_PER_EPISODE as u32).collect();

    let before = now();
    let mut shard = ReplayShard::new(n as usize);
    // Reserved up front, exactly: what a too large policy.buffer_episodes fails on at once.
    assert_eq!(since(before), n * REPLAY_EPISODE_BYTES);
    assert_eq!(shard.heap_bytes() as u64, n * REPLAY_EPISODE_BYTES);
    // Filled twice over (the FIFO evicts): every slot listed under the most goals.
    for _ in 0..2 * n {
        shard.add_episode(&episodes[0], &reached).unwrap();
    }
    let live = since(before);
    assert!(
        live <= n * MemoryNeed::REPLAY_LIVE,
        "{live} B live, estimated {}",
        n * MemoryNeed::REPLAY_LIVE
    );
    assert!(
        live > n * (REPLAY_EPISODE_BYTES + REPLAY_LISTS_PER_EPISODE * 8),
        "{live} B: the lists were not filled"
    );
    // The checkpoint's copy.
    let blob = shard.to_bytes();
    assert!(
        (blob.len() as u64) <= n * MemoryNeed::REPLAY_COPY + 1024,
        "{} B serialised, estimated {}",
        blob.len(),
        n * MemoryNeed::REPLAY_COPY
    );
    assert!(blob.len() as u64 > n * REPLAY_EPISODE_BYTES);
    println!(
        "{n} slots: {live} B live (estimated {}), {} B serialised (estimated {})",
        n * MemoryNeed::REPLAY_LIVE,
        blob.len(),
        n * MemoryNeed::REPLAY_COPY
    );
    drop(blob);
    // Read back: the shard is reserved to its capacity again, and nothing more.
    let bytes = shard.to_bytes();
    let from = now();
    let back = ReplayShard::from_bytes(&bytes).unwrap();
    assert!(
        since(from) <= n * MemoryNeed::REPLAY_LIVE,
        "{} B for a decoded shard",
        since(from)
    );
    assert_eq!(back.len(), shard.len());
}
