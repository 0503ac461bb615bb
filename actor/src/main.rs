//! `imagine-actor`: one actor process. It owns Playgrounds, the social partner and an inference
//! copy of the policy; runs the episodes the learner's orders give it (its share of each cycle's
//! slots), publishes each one zero-copy, and runs evaluation episodes on request.
//!
//! Main loop: wait for a wake-up (free-running: only look) → take the newest policy → take the
//! newest order of each kind → run a new evaluation order, then a new lock-step cycle whose
//! policy version matches, or (free-running) one batch toward targets drawn from the current
//! pool, and publish → repeat until SIGTERM or a stop order.

mod policy;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use burn::prelude::Device;
use clap::Parser;
use imagine_common::config::Config;
use imagine_common::ipc::{BlobService, Ipc, Wake, wake};
use imagine_common::wire::{BlobKind, EvalFinal, EvalResult, Order, TargetPool, decode, encode};
use imagine_env::rng::Rng;
use imagine_env::rollout::{EpisodeRecord, EpisodeSpec, Noise, run_batch};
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
    // The newest order of each kind: an evaluation may arrive while free-running targets are
    // current, and neither may hide the other.
    let mut cycle_order: Option<Order> = None;
    let mut eval_order: Option<Order> = None;
    let mut free: Option<(u32, TargetPool)> = None;
    let (mut done_cycle, mut done_eval): (Option<(u64, u64)>, Option<(u64, u64)>) = (None, None);
    let noise = Noise {
        gaussian: cfg.policy.noise_eps,
        random: cfg.policy.random_eps,
    };
    // Free-running episodes are not reproducible anyway; a time salt keeps a restarted actor
    // from repeating its predecessor's scenes.
    let salt = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut free_rng = Rng::derive(cfg.run.seed ^ salt, 0xF4EE + me as u64);
    let mut free_batch = 0u64;
    let mut out = Outbox {
        episodes: &episodes,
        me,
        published: 0,
        dropped: 0,
    };
    tracing::info!(actor = me, run = %args.run_id, "actor started");
    // Wake the learner so it re-sends anything a restarted actor missed.
    wake(&wake_learner);
    loop {
        // Free-running actors never block: they only look for news between batches.
        let busy = free.is_some() && version.is_some();
        let alive = if busy {
            ipc.poll(&listener)
        } else {
            ipc.wait(&listener, Duration::from_millis(500))
        };
        if !alive {
            break;
        }
        if let Some(bytes) = policy_sub.latest()? {
            let (v, params): (u64, Vec<u8>) = decode(BlobKind::Policy, &bytes)?;
            if version != Some(v) {
                net = net.load(&params)?;
                version = Some(v);
                tracing::debug!(version = v, "policy loaded");
            }
        }
        let mut stop = false;
        orders.drain(|b| match decode::<Order>(BlobKind::CycleOrder, b) {
            Ok((_, o @ Order::Eval { .. })) => eval_order = Some(o),
            Ok((_, Order::Free { actors, pool, .. })) => {
                free = Some((actors, pool));
                cycle_order = None;
            }
            Ok((_, o @ Order::Cycle { .. })) => {
                cycle_order = Some(o);
                free = None;
            }
            Ok((_, Order::Stop)) => stop = true,
            Err(e) => tracing::error!("bad order message: {e}"),
        })?;
        if stop {
            tracing::info!(
                published = out.published,
                dropped = out.dropped,
                "stop order received"
            );
            break;
        }
        if let Some(Order::Eval {
            incarnation,
            id,
            policy_version,
            actors,
            jobs,
            final_states,
        }) = &eval_order
        {
            if done_eval != Some((*incarnation, *id)) && version == Some(*policy_version) {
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
                        if *final_states {
                            finals.push(EvalFinal {
                                job: *k as u32,
                                state: imagine_env::state::final_state(&r.observations).to_vec(),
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
                    id: *id,
                    actor: me,
                    outcomes,
                    finals,
                };
                results.send(&encode(BlobKind::Eval, *id, &msg))?;
                done_eval = Some((*incarnation, *id));
                tracing::info!(id, episodes = mine.len(), "evaluation done");
                wake(&wake_learner);
            }
        }
        if let Some(Order::Cycle {
            incarnation,
            cycle,
            policy_version,
            actors,
            slots,
            epoch,
        }) = &cycle_order
        {
            if done_cycle == Some((*incarnation, *cycle)) || version != Some(*policy_version) {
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
                out.publish(
                    r,
                    &s.embedding,
                    s.goal_id,
                    s.slot,
                    *cycle,
                    *policy_version,
                    s.exploit,
                )?;
            }
            done_cycle = Some((*incarnation, *cycle));
            tracing::debug!(cycle, epoch, episodes = mine.len(), "cycle done");
            wake(&wake_learner);
            wake(&wake_trainer);
        }
        if let (Some((actors, pool)), Some(v)) = (&free, version) {
            // This actor's logical workers (at least one, so every actor works).
            let workers = (0..cfg.run.logical_workers as u32)
                .filter(|w| w % actors == me)
                .count()
                .max(1);
            let per_worker = pool.episodes_per_worker.max(1) as usize;
            let targets = pool.draw(workers * per_worker, &mut free_rng);
            let exploit: Vec<bool> = (0..workers)
                .map(|_| free_rng.bernoulli(pool.p_exploit))
                .collect();
            let seeds: Vec<u64> = targets.iter().map(|_| free_rng.next_u64()).collect();
            let specs: Vec<EpisodeSpec> = targets
                .iter()
                .zip(&seeds)
                .enumerate()
                .map(|(k, (t, seed))| {
                    let noise = (!exploit[k / per_worker]).then_some(noise);
                    EpisodeSpec::seeded(&t.text, &t.embedding, *seed, noise)
                })
                .collect();
            let records = run_batch(specs, |s, g, n| net.act(s, g, n, &device));
            for (k, (t, r)) in targets.iter().zip(&records).enumerate() {
                out.publish(
                    r,
                    &t.embedding,
                    t.id,
                    k as u32,
                    free_batch,
                    v,
                    exploit[k / per_worker],
                )?;
            }
            free_batch += 1;
            wake(&wake_learner);
            wake(&wake_trainer);
        }
    }
    let (published, dropped) = (out.published, out.dropped);
    tracing::info!(actor = me, published, dropped, "actor stopped");
    Ok(())
}

/// Publishes episodes and counts the ones some subscriber did not get.
struct Outbox<'a> {
    episodes: &'a imagine_common::ipc::EpisodePublisher,
    me: u32,
    published: u64,
    dropped: u64,
}

