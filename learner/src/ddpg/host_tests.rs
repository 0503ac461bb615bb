//! The host kernels against burn autodiff on the packed path with the frozen critic: losses,
//! targets and every parameter gradient, then whole updates.

use burn::optim::GradientsParams;

use super::host_step::{HostBatch, actor_side, critic_side};
use super::synthetic::OwnedBatch;
use super::*;

/// A parameter-by-parameter view of gradients in the module's visiting order.
struct PerParam<'a>(&'a GradientsParams, Vec<Vec<f32>>);

impl ModuleVisitor for PerParam<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let n = p.val().dims().iter().product::<usize>();
        let g = self
            .0
            .get::<D>(p.id)
            .expect("a gradient for every parameter");
        assert_eq!(g.dims(), p.val().dims());
        self.1
            .push(g.reshape([n]).into_data().try_to_vec::<f32>().unwrap());
    }
}

fn per_param<M: Module>(m: &M, g: &GradientsParams) -> Vec<Vec<f32>> {
    let mut v = PerParam(g, Vec::new());
    m.visit(&mut v);
    v.1
}

/// Parameter tensors in visiting order.
fn params<M: Module>(m: &M) -> Vec<Vec<f32>> {
    let mut c = Collect(Vec::new());
    m.valid().visit(&mut c);
    c.0.into_iter()
        .map(|t| t.into_data().try_to_vec::<f32>().unwrap())
        .collect()
}

fn max_abs(v: &[f32]) -> f32 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Every parameter's gradient within `tol` of the largest entry of the reference's.
fn assert_close(what: &str, got: &[Vec<f32>], want: &[Vec<f32>], tol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: parameter count");
    let scale = want.iter().map(|w| max_abs(w)).fold(0.0, f32::max);
    assert!(scale > 0.0, "{what}: all-zero reference gradient");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.len(), w.len(), "{what}: parameter {k}");
        let d = g
            .iter()
            .zip(w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(
            d <= tol * scale,
            "{what}: parameter {k} differs by {d} (largest entry {scale})"
        );
    }
}

fn burn_path(seed: u64) -> Ddpg {
    let mut d = Ddpg::new(
        &PolicyConfig::default(),
        Device::flex(),
        &mut Rng::new(seed),
    );
    d.options.host_kernels = false;
    d
}

/// Two workers of unequal size (so the per-row weights differ), targets moved off the main
/// networks by a burn-path update and a soft update.
fn setup() -> (Ddpg, Vec<OwnedBatch>) {
    let mut rng = Rng::new(12);
    let owned = vec![
        OwnedBatch::random(37, &mut rng),
        OwnedBatch::random(20, &mut rng),
    ];
    let mut d = burn_path(12);
    let views: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    d.update(&views);
    d.soft_update();
    d.update(&views);
    (d, owned)
}

/// Both paths' gradients at `d`'s state, before any optimiser: (autodiff, host), each as
/// (critic, actor) per parameter; the four loss figures are checked to agree on the way.
#[allow(clippy::type_complexity)]
fn both_gradients(d: &mut Ddpg, bs: &[Batch]) -> ([Vec<Vec<f32>>; 2], [Vec<Vec<f32>>; 2]) {
    // Reference: burn autodiff on the packed inputs with the frozen critic.
    let p = d.prepare_batches(bs);
    assert!(matches!(p.x, PolicyInputs::Packed(_)));
    let r: Vec<f32> = bs.iter().flat_map(|b| b.rewards.to_vec()).collect();
    let s2: Vec<f32> = bs.iter().flat_map(|b| b.next_states.to_vec()).collect();
    let y = d.targets(&r, &s2, &p.goals);
    let y_mean = y.iter().map(|&v| v as f64).sum::<f64>() / y.len() as f64;
    let yt = tensor2(y, [p.total, 1], &d.device);
    let (lc, q) = losses::critic_loss(&d.critic, &p.x, p.a.clone(), yt, p.w.clone());
    let through = d.critic.clone().no_grad();
    let la = losses::actor_loss(&d.actor, &through, &p.x, p.w.clone(), d.config.action_l2);
    let (vc, va, mq) = (scalar(lc.clone()), scalar(la.clone()), scalar(q.mean()));
    let want_c = per_param(
        &d.critic,
        &GradientsParams::from_grads(lc.backward(), &d.critic),
    );
    let want_a = per_param(
        &d.actor,
        &GradientsParams::from_grads(la.backward(), &d.actor),
    );

    let hb = HostBatch::new(bs);
    let nets = d.host_nets().expect("MA");
    let part = nets.critic.obj_part(&hb.x());
    let critic = (&nets.critic, &part);
    let targets = (&nets.targets.actor, &nets.targets.critic);
    let (sums, gc) = critic_side(targets, critic, &hb, &d.config);
    let (hy, _, hc, hq, _) = sums.side(hb.len());
    let (ha, ga) = actor_side(&nets.actor, critic, &hb, &d.config);
    let (gpc, gpa) = d.host_grads(&nets, (gc, ga));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1.0);
    assert!(close(hy, y_mean), "mean target {hy} vs {y_mean}");
    assert!(close(hc, vc), "critic loss {hc} vs {vc}");
    assert!(close(hq, mq), "mean Q {hq} vs {mq}");
    assert!(close(ha, va), "actor loss {ha} vs {va}");
    (
        [want_c, want_a],
        [per_param(&d.critic, &gpc), per_param(&d.actor, &gpa)],
    )
}

