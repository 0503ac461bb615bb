//! Tests of the networks (release mode, small batches).

use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;

use super::or_net::{OR_REFERENCE, or_reference_values};
use super::*;
use imagine_env::grammar::catalog;
use imagine_env::playground::{OBJ_DIM, OBS_DIM, STATE_DIM, obj_offset};
use imagine_env::rng::Rng;

fn dev() -> Device {
    Device::flex()
}

fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn random_states(b: usize, rng: &mut Rng) -> Vec<f32> {
    (0..b * STATE_DIM)
        .map(|_| rng.range(-1.0, 1.0) as f32)
        .collect()
}

fn random_tensor(shape: [usize; 2], rng: &mut Rng, device: &Device) -> Tensor<2> {
    let v = (0..shape[0] * shape[1])
        .map(|_| rng.range(-1.0, 1.0) as f32)
        .collect::<Vec<_>>();
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn goals(n: usize) -> Vec<&'static str> {
    catalog()
        .train()
        .iter()
        .take(n)
        .map(String::as_str)
        .collect()
}

/// Swap objects 0 and 2 in every state, both in the observation and in the Δ block.
fn swap_objects(states: &[f32]) -> Vec<f32> {
    let mut out = states.to_vec();
    for s in out.chunks_exact_mut(STATE_DIM) {
        for half in [0, OBS_DIM] {
            let (a, c) = (half + obj_offset(0), half + obj_offset(2));
            for k in 0..OBJ_DIM {
                s.swap(a + k, c + k);
            }
        }
    }
    out
}

#[test]
fn object_inputs_layout_matches_spec() {
    let d = dev();
    let s: Vec<f32> = (0..2 * STATE_DIM).map(|i| i as f32).collect();
    let t = object_inputs(states_tensor(&s, &d));
    assert_eq!(t.dims(), [2, 3, OBJ_INPUT_DIM]);
    let host = object_inputs_host(&s);
    assert_eq!(vals(t), host);
    // object 1 of state 0: body 0..3, Δbody 120..123, obj 42..81, Δobj 162..201
    let x1 = &host[OBJ_INPUT_DIM..2 * OBJ_INPUT_DIM];
    assert_eq!(&x1[0..6], &[0.0, 1.0, 2.0, 120.0, 121.0, 122.0]);
    assert_eq!(x1[6], 42.0);
    assert_eq!(x1[44], 80.0);
    assert_eq!(x1[45], 162.0);
    assert_eq!(x1[83], 200.0);
}

#[test]
fn forward_shapes() {
    let d = dev();
    let mut rng = Rng::new(1);
    let b = 5;
    let st = states_tensor(&random_states(b, &mut rng), &d);
    let g = goals_tensor(&goals(b), &d).unwrap();
    assert_eq!(g.dims(), [b, 4, 51]);
    let enc = LanguageEncoderConfig::new().init(&d, &mut rng);
    let h = enc.forward(g.clone());
    assert_eq!(h.dims(), [b, EMBED_DIM]);
    let rew = RewardNetConfig::new().init(&d, &mut rng).unwrap();
    assert_eq!(rew.forward(st.clone(), g.clone()).dims(), [b, 1]);
    assert_eq!(rew.per_object(st.clone(), h.clone()).dims(), [b, 3]);
    let p = vals(rew.forward_embedding(st.clone(), h.clone()));
    assert!(p.iter().all(|&v| v > 0.0099 && v < 0.9901));
    let act = ActorConfig::new().init(&d, &mut rng);
    let a = act.forward(st.clone(), h.clone());
    assert_eq!(a.dims(), [b, 3]);
    assert!(vals(a.clone()).iter().all(|v| v.abs() <= 1.0));
    let cri = CriticConfig::new().init(&d, &mut rng);
    assert_eq!(cri.forward(st.clone(), a.clone(), h.clone()).dims(), [b, 1]);
    let fa = FlatConfig::new().init_actor(&d, &mut rng);
    assert_eq!(fa.forward(st.clone(), h.clone()).dims(), [b, 3]);
    let fc = FlatConfig::new().init_critic(&d, &mut rng);
    assert_eq!(fc.forward(st.clone(), a, h.clone()).dims(), [b, 1]);
    let fr = FlatRewardConfig::new().init(&d, &mut rng);
    assert_eq!(fr.forward(st, g).dims(), [b, 1]);
    let or = OrNet::pretrained(&d).unwrap();
    assert_eq!(or.forward(Tensor::zeros([b, 3], &d)).dims(), [b, 1]);
}

