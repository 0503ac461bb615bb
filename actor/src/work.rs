//! What the actor does with a piece of work: run the episodes (batched, one policy call per
//! step, with the code's exploration noise on training episodes) and publish them — each
//! episode straight into a loaned shared-memory sample, evaluation answers as one blob.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;

use imagine_common::config::Config;
use imagine_common::exit::RoleError;
use imagine_common::ipc::{BlobPublisher, BlobService, EpisodePublisher, Ipc, Wake, wake};
use imagine_common::wire::{BlobKind, EvalFinal, EvalResult, TargetPool, encode};
use imagine_env::evaluation;
use imagine_env::rng::Rng;
use imagine_env::rollout::{EpisodeRecord, EpisodeSpec, Noise, run_batch};

use crate::inbox::{CycleWork, EvalWork, Inbox};

/// The actor's publishers and counters.
pub struct Worker {
    episodes: EpisodePublisher,
    results: BlobPublisher,
    /// Wakes the learner (also used to announce this actor).
    pub wake_learner: Notifier<ipc::Service>,
    wake_trainer: Notifier<ipc::Service>,
    me: u32,
    noise: Noise,
    /// Free-running episodes are not reproducible anyway; a time salt keeps a restarted actor
    /// from repeating its predecessor's scenes.
    free_rng: Rng,
    free_batch: u64,
    /// Episodes published.
    pub published: u64,
    /// Episodes some subscriber did not get.
    pub dropped: u64,
}

/// Where an episode goes in the cycle: its target, slot, cycle, policy version, noise.
struct Label<'a> {
    embedding: &'a [f32],
    goal_id: i32,
    slot: u32,
    cycle: u64,
    policy_version: u64,
    exploit: bool,
}

impl Worker {
    /// Open the actor's publishers.
    pub fn open(ipc: &Ipc, cfg: &Config, me: u32) -> Result<Worker, RoleError> {
        let salt = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Ok(Worker {
            episodes: ipc.episode_publisher()?,
            results: ipc.blob_publisher(BlobService::EvalResults)?,
            wake_learner: ipc.notifier(Wake::Learner)?,
            wake_trainer: ipc.notifier(Wake::RewardTrainer)?,
            me,
            noise: Noise {
                gaussian: cfg.policy.noise_eps,
                random: cfg.policy.random_eps,
            },
            free_rng: Rng::derive(cfg.run.seed ^ salt, 0xF4EE + me as u64),
            free_batch: 0,
            published: 0,
            dropped: 0,
        })
    }

    /// This actor's evaluation jobs: deterministic episodes (`imagine_env::evaluation`), the
    /// outcomes (and on test epochs the final states with their descriptions) back to the
    /// learner.
    pub fn evaluate(&mut self, inbox: &Inbox, w: &EvalWork) -> Result<(), RoleError> {
        let episodes: Vec<(&str, &[f32], u64)> = w
            .jobs
            .iter()
            .map(|(_, j)| (j.goal.as_str(), j.embedding.as_slice(), j.seed))
            .collect();
        let records = evaluation::run_episodes(&episodes, |s, g, _| inbox.act(s, g));
        let mut outcomes = Vec::with_capacity(w.jobs.len());
        let mut finals = Vec::new();
        for ((k, _), r) in w.jobs.iter().zip(&records) {
            outcomes.push((*k as u32, r.success, r.water_touched, r.food_touched));
            if w.final_states {
                finals.push(EvalFinal {
                    job: *k as u32,
                    state: imagine_env::state::final_state(&r.observations).to_vec(),
                    descriptions: r.descriptions.as_slice().iter().map(|d| d.0).collect(),
                });
            }
        }
        let n = outcomes.len();
        let msg = EvalResult {
            id: w.id,
            actor: self.me,
            outcomes,
            finals,
        };
        self.results.send(&encode(BlobKind::Eval, w.id, &msg))?;
        tracing::info!(id = w.id, episodes = n, "evaluation done");
        wake(&self.wake_learner);
        Ok(())
    }