#[test]
fn host_gradients_equal_autodiff() {
    let (mut d, owned) = setup();
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    let ([want_c, want_a], [got_c, got_a]) = both_gradients(&mut d, &bs);
    // 1e-4 of the largest entry: both sum the same products in another order in f32 (the
    // packed path against the reference networks holds the same bound, tests.rs).
    assert_close("critic", &got_c, &want_c, 1e-4);
    assert_close("actor", &got_a, &want_a, 1e-4);
}

#[test]
fn host_update_steps_like_the_burn_path() {
    let (d0, owned) = setup();
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    let mut burn = d0.clone();
    let mut host = d0.clone();
    host.options.host_kernels = true;
    let (sb, sh) = (burn.update(&bs), host.update(&bs));
    for (a, b) in [
        (sh.critic_loss, sb.critic_loss),
        (sh.actor_loss, sb.actor_loss),
        (sh.mean_q, sb.mean_q),
        (sh.mean_target, sb.mean_target),
    ] {
        assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{sh:?} vs {sb:?}");
    }
    // Every parameter tensor steps like the burn path's (a gradient registered for the wrong
    // parameter, or a missing term, would fail here).
    let (worst, excused) = compare_steps(&d0, &|_| {}, &|d| d.options.host_kernels = true, &owned)
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "one host step from the setup state: {worst:.3e} of the burn step, {excused} excused"
    );
    let after_h = [params(&host.actor), params(&host.critic)];
    // Concurrent and sequential host updates are the same update, bit for bit.
    let mut seq = d0.clone();
    seq.options.host_kernels = true;
    seq.options.concurrent_steps = false;
    seq.update(&bs);
    assert_eq!(params(&seq.actor), after_h[0]);
    assert_eq!(params(&seq.critic), after_h[1]);
    // Targets are untouched.
    assert_eq!(params(&host.target_actor), params(&d0.target_actor));
}

#[test]
fn host_path_falls_back_for_nonzero_delta_blocks_other_type_blocks_and_flat_networks() {
    let mut rng = Rng::new(13);
    let mut o = OwnedBatch::random(16, &mut rng);
    // A non-zero Δ one-hot entry: the packed layout would drop it, so the burn reference runs.
    o.s2[imagine_env::playground::OBS_DIM + imagine_env::playground::obj_offset(2) + 1] = 1.0;
    let d0 = burn_path(13);
    // With the host kernels asked for, the update is the burn reference's, bit for bit.
    let runs_burn = |o: &OwnedBatch| {
        let (mut burn, mut host) = (d0.clone(), d0.clone());
        host.options.host_kernels = true;
        burn.update(&[o.batch()]);
        host.update(&[o.batch()]);
        assert_eq!(params(&host.actor), params(&burn.actor));
        assert_eq!(params(&host.critic), params(&burn.critic));
    };
    runs_burn(&o);
    // A type block that is not one-hot (two types at once): the host kernels read the block
    // as one row index, so the burn reference runs.
    let mut o = OwnedBatch::random(16, &mut rng);
    let t = imagine_env::playground::obj_offset(1);
    let hot = o.s[t..t + imagine_env::grammar::N_TYPES]
        .iter()
        .position(|&v| v == 1.0)
        .expect("synthetic types are one-hot");
    o.s[t + (hot + 1) % imagine_env::grammar::N_TYPES] = 1.0;
    runs_burn(&o);
    // FA: no host nets.
    let cfg = PolicyConfig {
        arch: imagine_common::config::Architecture::Flat,
        ..PolicyConfig::default()
    };
    let mut fa = Ddpg::new(&cfg, Device::flex(), &mut Rng::new(1));
    assert!(fa.host_nets().is_none());
}