#[test]
fn widths_match_spec() {
    let d = dev();
    let mut rng = Rng::new(2);
    let act = ActorConfig::new().init(&d, &mut rng);
    assert_eq!(act.cast.weight.dims(), [100, 84]);
    assert_eq!(act.obj_l1.weight.dims(), [84, 256]);
    assert_eq!(act.obj_l2.weight.dims(), [256, 252]);
    assert_eq!(act.l3.weight.dims(), [252, 256]);
    assert_eq!(act.l4.weight.dims(), [256, 3]);
    let cri = CriticConfig::new().init(&d, &mut rng);
    assert_eq!(cri.cast.weight.dims(), [100, 87]);
    assert_eq!(cri.obj_l1.weight.dims(), [87, 256]);
    assert_eq!(cri.obj_l2.weight.dims(), [256, 261]);
    assert_eq!(cri.l3.weight.dims(), [261, 256]);
    assert_eq!(cri.l4.weight.dims(), [256, 1]);
    // Kaiming-uniform bound √(6/fan_in), zero bias.
    let w = vals(act.obj_l1.weight.val());
    let bound = (6.0f32 / 84.0).sqrt();
    let m = w.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    assert!(m <= bound && m > 0.9 * bound, "max {m} bound {bound}");
    assert!(
        vals(act.obj_l1.bias.as_ref().unwrap().val())
            .iter()
            .all(|&v| v == 0.0)
    );
}

#[test]
fn lstm_init_schemes() {
    let d = dev();
    let enc = LanguageEncoderConfig::new().init(&d, &mut Rng::new(3));
    let g = &enc.lstm.forget_gate.as_ref().unwrap().hidden_transform;
    let b = vals(g.bias.as_ref().unwrap().val());
    assert!(b.iter().all(|v| v.abs() <= 0.1) && b.iter().any(|v| v.abs() > 0.05));
    let tf = LanguageEncoderConfig::new()
        .with_init(LstmInit::Tf)
        .init(&d, &mut Rng::new(3));
    let f = tf.lstm.forget_gate.as_ref().unwrap();
    assert!(
        vals(f.input_transform.bias.as_ref().unwrap().val())
            .iter()
            .all(|&v| v == 1.0)
    );
    assert!(
        vals(f.hidden_transform.bias.as_ref().unwrap().val())
            .iter()
            .all(|&v| v == 0.0)
    );
    let ib = vals(
        tf.lstm
            .input_gate
            .input_transform
            .bias
            .as_ref()
            .unwrap()
            .val(),
    );
    assert!(ib.iter().all(|&v| v == 0.0));
}

#[test]
fn encoder_distinguishes_goals() {
    let d = dev();
    let enc = LanguageEncoderConfig::new().init(&d, &mut Rng::new(4));
    let gs = goals(3);
    let h = vals(enc.encode(&[gs[0], gs[1], gs[0], gs[2]], &d).unwrap());
    let row = |i: usize| &h[i * EMBED_DIM..(i + 1) * EMBED_DIM];
    assert_eq!(row(0), row(2));
    assert!(max_diff(row(0), row(1)) > 1e-3);
    assert!(max_diff(row(1), row(3)) > 1e-3);
    assert!(enc.encode(&["not a goal"], &d).is_err());
}

#[test]
fn true_last_token_reads_the_last_word() {
    let d = dev();
    let cfg = LanguageEncoderConfig::new();
    let plain = cfg.init(&d, &mut Rng::new(5));
    let last = cfg
        .clone()
        .with_true_last_token(true)
        .init(&d, &mut Rng::new(5));
    let goal = catalog()
        .train()
        .iter()
        .find(|g| g.split_whitespace().count() == 3)
        .unwrap()
        .as_str();
    let g = goals_tensor(&[goal], &d).unwrap();
    let short = plain.forward(g.clone().slice([0..1, 0..3, 0..51]));
    let full_last = last.forward(g.clone());
    assert!(max_diff(&vals(short.clone()), &vals(full_last)) < 1e-6);
    // The default (code) behaviour also runs over the padding step, which changes the output.
    assert!(max_diff(&vals(short), &vals(plain.forward(g))) > 1e-4);
}

