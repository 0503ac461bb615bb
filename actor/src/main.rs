//! `imagine-actor`: one actor process. It owns Playgrounds, the social partner and an inference
//! copy of the policy; runs the episodes the learner's orders give it (its share of each cycle's
//! slots), publishes each one zero-copy, and runs evaluation episodes on request.
//!
//! Main loop: wait for a wake-up → take the newest policy → take the newest order → if it is new
//! and the policy version matches, run it and publish → repeat until SIGTERM or a stop order.

mod policy;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use burn::prelude::Device;
use clap::Parser;
use imagine_common::config::Config;
use imagine_common::ipc::{BlobService, Ipc, Wake, wake};
use imagine_common::playground::OBS_DIM;
use imagine_common::rollout::{EpisodeSpec, Noise, run_batch};
use imagine_common::wire::{BlobKind, EvalFinal, EvalResult, Order, decode, encode};
use policy::PolicyNet;

#[derive(Parser)]
#[command(name = "imagine-actor", version, about = "IMAGINE actor process")]
struct Args {
    /// Run id (namespaces shared memory).
    #[arg(long)]
    run_id: String,
    /// Run directory (logs go to <run-dir>/logs/actor-<k>.log).
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's resolved config.toml.
    #[arg(long)]
    config: PathBuf,
    /// This actor's index (0-based).
    #[arg(long)]
    actor: u32,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let _log = match imagine_common::logging::init(&args.run_dir, &format!("actor-{}", args.actor))
    {
        Ok(g) => g,
        Err(e) => {
            eprintln!("imagine-actor: {}: {e}", args.run_dir.display());
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("actor {} failed: {e}", args.actor);
            ExitCode::FAILURE
        }
    }
}