impl Outbox<'_> {
    /// Copy one episode into a loaned shared-memory sample and send it.
    #[allow(clippy::too_many_arguments)]
    fn publish(
        &mut self,
        r: &EpisodeRecord,
        embedding: &[f32],
        goal_id: i32,
        slot: u32,
        cycle: u64,
        policy_version: u64,
        exploit: bool,
    ) -> Result<(), Box<dyn std::error::Error>> {
        let me = self.me;
        let delivered = self.episodes.send_with(|m| {
            m.set_episode(r);
            m.goal_embedding.copy_from_slice(embedding);
            m.goal_id = goal_id;
            m.actor = me;
            m.slot = slot;
            m.cycle = cycle;
            m.policy_version = policy_version;
            m.exploit = exploit as u32;
        })?;
        self.published += 1;
        // The learner and the reward-trainer subscribe; fewer means a drop.
        if delivered < 2 {
            self.dropped += 1;
            // Every drop is counted; the log gets the 1st, 2nd, 4th, … and every 1000th, since a
            // free-running learner that is behind drops many.
            if self.dropped.is_power_of_two() || self.dropped % 1000 == 0 {
                tracing::warn!(
                    cycle,
                    slot,
                    delivered,
                    dropped = self.dropped,
                    "episode not delivered to every subscriber"
                );
            }
        }
        Ok(())
    }
}