#[test]
fn or_net_matches_reference_values() {
    let d = dev();
    let got = or_reference_values(&OrNet::pretrained(&d).unwrap(), &d);
    for ((x, want), g) in OR_REFERENCE.iter().zip(&got) {
        assert!((g - want).abs() <= 0.05, "f({x:?}) = {g}, reference {want}");
    }
}

#[test]
fn binary_reward_rounds_half_to_even() {
    assert!(!binary_reward(0.5));
    assert!(!binary_reward(0.49));
    assert!(binary_reward(0.51));
    assert!(!binary_reward(0.01));
    assert!(binary_reward(0.99));
    let d = dev();
    let t = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, 0.7, 0.2], [3, 1]), &d);
    assert_eq!(binary_rewards(t), vec![false, true, false]);
}

#[test]
fn objects_permutation_invariance() {
    let d = dev();
    let mut rng = Rng::new(6);
    let b = 4;
    let s = random_states(b, &mut rng);
    let (st, sw) = (states_tensor(&s, &d), states_tensor(&swap_objects(&s), &d));
    let h = random_tensor([b, EMBED_DIM], &mut rng, &d);
    let a = random_tensor([b, 3], &mut rng, &d);
    let act = ActorConfig::new().init(&d, &mut rng);
    let cri = CriticConfig::new().init(&d, &mut rng);
    let rew = RewardNetConfig::new().init(&d, &mut rng).unwrap();
    let da = max_diff(
        &vals(act.forward(st.clone(), h.clone())),
        &vals(act.forward(sw.clone(), h.clone())),
    );
    assert!(da < 1e-5, "actor {da}");
    let dc = max_diff(
        &vals(cri.forward(st.clone(), a.clone(), h.clone())),
        &vals(cri.forward(sw.clone(), a, h.clone())),
    );
    assert!(dc < 1e-5, "critic {dc}");
    // Per-object reward probabilities permute exactly.
    let r = vals(rew.per_object(st.clone(), h.clone()));
    let rs = vals(rew.per_object(sw.clone(), h.clone()));
    for i in 0..b {
        assert!((r[3 * i] - rs[3 * i + 2]).abs() < 1e-6);
        assert!((r[3 * i + 1] - rs[3 * i + 1]).abs() < 1e-6);
        assert!((r[3 * i + 2] - rs[3 * i]).abs() < 1e-6);
    }
    // The reward output is invariant when the probabilities are saturated, which is where the
    // reward is used: with per-object values at ~0 or ~1 the soft OR is symmetric. In general
    // the learned OR network is only approximately symmetric (measured below).
    let or = &rew.or_net;
    let p = Tensor::<2>::from_data(
        TensorData::new(
            vec![
                0.0f32, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0,
            ],
            [4, 3],
        ),
        &d,
    );
    let q = Tensor::<2>::from_data(
        TensorData::new(
            vec![
                1.0f32, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0,
            ],
            [4, 3],
        ),
        &d,
    );
    let dor = max_diff(&vals(or.forward(p)), &vals(or.forward(q)));
    assert!(dor < 1e-3, "OR saturated asymmetry {dor}");
    let dr = max_diff(
        &vals(rew.forward_embedding(st, h.clone())),
        &vals(rew.forward_embedding(sw, h)),
    );
    eprintln!("actor {da:e} critic {dc:e} OR-saturated {dor:e} reward {dr:e}");
    assert!(dr < 0.05, "reward permutation difference {dr}");
}

