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

#[test]
fn host_gradients_equal_autodiff() {
    let (mut d, owned) = setup();
    let bs: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
    // Reference: burn autodiff on the packed inputs with the frozen critic.
    let p = d.prepare_batches(&bs);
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

    let hb = HostBatch::new(&bs);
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
    // 1e-4 of the largest entry: both sum the same products in another order in f32 (the
    // packed path against the reference networks holds the same bound, tests.rs).
    assert_close("critic", &per_param(&d.critic, &gpc), &want_c, 1e-4);
    assert_close("actor", &per_param(&d.actor, &gpa), &want_a, 1e-4);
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
    // Adam's first moments make a step ≈ lr·sign(g), so an entry whose gradient is near zero
    // may step the other way; every parameter tensor must have moved like the burn path's in
    // nearly all entries (a gradient registered for the wrong parameter would fail here).
    let before = [params(&d0.actor), params(&d0.critic)];
    let after_b = [params(&burn.actor), params(&burn.critic)];
    let after_h = [params(&host.actor), params(&host.critic)];
    for net in 0..2 {
        for (k, ((b0, b), h)) in before[net]
            .iter()
            .zip(&after_b[net])
            .zip(&after_h[net])
            .enumerate()
        {
            let moved = b.iter().zip(b0).filter(|(x, y)| x != y).count();
            let agree = b
                .iter()
                .zip(h)
                .zip(b0)
                .filter(|((x, y), z)| {
                    ((*x - *z) - (*y - *z)).abs() <= 1e-7 + 0.05 * (*x - *z).abs()
                })
                .count();
            assert!(
                moved > 0 || b.len() < 100,
                "net {net} parameter {k}: the burn step moved nothing"
            );
            assert!(
                agree as f64 >= 0.98 * b.len() as f64,
                "net {net} parameter {k}: {agree} of {} entries step like the burn path",
                b.len()
            );
        }
    }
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
    let mut worst_step = [0.0f64; 2];
    for k in 0..30 {
        // Every step also from the burn path's own state: the host step next to it.
        let before = burn.clone();
        let mut shadow = burn.clone();
        shadow.options.host_kernels = true;
        burn.update(&bs);
        shadow.update(&bs);
        for (w, (_, err, moved)) in worst_step
            .iter_mut()
            .zip(trajectory_gap(&burn, &shadow, &before))
        {
            *w = w.max(err / moved);
        }
        host.update(&bs);
        if k % 10 == 9 {
            burn.soft_update();
            host.soft_update();
        }
    }
    for (w, (what, err, moved)) in worst_step
        .into_iter()
        .zip(trajectory_gap(&burn, &host, &d0))
    {
        eprintln!(
            "{what}: one step differs by at most {w:.3e} of its size; 30 free steps by \
             {err:.3e}, moved {moved:.3e}"
        );
        // One step from the same state: the paths sum f32 in different orders, ≤ 3.8e-6 of
        // the step (2-core Xeon, 2026-12-16); 1e-4 is far below any error in a derivative.
        assert!(w <= 1e-4, "{what}: a step differs by {w} of its size");
        // Free trajectories can branch where a ReLU input or an Adam-normalised gradient
        // entry near 0 rounds to the other side in one path: with these inputs the actor's
        // branched once, at update 10, ending 3.4e-3 of the movement apart (no branch:
        // ~1e-6). A wrong gradient term drifts by the order of the movement itself.
        assert!(err <= 1e-2 * moved, "{what}: {err} vs {moved}");
    }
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
    let whole = sharded_run(&d0, &bs, (1, 1), 20);
    let sharded = sharded_run(&d0, &bs, (4, 2), 20);
    for (what, err, moved) in trajectory_gap(&whole, &sharded, &d0) {
        eprintln!("{what}: sharded and one pass differ by {err:.3e}, moved {moved:.3e}");
        assert!(
            err > 0.0,
            "{what}: sums in another order should round differently"
        );
        // The same sums in another order, as between the host and burn paths (1e-4 there).
        assert!(err <= 1e-4 * moved, "{what}: {err} vs {moved}");
    }
}