/// s_T = [o_T, o_T − o_0] of an episode, the state the reward function scores.
fn final_state(obs: &[[f32; OBS_DIM]]) -> Vec<f32> {
    let (first, last) = (&obs[0], &obs[obs.len() - 1]);
    last.iter()
        .copied()
        .chain(last.iter().zip(first).map(|(l, f)| l - f))
        .collect()
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let cfg = Config::load(&args.config)?;
    let me = args.actor;
    let ipc = Ipc::open(&args.run_id, &format!("actor-{me}"))?;
    let orders = ipc.blob_subscriber(BlobService::Orders)?;
    let policy_sub = ipc.blob_subscriber(BlobService::Policy)?;
    let episodes = ipc.episode_publisher()?;
    let results = ipc.blob_publisher(BlobService::EvalResults)?;
    let wake_learner = ipc.notifier(Wake::Learner)?;
    let wake_trainer = ipc.notifier(Wake::RewardTrainer)?;
    let listener = ipc.listener(Wake::Actors)?;
    let device = Device::flex();
    let mut net = PolicyNet::new(cfg.policy.arch, &device);
    let mut version: Option<u64> = None;
    let mut pending: Option<Order> = None;
    let (mut done_cycle, mut done_eval): (Option<(u64, u64)>, Option<(u64, u64)>) = (None, None);
    let noise = Noise {
        gaussian: cfg.policy.noise_eps,
        random: cfg.policy.random_eps,
    };
    let (mut published, mut dropped) = (0u64, 0u64);
    tracing::info!(actor = me, run = %args.run_id, "actor started");
    // Wake the learner so it re-sends anything a restarted actor missed.
    wake(&wake_learner);
    while ipc.wait(&listener, Duration::from_millis(500)) {
        if let Some(bytes) = policy_sub.latest()? {
            let (v, params): (u64, Vec<u8>) = decode(BlobKind::Policy, &bytes)?;
            if version != Some(v) {
                net = net.load(&params)?;
                version = Some(v);
                tracing::debug!(version = v, "policy loaded");
            }
        }
        orders.drain(|b| match decode::<Order>(BlobKind::CycleOrder, b) {
            Ok((_, o)) => pending = Some(o),
            Err(e) => tracing::error!("bad order message: {e}"),
        })?;
        let Some(order) = pending.clone() else {
            continue;
        };
        match order {
            Order::Stop => {
                tracing::info!(published, dropped, "stop order received");
                break;
            }
            Order::Cycle {
                incarnation,
                cycle,
                policy_version,
                actors,
                slots,
                epoch,
            } => {
                if done_cycle == Some((incarnation, cycle)) || version != Some(policy_version) {
                    continue;
                }
                let mine: Vec<_> = slots.iter().filter(|s| s.slot % actors == me).collect();
                let specs: Vec<EpisodeSpec> = mine
                    .iter()
                    .map(|s| {
                        EpisodeSpec::seeded(
                            &s.goal,
                            &s.embedding,
                            s.seed,
                            (!s.exploit).then_some(noise),
                        )
                    })
                    .collect();
                let records = run_batch(specs, |s, g, n| net.act(s, g, n, &device));
                for (s, r) in mine.iter().zip(&records) {
                    let delivered = episodes.send_with(|m| {
                        for (dst, src) in m.observations.iter_mut().zip(&r.observations) {
                            *dst = *src;
                        }
                        for (dst, src) in m.actions.iter_mut().zip(&r.actions) {
                            *dst = *src;
                        }
                        m.goal_embedding.copy_from_slice(&s.embedding);
                        m.goal_id = s.goal_id;
                        let d = r.descriptions.as_slice();
                        m.n_descriptions = d.len() as u32;
                        for (dst, id) in m.descriptions.iter_mut().zip(d) {
                            *dst = id.0;
                        }
                        m.actor = me;
                        m.slot = s.slot;
                        m.cycle = cycle;
                        m.policy_version = policy_version;
                        m.exploit = s.exploit as u32;
                    })?;
                    published += 1;
                    // The learner and the reward-trainer subscribe; fewer means a drop.
                    if delivered < 2 {
                        dropped += 1;
                        tracing::warn!(
                            cycle,
                            slot = s.slot,
                            delivered,
                            "episode not delivered to every subscriber"
                        );
                    }
                }
                done_cycle = Some((incarnation, cycle));
                tracing::debug!(cycle, epoch, episodes = mine.len(), "cycle done");
                wake(&wake_learner);
                wake(&wake_trainer);
            }
            Order::Eval {
                incarnation,
                id,
                policy_version,
                actors,
                jobs,
                final_states,
            } => {
                if done_eval == Some((incarnation, id)) || version != Some(policy_version) {
                    continue;
                }
                let mine: Vec<(usize, _)> = jobs
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| *k as u32 % actors == me)
                    .collect();
                let mut outcomes = Vec::with_capacity(mine.len());
                let mut finals = Vec::new();
                for chunk in mine.chunks(256) {
                    let specs: Vec<EpisodeSpec> = chunk
                        .iter()
                        .map(|(_, j)| EpisodeSpec::seeded(&j.goal, &j.embedding, j.seed, None))
                        .collect();
                    let records = run_batch(specs, |s, g, n| net.act(s, g, n, &device));
                    for ((k, _), r) in chunk.iter().zip(records) {
                        outcomes.push((*k as u32, r.success, r.water_touched, r.food_touched));
                        if final_states {
                            finals.push(EvalFinal {
                                job: *k as u32,
                                state: final_state(&r.observations),
                                descriptions: r
                                    .descriptions
                                    .as_slice()
                                    .iter()
                                    .map(|d| d.0)
                                    .collect(),
                            });
                        }
                    }
                }
                let msg = EvalResult {
                    id,
                    actor: me,
                    outcomes,
                    finals,
                };
                results.send(&encode(BlobKind::Eval, id, &msg))?;
                done_eval = Some((incarnation, id));
                tracing::info!(id, episodes = mine.len(), "evaluation done");
                wake(&wake_learner);
            }
        }
    }
    tracing::info!(actor = me, published, dropped, "actor stopped");
    Ok(())
}
