//! The launcher's memory check (`imagine_common::config::MemoryNeed`, which cannot link the
//! reward-trainer) against the real reward memory, measured by a counting allocator: a full
//! memory whose every state is labelled for every train goal stays within the estimate's live
//! bytes, and its checkpoint (snapshot, then the serialised blob) within its copies. If the
//! memory's layout changes, this fails until the estimate follows.

use imagine_common::alloc_count::{Counting, now, peak, reset_peak};
use imagine_common::config::MemoryNeed;
use imagine_common::wire::encode_checkpoint;
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::playground::STATE_DIM;
use imagine_env::social_partner::MAX_DESCRIPTIONS;
use imagine_reward_trainer::memory::{MemoryConfig, RewardMemory};

#[global_allocator]
static ALLOC: Counting = Counting;

// One test in this binary: the counts are the process's.
#[test]
fn the_memory_estimate_bounds_a_real_reward_memory_and_its_checkpoint() {
    let train: Vec<DescrId> = catalog().ids(Split::Train).collect();
    let (pos, neg) = train.split_at(train.len() / 3);
    let descriptions: Vec<DescrId> = train[..MAX_DESCRIPTIONS].to_vec();
    let state = [0.5f32; STATE_DIM];
    // Just past a power of two: the states' Vec has grown to almost twice its length.
    let n = 2049u64;
    let (live_per_state, copy_per_state) = MemoryNeed::reward_state_bytes();

    let before = now();
    let cfg = MemoryConfig {
        capacity: n as usize,
        ..MemoryConfig::default()
    };
    let mut m = RewardMemory::new(cfg, catalog().strings.len());
    let empty = now() - before;
    // Filled twice over (the FIFO evicts), every state a positive or a negative of each goal.
    for _ in 0..2 * n {
        let id = m.add(&state, pos, neg);
        m.set_descriptions(id, &descriptions);
    }
    let live = (now() - before) as u64;
    assert!(
        live <= n * live_per_state + empty as u64,
        "{live} B live, estimated {} (+ {empty} B for the empty lists)",
        n * live_per_state
    );
    assert!(
        live >= n * live_per_state / 2,
        "{live} B live: the estimate {} is too loose to be a check",
        n * live_per_state
    );
    // The checkpoint: a snapshot, then the blob serialised from it.
    reset_peak();
    let at_checkpoint = now();
    let snapshot = m.snapshot();
    let blob = encode_checkpoint(0, &snapshot);
    let peak = (peak() - at_checkpoint) as u64;
    assert!(
        (blob.len() as u64) <= n * copy_per_state,
        "{} B serialised, estimated {} per copy",
        blob.len(),
        n * copy_per_state
    );
    // The serialised payload grows by doubling before it is copied into the blob: allocated,
    // though its untouched tail takes no memory, within one more copy than the estimate's.
    assert!(
        peak <= (MemoryNeed::REWARD_COPIES + 1) * n * copy_per_state,
        "{peak} B at the checkpoint's peak, estimated {} ({} copies)",
        MemoryNeed::REWARD_COPIES * n * copy_per_state,
        MemoryNeed::REWARD_COPIES
    );
    assert!(peak >= n * copy_per_state, "{peak} B: no copies made?");
    println!(
        "{n} states: {live} B live (estimated {} + {empty} B for the empty lists), {} B \
         serialised (estimated {} per copy), {peak} B at the checkpoint's peak",
        n * live_per_state,
        blob.len(),
        n * copy_per_state
    );
}
