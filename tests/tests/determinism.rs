//! Lock-step runs are reproducible from the seed, and the actor count changes the speed, not
//! the algorithm.

use imagine_e2e::{launch, metrics_without_timing};

fn run(tag: &str, actors: &str, seed: &str) -> Vec<Vec<String>> {
    let id = format!("e2e-det-{tag}-{}", std::process::id());
    let out = launch(
        &id,
        &["--preset", "smoke", "--actors", actors, "--seed", seed],
    );
    assert!(out.status.success(), "{id} failed: {}", out.stderr);
    let m = metrics_without_timing(&out.dir);
    let _ = std::fs::remove_dir_all(&out.dir);
    m
}

#[test]
fn same_seed_same_metrics_whatever_the_actor_count() {
    let a = run("a", "2", "7");
    let b = run("b", "2", "7");
    assert_eq!(a, b, "two runs with the same seed differ");
    let one = run("one", "1", "7");
    let three = run("three", "3", "7");
    assert_eq!(one, a, "1 actor differs from 2 actors");
    assert_eq!(three, a, "3 actors differ from 2 actors");
    let other = run("other", "2", "8");
    assert_ne!(other, a, "a different seed should give different metrics");
}