#[test]
fn host_target_copies_follow_the_soft_update() {
    let (mut d, owned) = setup();
    d.options.host_kernels = true;
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    let r: Vec<f32> = bs.iter().flat_map(|b| b.rewards.to_vec()).collect();
    let s2: Vec<f32> = bs.iter().flat_map(|b| b.next_states.to_vec()).collect();
    let g: Vec<f32> = bs.iter().flat_map(|b| b.goals.to_vec()).collect();
    let mean = |y: Vec<f32>| y.iter().map(|&v| v as f64).sum::<f64>() / y.len() as f64;
    for _ in 0..3 {
        d.update(&bs);
    }
    assert!(d.host_targets.is_some(), "the host path cached the targets");
    let before = mean(d.targets(&r, &s2, &g));
    d.soft_update();
    let after = mean(d.targets(&r, &s2, &g));
    let st = d.update(&bs);
    let tol = 1e-5 * after.abs().max(1.0);
    assert!(
        (before - after).abs() > 10.0 * tol,
        "the soft update moved y: {before} → {after}"
    );
    assert!(
        (st.mean_target - after).abs() <= tol,
        "{} vs {after}",
        st.mean_target
    );
}

/// Per network (actor, critic): ‖got − want‖ and how far `want` moved from `start`, ‖want − start‖.
fn trajectory_gap(want: &Ddpg, got: &Ddpg, start: &Ddpg) -> [(&'static str, f64, f64); 2] {
    let norm = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let gap = |w: Vec<Vec<f32>>, g: Vec<Vec<f32>>, z: Vec<Vec<f32>>| {
        let (w, g, z) = (w.concat(), g.concat(), z.concat());
        (norm(&g, &w), norm(&w, &z))
    };
    let (ea, ma) = gap(
        params(&want.actor),
        params(&got.actor),
        params(&start.actor),
    );
    let (ec, mc) = gap(
        params(&want.critic),
        params(&got.critic),
        params(&start.critic),
    );
    [("actor", ea, ma), ("critic", ec, mc)]
}

#[test]
fn host_and_burn_paths_follow_the_same_trajectory() {
    let (d0, owned) = setup();
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    let (mut burn, mut host) = (d0.clone(), d0.clone());
    host.options.host_kernels = true;
    let (mut worst, mut excused) = (0.0f64, 0);
    for k in 0..30 {
        // Every step of the burn path's trajectory also taken by the host path from the same
        // state: the claim (same derivatives, summed in another order).
        let (w, e) = compare_steps(&burn, &|_| {}, &|d| d.options.host_kernels = true, &owned)
            .unwrap_or_else(|e| panic!("update {k}: {e}"));
        (worst, excused) = (worst.max(w), excused + e);
        burn.update(&bs);
        host.update(&bs);
        if k % 10 == 9 {
            burn.soft_update();
            host.soft_update();
        }
    }
    eprintln!(
        "30 steps from the burn path's states: {worst:.3e} of a step at most, {excused} tensor(s) excused at a kink"
    );
    for (what, err, moved) in trajectory_gap(&burn, &host, &d0) {
        eprintln!("{what}: 30 free steps differ by {err:.3e}, moved {moved:.3e}");
        // Free trajectories branch where one path's step crossed a kink the other did not (on
        // an AVX2 EPYC the kink fell on a state the free host run did not visit; the measured
        // gaps: docs/results.md#ddpg-type-row-2026-12-16). A wrong gradient term drifts by the
        // order of the movement itself.
        assert!(err <= 0.1 * moved, "{what}: {err} vs {moved}");
    }
}

/// The relative size of the difference of two steps: ‖a − b‖ / ‖a‖ (0 when both are 0).
fn rel_gap(a: &[f32], b: &[f32]) -> f64 {
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let d = norm(&mut a.iter().zip(b).map(|(x, y)| (*x - *y) as f64));
    let n = norm(&mut a.iter().map(|&x| x as f64));
    if d == 0.0 { 0.0 } else { d / n }
}

/// Per parameter tensor (the actor's, then the critic's), the step of one update from `start`
/// with `path` applied to its options, on `owned` with every goal embedding scaled by `scale`.
fn steps_of(
    start: &Ddpg,
    path: &dyn Fn(&mut Ddpg),
    owned: &[OwnedBatch],
    scale: f32,
) -> Vec<Vec<f32>> {
    let scaled: Vec<OwnedBatch> = owned
        .iter()
        .map(|o| {
            let mut o = o.clone();
            o.g.iter_mut().for_each(|v| *v *= scale);
            o
        })
        .collect();
    let bs: Vec<Batch> = scaled.iter().map(OwnedBatch::batch).collect();
    let mut d = start.clone();
    path(&mut d);
    d.update(&bs);
    let before = [params(&start.actor), params(&start.critic)].concat();
    let after = [params(&d.actor), params(&d.critic)].concat();
    before
        .iter()
        .zip(&after)
        .map(|(b, a)| a.iter().zip(b).map(|(x, y)| x - y).collect())
        .collect()
}

/// Relative goal perturbation of the kink test: ~10 ulps of an embedding entry, well above the
/// rounding differences of two summation orders (≲ 1 ulp relative to a sum's terms).
const KINK_PROBE: f32 = 1e-6;

/// How one update by `other` departs from one by `reference` from the same state `start`, per
/// parameter tensor, as a fraction of the reference's step. The same derivatives summed in
/// another f32 order differ by ~1e-6 of a step, and more than 1e-4 is accepted only where the
/// reference itself jumps: at a ReLU input within rounding of 0, one transition's gradient
/// term is on or off depending on the last bit, so the reference's own steps with every goal
/// scaled by 1 ± [`KINK_PROBE`] must differ by at least half the departure (a smooth reference
/// moves by ~1e-6 of a step there, so no wrong kernel is excused). On a 2-core AMD EPYC (AVX2)
/// one of the 30 burn-path states of the trajectory test has such a kink: one transition whose
/// actor gradient jumps between goals 1e-7 apart, giving a host/burn departure well above 1e-4
/// of the step (the figures: docs/results.md#chaos). Returns the largest unexcused departure
/// and the number of tensors excused.
fn compare_steps(
    start: &Ddpg,
    reference: &dyn Fn(&mut Ddpg),
    other: &dyn Fn(&mut Ddpg),
    owned: &[OwnedBatch],
) -> Result<(f64, usize), String> {
    const TOL: f64 = 1e-4;
    let want = steps_of(start, reference, owned, 1.0);
    let got = steps_of(start, other, owned, 1.0);
    // The reference's steps with the goals scaled by 1 + and 1 − KINK_PROBE, made when needed.
    type Steps = Vec<Vec<f32>>;
    let mut probes: Option<(Steps, Steps)> = None;
    let (mut worst, mut excused) = (0.0f64, 0);
    for (k, (w, g)) in want.iter().zip(&got).enumerate() {
        let gap = rel_gap(w, g);
        if gap <= TOL {
            worst = worst.max(gap);
            continue;
        }
        let (up, down) = probes.get_or_insert_with(|| {
            (
                steps_of(start, reference, owned, 1.0 + KINK_PROBE),
                steps_of(start, reference, owned, 1.0 - KINK_PROBE),
            )
        });
        let norm = |v: &[f32]| v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
        let diff: Vec<f32> = up[k].iter().zip(&down[k]).map(|(a, b)| a - b).collect();
        let jump = norm(&diff) / norm(w).max(f64::MIN_POSITIVE);
        if jump < 0.5 * gap {
            return Err(format!(
                "parameter tensor {k}: a step departs by {gap:.3e} of the reference's, which \
                 is smooth there (it moves by {jump:.3e} with the goals scaled by 1 ± {KINK_PROBE:e})"
            ));
        }
        excused += 1;
    }
    Ok((worst, excused))
}

#[test]
fn a_wrong_step_is_not_excused_as_a_kink() {
    let (d0, owned) = setup();
    // A step 1 % too long everywhere: no discontinuity of the reference explains it.
    let e = compare_steps(&d0, &|_| {}, &|d| d.config.lr_actor *= 1.01, &owned).unwrap_err();
    assert!(e.contains("smooth"), "{e}");
    // A critic step half as long.
    let e = compare_steps(&d0, &|_| {}, &|d| d.config.lr_critic *= 0.5, &owned).unwrap_err();
    assert!(e.contains("parameter tensor"), "{e}");
}

#[test]
fn the_burn_path_still_trains_after_host_updates() {
    let (mut d, owned) = setup();
    d.options.host_kernels = true;
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    d.update(&bs);
    let mut o = OwnedBatch::random(16, &mut Rng::new(3));
    o.s2[imagine_env::playground::OBS_DIM + imagine_env::playground::obj_offset(2) + 1] = 1.0;
    let before = (params(&d.actor), params(&d.critic));
    d.update(&[o.batch()]);
    let after = (params(&d.actor), params(&d.critic));
    for (k, (b, a)) in before.0.iter().zip(&after.0).enumerate() {
        assert_ne!(b, a, "actor parameter {k} did not move on the burn path");
    }
    for (k, (b, a)) in before.1.iter().zip(&after.1).enumerate() {
        assert_ne!(b, a, "critic parameter {k} did not move on the burn path");
    }
}

/// `n` host updates (a soft update after every fifth) with `grad_shards` shards computed by
/// `threads` threads, from `d0`.
fn sharded_run(d0: &Ddpg, bs: &[Batch], (shards, threads): (usize, usize), n: usize) -> Ddpg {
    let mut d = d0.clone();
    d.options.host_kernels = true;
    d.options.grad_shards = shards;
    d.options.shard_threads = threads;
    for k in 0..n {
        d.update(bs);
        if k % 5 == 4 {
            d.soft_update();
        }
    }
    d
}

#[test]
fn sharded_updates_do_not_depend_on_the_thread_count() {
    let (d0, owned) = setup();
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    // 57 rows in 5 shards (11 or 12 rows, one shard across the two workers).
    let one = sharded_run(&d0, &bs, (5, 1), 6);
    for threads in [2, 3, 8] {
        let many = sharded_run(&d0, &bs, (5, threads), 6);
        assert_eq!(params(&many.actor), params(&one.actor), "{threads} threads");
        assert_eq!(
            params(&many.critic),
            params(&one.critic),
            "{threads} threads"
        );
        assert_eq!(params(&many.target_critic), params(&one.target_critic));
    }
    // The statistics too, and more shards than rows is one row per shard.
    let (mut a, mut b) = (one.clone(), one.clone());
    a.options.shard_threads = 2;
    let (sa, sb) = (a.update(&bs), b.update(&bs));
    let figures = |s: UpdateStats| (s.critic_loss, s.actor_loss, s.mean_q, s.mean_target);
    assert_eq!(figures(sa), figures(sb));
    let mut c = one.clone();
    c.options.grad_shards = 1000;
    c.options.shard_threads = 2;
    let sc = c.update(&bs);
    assert!((sc.critic_loss - sb.critic_loss).abs() <= 1e-5 * sb.critic_loss.abs().max(1.0));
}

#[test]
fn sharded_and_one_pass_updates_follow_the_same_trajectory() {
    let (d0, owned) = setup();
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    let one_pass = |d: &mut Ddpg| {
        d.options.host_kernels = true;
        d.options.grad_shards = 1;
        d.options.shard_threads = 1;
    };
    let shards = |d: &mut Ddpg| {
        d.options.host_kernels = true;
        d.options.grad_shards = 4;
        d.options.shard_threads = 2;
    };
    // Every step of the one-pass trajectory also taken sharded from the same state.
    let mut d = d0.clone();
    one_pass(&mut d);
    for k in 0..20 {
        compare_steps(&d, &one_pass, &shards, &owned).unwrap_or_else(|e| panic!("update {k}: {e}"));
        d.update(&bs);
        if k % 5 == 4 {
            d.soft_update();
        }
    }
    let whole = sharded_run(&d0, &bs, (1, 1), 20);
    let sharded = sharded_run(&d0, &bs, (4, 2), 20);
    for (what, err, moved) in trajectory_gap(&whole, &sharded, &d0) {
        eprintln!("{what}: sharded and one pass differ by {err:.3e}, moved {moved:.3e}");
        assert!(
            err > 0.0,
            "{what}: sums in another order should round differently"
        );
        // As between the host and burn paths: free runs may branch at a kink.
        assert!(err <= 0.1 * moved, "{what}: {err} vs {moved}");
    }
}