#[test]
fn or_params_frozen_others_update() {
    let d = dev().autodiff();
    let mut rng = Rng::new(7);
    let b = 8;
    let model = RewardNetConfig::new().init(&d, &mut rng).unwrap();
    let st = states_tensor(&random_states(b, &mut rng), &d);
    let g = goals_tensor(&goals(b), &d).unwrap();
    let y = Tensor::<2>::from_data(
        TensorData::new(vec![1.0f32, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0], [b, 1]),
        &d,
    );
    let before = model.clone();
    let loss = or_net::bce(model.forward(st, g), y);
    let grads = loss.backward();
    assert!(model.or_net.l1.weight.val().grad(&grads).is_none());
    assert!(model.obj_l1.weight.val().grad(&grads).is_some());
    let gp = GradientsParams::from_grads(grads, &model);
    let mut opt = AdamConfig::new().init();
    let after = opt.step(1e-2, model, gp);
    let same = |a: &Linear, b: &Linear| {
        max_diff(&vals(a.weight.val()), &vals(b.weight.val())) == 0.0
            && max_diff(
                &vals(a.bias.as_ref().unwrap().val()),
                &vals(b.bias.as_ref().unwrap().val()),
            ) == 0.0
    };
    assert!(same(&before.or_net.l1, &after.or_net.l1));
    assert!(same(&before.or_net.l2, &after.or_net.l2));
    assert!(same(&before.or_net.l3, &after.or_net.l3));
    assert!(!same(&before.cast, &after.cast));
    assert!(!same(&before.obj_l1, &after.obj_l1));
    assert!(!same(&before.obj_l2, &after.obj_l2));
    assert!(!same(
        &before.encoder.lstm.cell_gate.input_transform,
        &after.encoder.lstm.cell_gate.input_transform
    ));
    // Reloading parameters keeps the OR network frozen.
    let bytes = to_bytes(&after).unwrap();
    let fresh = RewardNetConfig::new().init(&d, &mut Rng::new(8)).unwrap();
    let loaded = fresh.load_bytes(&bytes).unwrap();
    assert!(!loaded.or_net.l1.weight.val().is_require_grad());
    assert!(loaded.obj_l1.weight.val().is_require_grad());
}