    /// This actor's slots of a lock-step cycle, with the slot's seed and the worker's noise.
    pub fn cycle(&mut self, inbox: &Inbox, w: &CycleWork) -> Result<(), RoleError> {
        let noise = self.noise;
        let specs = w
            .slots
            .iter()
            .map(|s| {
                EpisodeSpec::seeded(&s.goal, &s.embedding, s.seed, (!s.exploit).then_some(noise))
            })
            .collect();
        let records = run_batch(specs, |s, g, _| inbox.act(s, g));
        for (s, r) in w.slots.iter().zip(&records) {
            let label = Label {
                embedding: &s.embedding,
                goal_id: s.goal_id,
                slot: s.slot,
                cycle: w.cycle,
                policy_version: w.policy_version,
                exploit: s.exploit,
            };
            self.publish(r, &label)?;
            imagine_common::fault::point("actor.episode");
        }
        tracing::debug!(cycle = w.cycle, episodes = w.slots.len(), "cycle done");
        wake(&self.wake_learner);
        wake(&self.wake_trainer);
        Ok(())
    }

    /// One free-running batch: this actor's logical workers' episodes toward targets drawn
    /// from the pool with the lock-step distribution.
    pub fn free_batch(
        &mut self,
        inbox: &Inbox,
        actors: u32,
        pool: &TargetPool,
    ) -> Result<(), RoleError> {
        let per_worker = pool.episodes_per_worker.max(1) as usize;
        let workers = inbox.free_workers(actors);
        let targets = pool.draw(workers * per_worker, &mut self.free_rng);
        let exploit: Vec<bool> = (0..workers)
            .map(|_| self.free_rng.bernoulli(pool.p_exploit))
            .collect();
        let seeds: Vec<u64> = targets.iter().map(|_| self.free_rng.next_u64()).collect();
        let noise = self.noise;
        let specs = targets
            .iter()
            .zip(&seeds)
            .enumerate()
            .map(|(k, (t, seed))| {
                EpisodeSpec::seeded(
                    &t.text,
                    &t.embedding,
                    *seed,
                    (!exploit[k / per_worker]).then_some(noise),
                )
            })
            .collect();
        let records = run_batch(specs, |s, g, _| inbox.act(s, g));
        let v = inbox.version();
        for (k, (t, r)) in targets.iter().zip(&records).enumerate() {
            let label = Label {
                embedding: &t.embedding,
                goal_id: t.id,
                slot: k as u32,
                cycle: self.free_batch,
                policy_version: v,
                exploit: exploit[k / per_worker],
            };
            self.publish(r, &label)?;
        }
        self.free_batch += 1;
        wake(&self.wake_learner);
        wake(&self.wake_trainer);
        Ok(())
    }

    /// Copy one episode into a loaned shared-memory sample and send it; count a drop.
    fn publish(&mut self, r: &EpisodeRecord, l: &Label) -> Result<(), RoleError> {
        let me = self.me;
        let delivered = self.episodes.send_with(|m| {
            m.set_episode(r);
            m.goal_embedding.copy_from_slice(l.embedding);
            m.goal_id = l.goal_id;
            m.actor = me;
            m.slot = l.slot;
            m.cycle = l.cycle;
            m.policy_version = l.policy_version;
            m.exploit = l.exploit as u32;
        })?;
        self.published += 1;
        // The learner and the reward-trainer subscribe; fewer means a drop.
        if delivered < 2 {
            self.dropped += 1;
            // Every drop is counted; the log gets the 1st, 2nd, 4th, … and every 1000th, since a
            // free-running learner that is behind drops many.
            if self.dropped.is_power_of_two() || self.dropped.is_multiple_of(1000) {
                tracing::warn!(
                    cycle = l.cycle,
                    slot = l.slot,
                    delivered,
                    dropped = self.dropped,
                    "episode not delivered to every subscriber"
                );
            }
        }
        Ok(())
    }
}
