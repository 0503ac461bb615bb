//! One full Playground episode, single thread: scene organisation for a goal, 50 steps, final
//! descriptions. Also counts heap allocations per step (must be zero) with a counting allocator.
//!
//! Run: `cargo bench -p imagine-env --bench episode`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use imagine_env::grammar::catalog;
use imagine_env::playground::{EPISODE_STEPS, Obs, Playground};
use imagine_env::rng::Rng;
use imagine_env::social_partner::{describe, organise_scene};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A cheap scripted policy: head for object 0 with the gripper closed, then wander. Keeps the
/// episode doing real work (contacts, grasps, growth) without a network.
#[inline]
fn action(o: &Obs, t: usize, rng: &mut Rng) -> [f64; 3] {
    if t < 25 {
        let dx = o[3 + 32] - o[0];
        let dy = o[3 + 33] - o[1];
        [dx * 4.0, dy * 4.0, 1.0]
    } else {
        [
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        ]
    }
}

struct Split {
    organise: f64,
    steps: f64,
    describe: f64,
}

fn run(episodes: usize, seed: u64) -> (f64, Split, usize, u64) {
    let goals = catalog().train();
    let mut rng = Rng::new(seed);
    let mut obs: Obs = [0.0; 120];
    let mut pg = Playground::new(organise_scene(&goals[0], &mut rng));
    let mut n_desc = 0usize;
    let (mut t_org, mut t_step, mut t_desc) = (0.0, 0.0, 0.0);
    let mut step_allocs = 0u64;
    let start = Instant::now();
    for e in 0..episodes {
        let goal = &goals[e % goals.len()];
        let t0 = Instant::now();
        pg.reset(organise_scene(goal, &mut rng));
        let t1 = Instant::now();
        let a0 = ALLOCS.load(Ordering::Relaxed);
        for t in 0..EPISODE_STEPS {
            pg.observe(&mut obs);
            let a = action(&obs, t, &mut rng);
            pg.step(a);
        }
        step_allocs += ALLOCS.load(Ordering::Relaxed) - a0;
        let t2 = Instant::now();
        pg.observe(&mut obs);
        let d = describe(pg.initial_observation(), &obs).expect("valid state");
        n_desc += d.as_slice().len();
        let t3 = Instant::now();
        t_org += (t1 - t0).as_secs_f64();
        t_step += (t2 - t1).as_secs_f64();
        t_desc += (t3 - t2).as_secs_f64();
    }
    let total = start.elapsed().as_secs_f64();
    let per = |x: f64| x / episodes as f64 * 1e6;
    (
        per(total),
        Split {
            organise: per(t_org),
            steps: per(t_step),
            describe: per(t_desc),
        },
        black_box(n_desc),
        step_allocs,
    )
}

fn main() {
    // Only `cargo bench` passes --bench; `cargo test --benches` runs a tiny smoke pass.
    let full = std::env::args().any(|a| a == "--bench");
    let episodes = if full { 200_000 } else { 2_000 };
    run(episodes / 10, 1); // warm-up
    let mut runs: Vec<(f64, Split, usize, u64)> = (0..5).map(|k| run(episodes, 100 + k)).collect();
    runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (med, split, n_desc, allocs) = &runs[2];
    println!("playground episode benchmark (single thread)");
    println!(
        "method: {episodes} episodes per run x 5 runs (median shown), each = organise_scene(train goal) \
         + 50 x (observe + scripted action + step) + observe + describe; wall clock via Instant"
    );
    println!(
        "per episode: {med:.2} us  (organise {:.2} us, 50 steps {:.2} us, describe {:.2} us)",
        split.organise, split.steps, split.describe
    );
    println!(
        "range over runs: {:.2}..{:.2} us; {:.0} episodes/s; {:.1} M env steps/s",
        runs[0].0,
        runs[4].0,
        1e6 / med,
        50.0 / med
    );
    println!(
        "heap allocations during steps: {allocs} over {episodes} episodes; descriptions produced: {n_desc}"
    );
    // A ratio to the authors' environment needs theirs timed on the same machine in the same
    // run, which python/bench.py does (docs/results.md, "The Playground from Python").
    println!("authors' environment: not timed here; python/bench.py times it beside ours");
    assert_eq!(*allocs, 0, "a step allocated");
}