#[test]
fn export_import_round_trip() {
    let d = dev();
    let mut rng = Rng::new(9);
    let b = 3;
    let st = states_tensor(&random_states(b, &mut rng), &d);
    let g = goals_tensor(&goals(b), &d).unwrap();
    let h = random_tensor([b, EMBED_DIM], &mut rng, &d);
    let a = random_tensor([b, 3], &mut rng, &d);

    let enc = LanguageEncoderConfig::new().init(&d, &mut rng);
    let enc2 = load_bytes(
        LanguageEncoderConfig::new().init(&d, &mut rng),
        &to_bytes(&enc).unwrap(),
    )
    .unwrap();
    assert_eq!(vals(enc.forward(g.clone())), vals(enc2.forward(g.clone())));

    let rew = RewardNetConfig::new().init(&d, &mut rng).unwrap();
    let rew2 = RewardNetConfig::new().init(&d, &mut rng).unwrap();
    let before = vals(rew2.forward(st.clone(), g.clone()));
    let rew2 = rew2.load_bytes(&to_bytes(&rew).unwrap()).unwrap();
    let want = vals(rew.forward(st.clone(), g.clone()));
    assert_eq!(want, vals(rew2.forward(st.clone(), g.clone())));
    assert_ne!(want, before);

    let act = ActorConfig::new().init(&d, &mut rng);
    let act2 = load_bytes(
        ActorConfig::new().init(&d, &mut rng),
        &to_bytes(&act).unwrap(),
    )
    .unwrap();
    assert_eq!(
        vals(act.forward(st.clone(), h.clone())),
        vals(act2.forward(st.clone(), h.clone()))
    );

    let cri = CriticConfig::new().init(&d, &mut rng);
    let path = std::env::temp_dir().join(format!("imagine-nets-critic-{}.bpk", std::process::id()));
    save_file(&cri, &path).unwrap();
    let cri2 = load_file(CriticConfig::new().init(&d, &mut rng), &path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(
        vals(cri.forward(st.clone(), a.clone(), h.clone())),
        vals(cri2.forward(st.clone(), a.clone(), h.clone()))
    );

    let fr = FlatRewardConfig::new().init(&d, &mut rng);
    let fr2 = load_bytes(
        FlatRewardConfig::new().init(&d, &mut rng),
        &to_bytes(&fr).unwrap(),
    )
    .unwrap();
    assert_eq!(
        vals(fr.forward(st.clone(), g.clone())),
        vals(fr2.forward(st, g))
    );
}

#[test]
fn inference_copy_from_autodiff_matches() {
    let ad = dev().autodiff();
    let plain = dev();
    let mut rng = Rng::new(10);
    let b = 2;
    let s = random_states(b, &mut rng);
    let hv: Vec<f32> = (0..b * EMBED_DIM)
        .map(|_| rng.range(-1.0, 1.0) as f32)
        .collect();
    let act = ActorConfig::new().init(&ad, &mut rng);
    let inf = inference_copy(&act);
    let h_ad = Tensor::<2>::from_data(TensorData::new(hv.clone(), [b, EMBED_DIM]), &ad);
    let h_pl = Tensor::<2>::from_data(TensorData::new(hv, [b, EMBED_DIM]), &plain);
    let y_ad = vals(act.forward(states_tensor(&s, &ad), h_ad));
    let y_pl = inf.forward(states_tensor(&s, &plain), h_pl);
    assert!(!y_pl.is_autodiff());
    assert_eq!(y_ad, vals(y_pl));
    // An actor process can load the learner's bytes on the plain device.
    let far = load_bytes(
        ActorConfig::new().init(&plain, &mut rng),
        &to_bytes(&act).unwrap(),
    )
    .unwrap();
    let hv2 = Tensor::<2>::zeros([b, EMBED_DIM], &plain);
    assert_eq!(
        vals(far.forward(states_tensor(&s, &plain), hv2.clone())),
        vals(inf.forward(states_tensor(&s, &plain), hv2))
    );
}

#[test]
fn bad_bytes_are_errors() {
    let d = dev();
    let mut rng = Rng::new(11);
    let act = ActorConfig::new().init(&d, &mut rng);
    assert!(load_bytes(act.clone(), b"definitely not burnpack").is_err());
    assert!(load_bytes(act.clone(), &[]).is_err());
    let mut bytes = to_bytes(&act).unwrap();
    bytes.truncate(bytes.len() / 2);
    assert!(load_bytes(act.clone(), &bytes).is_err());
    // Right format, wrong architecture.
    let cri = CriticConfig::new().init(&d, &mut rng);
    assert!(load_bytes(act, &to_bytes(&cri).unwrap()).is_err());
    assert!(load_file(cri, "/nonexistent/imagine/critic.bpk").is_err());
}

#[test]
fn fast_pair_scoring_matches_the_reference() {
    use imagine_env::playground::Playground;
    use imagine_env::social_partner::organise_scene;
    let d = dev();
    let mut rng = Rng::new(21);
    let model = RewardNetConfig::new().init(&d, &mut rng).unwrap();
    // Real states (one-hot types, zero Δ one-hot / Δ RGB) from random episodes.
    let mut states = Vec::new();
    for e in 0..12 {
        let mut pg = Playground::new(organise_scene(catalog().train()[e * 7].as_str(), &mut rng));
        for _ in 0..(e * 3) {
            pg.step([
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ]);
        }
        let mut s = [0.0; STATE_DIM];
        pg.state(&mut s);
        states.extend(s.iter().map(|&x| x as f32));
    }
    let goals: Vec<f32> = (0..5 * EMBED_DIM)
        .map(|_| rng.range(-1.0, 1.0) as f32)
        .collect();
    let pairs: Vec<(u32, u32)> = (0..12u32)
        .flat_map(|i| (0..5u32).map(move |j| (i, j)))
        .collect();
    let fast = model.score_pairs(&states, &goals, &pairs);
    let slow = model.score_pairs_reference(&states, &goals, &pairs);
    let tensor = model.score_pairs_tensor(&states, &goals, &pairs);
    assert_eq!(fast.len(), 60);
    for (name, v) in [("fused", &fast), ("tensor", &tensor)] {
        assert!(
            max_diff(v, &slow) < 1e-5,
            "{name} vs reference {}",
            max_diff(v, &slow)
        );
    }
    // Pairs in any order and any number, split over threads, give the same values.
    // 9,500 pairs are 5 chunks of work, shared by however many threads are asked for.
    let shuffled: Vec<(u32, u32)> = pairs.iter().rev().copied().cycle().take(9500).collect();
    for threads in [1, 2, 3, 7] {
        let many = model.score_pairs_on(&states, &goals, &shuffled, threads);
        for (&(i, j), &p) in shuffled.iter().zip(&many) {
            assert_eq!(p, fast[i as usize * 5 + j as usize], "{threads} threads");
        }
    }
    // A state that breaks the invariants falls back to the reference and still agrees.
    let mut odd = states.clone();
    odd[OBS_DIM + 3] = 0.5; // a non-zero Δ one-hot entry
    let fast = model.score_pairs(&odd, &goals, &pairs);
    let slow = model.score_pairs_reference(&odd, &goals, &pairs);
    assert!(max_diff(&fast, &slow) < 1e-6);
}
