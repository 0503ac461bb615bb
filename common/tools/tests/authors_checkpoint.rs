//! The authors' trained agent in our burn modules: the encoder, actor and reward function must
//! reproduce `reference.json` (8 goal embeddings, 24 states' actions and reward probabilities)
//! within 1e-4, and the agent must solve the train goals in our Playground.

use std::path::PathBuf;

use burn::prelude::*;
use imagine_common::nets::{goals_tensor, save_file, states_tensor};
use imagine_env::playground::STATE_DIM;
use imagine_env::reference_data::shared_file;
use imagine_tools::authors_checkpoint::{AuthorsCheckpoint, Tensors};
use imagine_tools::evaluation::{EvalConfig, Policy, evaluate, evaluate_goals};
use imagine_tools::import::{
    AuthorsAgent, BuildError, actor_from_torch, load_checkpoint_dir, reward_from_torch,
    save_checkpoint_dir,
};

const TOL: f64 = 1e-4;

fn dir() -> PathBuf {
    shared_file("data/authors_checkpoint").expect("authors checkpoint")
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn encoder_actor_and_reward_reproduce_the_reference_outputs() {
    let dev = Device::flex();
    let ck = AuthorsCheckpoint::load(&dir()).unwrap();
    let agent = AuthorsAgent::from_checkpoint(&ck, &dev).unwrap();
    let policy = agent.policy(&dev);

    // Goal embeddings (LSTM output at step 4).
    let goals: Vec<&str> = ck.goal_embeddings.iter().map(|(g, _)| g.as_str()).collect();
    let ours = policy.embed(&goals);
    let mut max_emb = 0.0f64;
    for ((g, want), got) in ck.goal_embeddings.iter().zip(&ours) {
        assert_eq!(want.len(), 100, "{g}");
        for (a, b) in want.iter().zip(got) {
            max_emb = max_emb.max((a - *b as f64).abs());
        }
    }

    // Actor actions and reward probabilities on the reference states.
    let n = ck.states.len();
    let states: Vec<f32> = ck
        .states
        .iter()
        .flat_map(|s| s.state.iter().map(|&x| x as f32))
        .collect();
    assert_eq!(states.len(), n * STATE_DIM);
    let sgoals: Vec<&str> = ck.states.iter().map(|s| s.goal.as_str()).collect();
    let emb: Vec<f32> = policy.embed(&sgoals).concat();
    let actions = policy.act(&states, &emb, n);
    let probs = values(agent.reward.forward(
        states_tensor(&states, &dev),
        goals_tensor(&sgoals, &dev).unwrap(),
    ));
    let (mut max_act, mut max_p) = (0.0f64, 0.0f64);
    for (k, s) in ck.states.iter().enumerate() {
        for j in 0..3 {
            max_act = max_act.max((s.actor_action[j] - actions[k * 3 + j] as f64).abs());
        }
        max_p = max_p.max((s.reward_probability - probs[k] as f64).abs());
    }
    println!(
        "max |error|: embeddings {max_emb:.2e}, actions {max_act:.2e}, reward probabilities {max_p:.2e}"
    );
    assert!(max_emb < TOL, "embeddings differ by {max_emb}");
    assert!(max_act < TOL, "actions differ by {max_act}");
    assert!(max_p < TOL, "reward probabilities differ by {max_p}");
}

#[test]
fn building_checks_names_and_shapes() {
    let dev = Device::flex();
    let ck = AuthorsCheckpoint::load(&dir()).unwrap();
    let mut actor: Tensors = ck.actor.clone();
    actor.remove("fc_pi.fc_layers.1.bias");
    let e = actor_from_torch(&actor, &dev).unwrap_err();
    assert!(matches!(e, BuildError::Missing { .. }));
    assert_eq!(
        e.to_string(),
        "actor: tensor \"fc_pi.fc_layers.1.bias\" is missing"
    );
    let mut reward: Tensors = ck.reward.clone();
    reward.get_mut("lstm.weight_hh_l0").unwrap().shape = vec![100, 400];
    let e = reward_from_torch(&reward, &dev).unwrap_err().to_string();
    assert_eq!(
        e,
        "reward function (LSTM): tensor \"lstm.weight_hh_l0\" has shape [100, 400], expected [400, 100]"
    );
    let e = load_checkpoint_dir(&std::env::temp_dir().join("imagine-no-such-ckpt"), &dev)
        .unwrap_err()
        .to_string();
    assert!(e.ends_with("no actor.bpk"), "{e}");
}

#[test]
fn trained_agent_solves_the_train_goals() {
    let dev = Device::flex();
    let agent = AuthorsAgent::load(&dir(), &dev).unwrap();
    let policy = agent.policy(&dev);
    let cfg = EvalConfig {
        train_episodes: 2,
        test_episodes: 2,
        ..Default::default()
    };
    let r = evaluate(&policy, &cfg);
    print!("{}", r.table());
    assert!(r.sr_train >= 0.9, "SR_train {}", r.sr_train);
}

#[test]
fn own_checkpoint_format_gives_identical_results() {
    let dev = Device::flex();
    let agent = AuthorsAgent::load(&dir(), &dev).unwrap();
    let tmp = std::env::temp_dir().join(format!("imagine-own-ckpt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    save_checkpoint_dir(&agent.actor, &agent.reward, &tmp).unwrap();
    let goals = [
        "Go left",
        "Grasp any cat",
        "Grow green tree",
        "Grasp blue door",
        "Grow any animal",
    ];
    let reps = [3; 5];
    let cfg = EvalConfig::default();
    let direct = evaluate_goals(&agent.policy(&dev), &goals, &reps, &cfg);
    let via_reward = load_checkpoint_dir(&tmp, &dev).unwrap();
    let r1 = evaluate_goals(&via_reward, &goals, &reps, &cfg);
    assert_eq!(direct.per_goal, r1.per_goal);
    // encoder.bpk instead of reward.bpk.
    std::fs::remove_file(tmp.join("reward.bpk")).unwrap();
    save_file(&agent.reward.encoder, tmp.join("encoder.bpk")).unwrap();
    let via_encoder = load_checkpoint_dir(&tmp, &dev).unwrap();
    assert_eq!(via_encoder.embed(&goals), agent.policy(&dev).embed(&goals));
    let r2 = evaluate_goals(&via_encoder, &goals, &reps, &cfg);
    assert_eq!(direct.per_goal, r2.per_goal);
    std::fs::remove_file(tmp.join("actor.bpk")).unwrap();
    let e = load_checkpoint_dir(&tmp, &dev).unwrap_err().to_string();
    assert!(e.ends_with("no actor.bpk"), "{e}");
    std::fs::remove_dir_all(&tmp).ok();
}
