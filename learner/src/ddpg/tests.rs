use super::*;
use burn::tensor::Gradients;
use imagine_common::config::Architecture;
use imagine_common::nets::{ActorConfig, adam};
use imagine_common::wire::{decode_checkpoint, encode_checkpoint};
use imagine_env::playground::{OBS_DIM, obj_offset};

use super::synthetic::OwnedBatch as Owned;

fn owned(n: usize, rng: &mut Rng) -> Owned {
    Owned::random(n, rng)
}

fn flat<M: Module>(m: &M) -> Vec<f32> {
    let mut c = Collect(Vec::new());
    m.valid().visit(&mut c);
    c.0.into_iter()
        .flat_map(|t| t.into_data().try_to_vec::<f32>().unwrap())
        .collect()
}

struct GradCollect<'a>(&'a Gradients, Vec<f32>, usize);

impl ModuleVisitor for GradCollect<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let n = p.val().dims().iter().product::<usize>();
        match p.val().grad(self.0) {
            Some(g) => {
                self.2 += 1;
                self.1
                    .extend(g.reshape([n]).into_data().try_to_vec::<f32>().unwrap())
            }
            None => self.1.extend(std::iter::repeat_n(0.0, n)),
        }
    }
}

/// (flattened gradient, number of parameters that got one).
fn grads_of<M: Module>(m: &M, g: &Gradients) -> (Vec<f32>, usize) {
    let mut c = GradCollect(g, Vec::new(), 0);
    m.visit(&mut c);
    (c.1, c.2)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn max_abs(a: &[f32]) -> f32 {
    a.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn ma(seed: u64) -> Ddpg {
    Ddpg::new(
        &PolicyConfig::default(),
        Device::flex(),
        &mut Rng::new(seed),
    )
}

fn flat_arch(seed: u64) -> Ddpg {
    let cfg = PolicyConfig {
        arch: Architecture::Flat,
        ..PolicyConfig::default()
    };
    Ddpg::new(&cfg, Device::flex(), &mut Rng::new(seed))
}

/// The batches' tensors and their targets y `[B, 1]`.
fn prepared(d: &Ddpg, bs: &[Batch]) -> (Prepared, Tensor<2>) {
    let p = d.prepare_batches(bs);
    let r: Vec<f32> = bs.iter().flat_map(|b| b.rewards.iter().copied()).collect();
    let s2: Vec<f32> = bs
        .iter()
        .flat_map(|b| b.next_states.iter().copied())
        .collect();
    let y = d.targets(&r, &s2, &p.goals);
    let y = tensor2(y, [p.total, 1], &d.device);
    (p, y)
}

fn critic_loss(d: &Ddpg, p: &Prepared, y: Tensor<2>) -> Tensor<1> {
    losses::critic_loss(&d.critic, &p.x, p.a.clone(), y, p.w.clone()).0
}

/// The actor loss as the update computes it: through a `no_grad` critic copy.
fn actor_loss(d: &Ddpg, p: &Prepared) -> Tensor<1> {
    actor_loss_through(d, p, true)
}

/// The actor loss through the critic itself (`frozen = false`: critic weight gradients too,
/// the straightforward form the frozen copy must agree with) or its `no_grad` copy.
fn actor_loss_through(d: &Ddpg, p: &Prepared, frozen: bool) -> Tensor<1> {
    let through = if frozen {
        d.critic.clone().no_grad()
    } else {
        d.critic.clone()
    };
    losses::actor_loss(&d.actor, &through, &p.x, p.w.clone(), d.config.action_l2)
}

/// The actor step alone.
fn actor_step(d: &mut Ddpg, p: &Prepared) {
    let mut g = actor_loss(d, p).backward();
    let g = GradientsParams::from_module(&mut g, &d.actor);
    d.actor = d.opt_actor.step(d.config.lr_actor, d.actor.clone(), g);
}

/// The critic step alone.
fn critic_step(d: &mut Ddpg, p: &Prepared, y: Tensor<2>) {
    let mut g = critic_loss(d, p, y).backward();
    let g = GradientsParams::from_module(&mut g, &d.critic);
    d.critic = d.opt_critic.step(d.config.lr_critic, d.critic.clone(), g);
}

/// Through serde and the checked blob, as a checkpoint stores it.
fn round_trip(d: &Ddpg) -> Ddpg {
    let bytes = encode_checkpoint(0, &d.state().unwrap());
    let (_, st): (u64, DdpgState) = decode_checkpoint(&bytes).unwrap();
    Ddpg::from_state(&st, &d.config, Device::flex()).unwrap()
}

/// Target critic forced to output the constant `c` (last layer weight 0, bias c).
fn constant_target_critic(d: &mut Ddpg, c: f32) {
    d.host_targets = None;
    let dev = d.plain.clone();
    let CriticNet::Modular(critic) = &mut d.target_critic else {
        panic!("MA critic")
    };
    let l4 = &mut critic.l4;
    l4.weight = Param::from_tensor(Tensor::zeros(l4.weight.val().dims(), &dev));
    l4.bias = Some(Param::from_tensor(Tensor::from_data(
        TensorData::new(vec![c], [1]),
        &dev,
    )));
}

#[test]
fn target_is_clamped_and_has_no_terminal_mask() {
    let mut rng = Rng::new(1);
    let o = owned(4, &mut rng);
    let r = [0.0f32, -1.0, 0.0, -1.0];
    let mut d = ma(1);
    // Q' = −10: y = r − 9.8 for every row (no row is treated as terminal).
    constant_target_critic(&mut d, -10.0);
    let y = d.targets(&r, &o.s2, &o.g);
    let want = [-9.8f32, -10.8, -9.8, -10.8];
    assert!(max_diff(&y, &want) < 1e-5, "{y:?}");
    // Q' = +100: clamped to the upper bound 0.
    constant_target_critic(&mut d, 100.0);
    assert_eq!(d.targets(&r, &o.s2, &o.g), vec![0.0; 4]);
    // Q' = −100: clamped to −1/(1−γ) = −50.
    constant_target_critic(&mut d, -100.0);
    let y = d.targets(&r, &o.s2, &o.g);
    assert!(max_diff(&y, &[-50.0; 4]) < 1e-4, "{y:?}");
    // The update uses the same targets.
    constant_target_critic(&mut d, -10.0);
    let stats = d.update(&[Batch {
        rewards: &r,
        ..o.batch()
    }]);
    assert!((stats.mean_target - (-10.3)).abs() < 1e-5, "{stats:?}");
}

#[test]
fn fast_path_equals_reference_networks() {
    let mut rng = Rng::new(2);
    let o = owned(37, &mut rng);
    let d = ma(2);
    let fast = d.prepare(&o.s, &o.g);
    assert!(matches!(fast, PolicyInputs::Packed(_)));
    let full = PolicyInputs::new(Architecture::Modular, &o.s, &o.g, false, &d.device);
    assert!(matches!(full, PolicyInputs::Full { .. }));
    let a = tensor2(o.a.clone(), [37, ACTION_DIM], &d.device);
    let pa = vals(d.actor.forward(&fast));
    let pr = vals(d.actor.forward(&full));
    assert!(max_diff(&pa, &pr) < 1e-5, "actor {}", max_diff(&pa, &pr));
    let qa = vals(d.critic.forward(&fast, a.clone()));
    let qr = vals(d.critic.forward(&full, a));
    assert!(max_diff(&qa, &qr) < 1e-4 * max_abs(&qr).max(1.0), "critic");
    // A state with a non-zero Δ one-hot entry falls back to the reference path.
    let mut s = o.s.clone();
    s[OBS_DIM + obj_offset(1) + 3] = 1.0;
    assert!(matches!(d.prepare(&s, &o.g), PolicyInputs::Full { .. }));

    // Losses and gradients agree with and without the fast path and the frozen critic.
    let bs = [o.batch()];
    let mut runs = Vec::new();
    for (fast, freeze) in [(true, true), (false, false), (true, false), (false, true)] {
        let mut d = ma(3);
        d.options = UpdateOptions {
            fast_inputs: fast,
            host_kernels: false,
            ..UpdateOptions::default()
        };
        let (p, y) = prepared(&d, &bs);
        let lc = critic_loss(&d, &p, y);
        let la = actor_loss_through(&d, &p, freeze);
        let (vc, va) = (scalar(lc.clone()), scalar(la.clone()));
        let gc = grads_of(&d.critic, &lc.backward()).0;
        let ga = grads_of(&d.actor, &la.backward()).0;
        runs.push((vc, va, gc, ga));
    }
    let r0 = &runs[0];
    for r in &runs[1..] {
        assert!((r.0 - r0.0).abs() < 1e-4 * r0.0.abs().max(1.0));
        assert!((r.1 - r0.1).abs() < 1e-4 * r0.1.abs().max(1.0));
        assert!(
            max_diff(&r.2, &r0.2) < 1e-4 * max_abs(&r0.2),
            "critic grads"
        );
        assert!(max_diff(&r.3, &r0.3) < 1e-4 * max_abs(&r0.3), "actor grads");
    }
}

#[test]
fn loss_and_gradient_are_sums_over_shards() {
    let mut rng = Rng::new(4);
    let (b1, b2) = (owned(5, &mut rng), owned(11, &mut rng));
    let d = ma(4);
    let both = [b1.batch(), b2.batch()];
    let eval = |bs: &[Batch]| {
        let (p, y) = prepared(&d, bs);
        let lc = critic_loss(&d, &p, y);
        let la = actor_loss(&d, &p);
        let (vc, va) = (scalar(lc.clone()), scalar(la.clone()));
        let gc = grads_of(&d.critic, &lc.backward()).0;
        let ga = grads_of(&d.actor, &la.backward()).0;
        (vc, va, gc, ga)
    };
    let (c12, a12, gc12, ga12) = eval(&both);
    let (c1, a1, gc1, ga1) = eval(&both[..1]);
    let (c2, a2, gc2, ga2) = eval(&both[1..]);
    assert!(
        (c12 - (c1 + c2)).abs() < 1e-4 * c12.abs().max(1.0),
        "{c12} vs {c1} + {c2}"
    );
    assert!(
        (a12 - (a1 + a2)).abs() < 1e-4 * a12.abs().max(1.0),
        "{a12} vs {a1} + {a2}"
    );
    // Not the mean over the 16 rows: with unequal shards that would differ.
    let p = d.prepare_batches(&both);
    assert!(p.total == 16);
    let sum = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x + y).collect::<Vec<_>>();
    let (sc, sa) = (sum(&gc1, &gc2), sum(&ga1, &ga2));
    assert!(max_abs(&gc12) > 0.0 && max_abs(&ga12) > 0.0);
    assert!(max_diff(&gc12, &sc) < 1e-4 * max_abs(&sc), "critic grads");
    assert!(max_diff(&ga12, &sa) < 1e-4 * max_abs(&sa), "actor grads");
    // The shards' sum is the objective, not the mean: the 2-shard loss is ≈ twice one shard's.
    assert!(c12 > 1.2 * c1.max(c2) || a12.abs() > 1.2 * a1.abs().max(a2.abs()));
}

#[test]
fn actor_and_critic_steps_are_independent() {
    let mut rng = Rng::new(5);
    let o = owned(32, &mut rng);
    let mut d0 = ma(5);
    // The burn path (the host kernels are compared with it in host_tests.rs).
    d0.options.host_kernels = false;
    // The actor loss gives no critic gradient (frozen copy), the critic loss no actor gradient.
    let bs = [o.batch()];
    let (p, y) = prepared(&d0, &bs);
    let ga = actor_loss(&d0, &p).backward();
    assert_eq!(grads_of(&d0.critic, &ga).1, 0);
    assert_eq!(grads_of(&d0.actor, &ga).1, 10);
    let gc = critic_loss(&d0, &p, y.clone()).backward();
    assert_eq!(grads_of(&d0.actor, &gc).1, 0);
    assert_eq!(grads_of(&d0.critic, &gc).1, 10);
    // A full update = actor-only step + critic-only step from the same start.
    let mut d = d0.clone();
    d.update(&bs);
    let mut only_actor = d0.clone();
    actor_step(&mut only_actor, &p);
    let mut only_critic = d0.clone();
    critic_step(&mut only_critic, &p, y);
    assert_eq!(flat(&only_actor.critic), flat(&d0.critic));
    assert_eq!(flat(&only_critic.actor), flat(&d0.actor));
    assert_eq!(flat(&d.actor), flat(&only_actor.actor));
    assert_eq!(flat(&d.critic), flat(&only_critic.critic));
    assert_ne!(flat(&d.actor), flat(&d0.actor));
    assert_ne!(flat(&d.critic), flat(&d0.critic));
    // The concurrent and sequential step orders give the same update.
    let (mut seq, mut conc) = (d0.clone(), d0.clone());
    seq.options.concurrent_steps = false;
    conc.options.concurrent_steps = true;
    let (s_seq, s_conc) = (seq.update(&bs), conc.update(&bs));
    assert_eq!(flat(&seq.actor), flat(&d.actor));
    assert_eq!(flat(&conc.actor), flat(&d.actor));
    assert_eq!(flat(&conc.critic), flat(&d.critic));
    assert_eq!(
        (
            s_seq.critic_loss,
            s_seq.actor_loss,
            s_seq.mean_q,
            s_seq.mean_target
        ),
        (
            s_conc.critic_loss,
            s_conc.actor_loss,
            s_conc.mean_q,
            s_conc.mean_target
        )
    );
    // Targets are untouched by the update.
    assert_eq!(flat(&d.target_actor), flat(&d0.target_actor));
    assert_eq!(flat(&d.target_critic), flat(&d0.target_critic));
}

#[test]
fn soft_update_moves_targets_five_percent() {
    let mut rng = Rng::new(6);
    let o = owned(16, &mut rng);
    let mut d = ma(6);
    assert_eq!(flat(&d.actor), flat(&d.target_actor));
    for _ in 0..3 {
        d.update(&[o.batch()]);
    }
    let (ta, tc) = (flat(&d.target_actor), flat(&d.target_critic));
    let (ma_, mc) = (flat(&d.actor), flat(&d.critic));
    d.soft_update();
    for (t, m, new) in [
        (ta, ma_, flat(&d.target_actor)),
        (tc, mc, flat(&d.target_critic)),
    ] {
        let want: Vec<f32> = t.iter().zip(&m).map(|(t, m)| 0.95 * t + 0.05 * m).collect();
        assert!(max_diff(&new, &want) < 1e-6);
        assert!(max_diff(&new, &t) > 1e-6, "targets moved");
    }
}

#[test]
fn critic_learns_constant_reward_fixed_point() {
    // r = −1 everywhere, γ = 0.5: Q* = −1/(1−γ) = −2 (inside the clamp [−2, 0]).
    let mut rng = Rng::new(7);
    let mut o = owned(64, &mut rng);
    o.r = vec![-1.0; 64];
    let cfg = PolicyConfig {
        gamma: 0.5,
        polyak: 0.8,
        ..PolicyConfig::default()
    };
    assert_eq!(cfg.clip_return(), 2.0);
    let mut d = Ddpg::new(&cfg, Device::flex(), &mut Rng::new(7));
    let mut last = UpdateStats::default();
    for _ in 0..150 {
        last = d.update(&[o.batch()]);
        d.soft_update();
    }
    assert!((last.mean_q + 2.0).abs() < 0.25, "{last:?}");
    assert!(last.critic_loss < 0.05, "{last:?}");
}

#[test]
fn save_load_round_trip_is_exact() {
    let mut rng = Rng::new(8);
    let (o1, o2) = (owned(20, &mut rng), owned(20, &mut rng));
    let mut d = ma(8);
    d.update(&[o1.batch()]);
    d.soft_update();
    d.update(&[o2.batch()]);
    let mut e = round_trip(&d);
    assert_eq!(e.config, d.config);
    for (a, b) in [
        (flat(&d.actor), flat(&e.actor)),
        (flat(&d.critic), flat(&e.critic)),
        (flat(&d.target_actor), flat(&e.target_actor)),
        (flat(&d.target_critic), flat(&e.target_critic)),
    ] {
        assert_eq!(a, b);
    }
    let x = d.prepare(&o1.s, &o1.g);
    assert_eq!(vals(d.actor.forward(&x)), vals(e.actor.forward(&x)));
    // The next update (Adam moments included) is identical.
    let sd = d.update(&[o1.batch(), o2.batch()]);
    let se = e.update(&[o1.batch(), o2.batch()]);
    assert_eq!(sd.critic_loss, se.critic_loss);
    assert_eq!(flat(&d.actor), flat(&e.actor));
    assert_eq!(flat(&d.critic), flat(&e.critic));
    // ... and differs from an update with fresh Adam state (so the test can fail).
    let mut fresh_opt = round_trip(&e);
    fresh_opt.opt_actor = adam();
    fresh_opt.update(&[o1.batch(), o2.batch()]);
    assert_ne!(flat(&fresh_opt.actor), flat(&d.actor));
    // The broadcast bytes load into a plain actor.
    let plain = imagine_common::nets::load_bytes(
        ActorConfig::new().init(&Device::flex(), &mut Rng::new(0)),
        &d.actor_bytes().unwrap(),
    )
    .unwrap();
    assert_eq!(flat(&plain), flat(&d.actor));
}

#[test]
fn a_state_that_does_not_fit_is_an_error() {
    let d = ma(9);
    let st = d.state().unwrap();
    let flat_cfg = PolicyConfig {
        arch: Architecture::Flat,
        ..PolicyConfig::default()
    };
    let e = Ddpg::from_state(&st, &flat_cfg, Device::flex())
        .err()
        .unwrap();
    assert!(e.to_string().contains("policy.arch"), "{e}");
    let mut cut = st.clone();
    cut.actor.params.truncate(cut.actor.params.len() / 2);
    assert!(Ddpg::from_state(&cut, &d.config, Device::flex()).is_err());
    let mut bad = st.clone();
    let mid = bad.critic.optimizer.len() / 2;
    bad.critic.optimizer[mid..mid + 64].fill(0xA5);
    let _ = Ddpg::from_state(&bad, &d.config, Device::flex()); // must not panic
    let mut ids = st;
    ids.actor.param_ids.pop();
    assert!(Ddpg::from_state(&ids, &d.config, Device::flex()).is_err());
}

#[test]
fn flat_architecture_updates_and_round_trips() {
    let mut rng = Rng::new(10);
    let o = owned(24, &mut rng);
    let mut d = flat_arch(10);
    let before = flat(&d.actor);
    let st = d.update(&[o.batch(), o.batch()]);
    assert!(st.critic_loss.is_finite() && st.actor_loss.is_finite());
    assert_ne!(flat(&d.actor), before);
    d.soft_update();
    let mut e = round_trip(&d);
    d.update(&[o.batch()]);
    e.update(&[o.batch()]);
    assert_eq!(flat(&d.critic), flat(&e.critic));
}
