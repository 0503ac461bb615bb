//! Storing a cycle's episodes (the replay shards and their modular buffer, spec §7.4) and the
//! cycle's updates (hindsight relabelling, spec §7.5, then one DDPG step on the sum of the
//! workers' losses, spec §7.3).

use std::time::Instant;

use imagine_common::config::Schedule;
use imagine_common::exit::RoleError;
use imagine_common::wire::{EpisodeMsg, TargetGoal, TargetPool};
use std::collections::BTreeMap;

use imagine_env::exploration::I2cMode;
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::social_partner::Descriptions;

use crate::ddpg::Transitions;
use crate::hindsight::{
    CycleEpisode, GoalMemory, HindsightPlan, cycle_reached_goals, materialise_training_batch,
    score_plans,
};
use crate::learner::Learner;

/// Goals tested on s_T per cycle for the modular buffer (imagined per worker; known when the
/// social partner is away): the code's 50.
const ACCEPTANCE_GOALS: usize = 50;

impl Learner {
    /// Store one cycle's episodes (in slot order: episode k belongs to logical worker
    /// k / episodes_per_worker) with their modular-buffer goals: the social partner's
    /// descriptions, plus imagined goals the learned reward accepts on s_T.
    pub(crate) fn store_cycle(&mut self, episodes: &[Box<EpisodeMsg>]) -> Result<(), RoleError> {
        let t = Instant::now();
        let per_worker = self.cfg.run.episodes_per_worker;
        let lock_step = self.cfg.run.schedule == Schedule::LockStep;
        let reported = lock_step.then_some(self.trainer.status.feedback.as_slice());
        let sp_reached =
            listed_under(episodes, reported, &self.trainer.book_ids).map_err(RoleError::crash)?;
        let descriptions: Vec<Descriptions> = episodes
            .iter()
            .map(|m| Descriptions::from_ids(&m.description_ids().collect::<Vec<DescrId>>()))
            .collect();
        // The paper counts every episode; the code counted rank 0's (logical worker 0's)
        // episodes only, deduplicated per cycle (`eval.i2c`).
        let counted = match self.cfg.eval.i2c {
            I2cMode::Paper => &descriptions[..],
            I2cMode::CodeRank0 => &descriptions[..per_worker.min(descriptions.len())],
        };
        self.stats.i2c.add_cycle(counted, self.cfg.eval.i2c);
        for m in episodes {
            // Saturating: a resumed learner's counter can be behind its predecessor's actors.
            let lag = self.c.policy_version.saturating_sub(m.policy_version);
            self.stats.lag = self.stats.lag.max(lag);
            self.stats.lag_sum += lag;
        }
        let reached = {
            let memory = GoalMemory::from_book(&self.trainer.book);
            let ce: Vec<CycleEpisode> = episodes
                .iter()
                .zip(&sp_reached)
                .enumerate()
                .map(|(k, (m, r))| CycleEpisode {
                    worker: k / per_worker,
                    msg: m,
                    sp_reached: self.trainer.status.sp_present.then_some(r.as_slice()),
                })
                .collect();
            cycle_reached_goals(
                &ce,
                &memory,
                ACCEPTANCE_GOALS,
                &mut self.c.rank0_rng,
                &mut self.c.worker_rngs,
                &mut self.trainer.scorer,
            )
        };
        for (k, (m, r)) in episodes.iter().zip(&reached).enumerate() {
            self.shards[k / per_worker]
                .add_episode(m, r)
                .map_err(|e| RoleError::crash(format!("replay: {e}")))?;
        }
        self.stats.episodes += episodes.len() as u64;
        self.stats.t_store += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// One update: each worker samples its transitions from its own shard and relabels them
    /// (hindsight: the workers' score queries go to the reward function as one call), then
    /// one DDPG step on the sum of the workers' losses.
    pub(crate) fn update_once(&mut self) {
        let n = self.cfg.policy.batch_per_worker;
        let memory = GoalMemory::from_book(&self.trainer.book);
        let active = self.cfg.imagination.active(self.c.epoch);
        let workers = self.shards.len();
        let mut rows = Transitions::new(workers, n);
        let mut pos = 0.0;
        let th = Instant::now();
        // Each worker draws only from its own rng, so planning all workers before scoring
        // draws the same numbers as planning, scoring and finishing one worker at a time.
        let plans: Vec<HindsightPlan> = (0..workers)
            .map(|w| {
                let rng = &mut self.c.worker_rngs[w];
                let refs = self.shards[w].sample(w as u16, n, rng);
                HindsightPlan::new(
                    &self.shards,
                    &refs,
                    &memory,
                    active,
                    &self.cfg.hindsight,
                    rng,
                )
            })
            .collect();
        let scores = score_plans(&plans, &mut self.trainer.scorer);
        for (w, (plan, scores)) in plans.iter().zip(&scores).enumerate() {
            let batch = plan.finish(scores, &self.cfg.hindsight, &mut self.c.worker_rngs[w]);
            pos += batch.positive_ratio();
            materialise_training_batch(&self.shards, &batch, &memory, rows.worker_mut(w));
        }
        self.stats.t_hindsight += th.elapsed().as_secs_f64();
        let u = self.ddpg.update(&rows.batches());
        let st = &mut self.stats;
        st.critic_loss += u.critic_loss;
        st.actor_loss += u.actor_loss;
        st.mean_q += u.mean_q;
        st.positive_ratio += pos / workers as f64;
        st.updates += 1;
        self.c.updates += 1;
    }

    /// The target distribution (spec §7.6) of the current goal book; imagined batches only
    /// with `imagined_allowed`.
    pub(crate) fn target_pool(&self, imagined_allowed: bool) -> TargetPool {
        let goal = |g: &imagine_common::wire::GoalEntry| TargetGoal {
            id: g.id as i32,
            text: g.text.clone(),
            embedding: g.embedding.clone(),
        };
        let (imagined, known): (Vec<_>, Vec<_>) =
            self.trainer.book.goals.iter().partition(|g| g.imagined);
        TargetPool {
            book_version: self.trainer.book.version,
            known: known.into_iter().map(goal).collect(),
            p_imagined: if imagined_allowed && !imagined.is_empty() {
                self.cfg.imagination.p_imagined_targets
            } else {
                0.0
            },
            imagined: imagined.into_iter().map(goal).collect(),
            p_exploit: self.cfg.policy.p_exploit,
            episodes_per_worker: self.cfg.run.episodes_per_worker as u32,
        }
    }
}

/// The goal-book ids each episode of a cycle is listed under for the social partner's feedback
/// (spec §7.4 (a)). Lock-step passes the reward-trainer's report for this very cycle (`listed`
/// per slot: one positive / one negative lists only its positive, exhaustive every train
/// description); free-running (exhaustive feedback only: the config refuses one positive / one
/// negative there) reads the episode's own train descriptions, which is what exhaustive
/// feedback lists. Goals not in the book are left out. A report of another length than the
/// cycle is not this cycle's: an error, never a silent fall-back to the descriptions.
pub(crate) fn listed_under(
    episodes: &[Box<EpisodeMsg>],
    reported: Option<&[Vec<u16>]>,
    book_ids: &BTreeMap<String, u32>,
) -> Result<Vec<Vec<u32>>, String> {
    let c = catalog();
    if let Some(r) = reported
        && r.len() != episodes.len()
    {
        return Err(format!(
            "the reward-trainer's feedback report lists {} episodes, the cycle has {}",
            r.len(),
            episodes.len()
        ));
    }
    Ok(episodes
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let listed: Vec<DescrId> = match reported {
                Some(r) => r[k].iter().map(|&d| DescrId(d)).collect(),
                None => m
                    .description_ids()
                    .filter(|&d| c.split(d) == Split::Train)
                    .collect(),
            };
            listed
                .into_iter()
                .filter_map(|d| book_ids.get(c.text(d)).copied())
                .collect()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With one positive / one negative feedback an episode is listed only under the goal the
    /// partner gave, not under everything it described (the Fig. 5 fix).
    #[test]
    fn episodes_are_listed_under_the_partners_feedback() {
        let c = catalog();
        let train: Vec<DescrId> = c.ids(Split::Train).take(3).collect();
        let book_ids: BTreeMap<String, u32> = train
            .iter()
            .enumerate()
            .map(|(i, &g)| (c.text(g).to_string(), i as u32))
            .collect();
        let mut m = Box::new(EpisodeMsg::zeroed());
        let described = [train[0], train[1], train[1], train[2]];
        m.n_descriptions = described.len() as u32;
        for (dst, d) in m.descriptions.iter_mut().zip(described) {
            *dst = d.0;
        }
        let eps = vec![m];
        // Free-running / exhaustive: every train description, duplicates kept.
        assert_eq!(
            listed_under(&eps, None, &book_ids).unwrap(),
            vec![vec![0, 1, 1, 2]]
        );
        // Lock-step: what the reward-trainer reports the feedback listed.
        let one_pos = vec![vec![train[1].0]];
        assert_eq!(
            listed_under(&eps, Some(&one_pos), &book_ids).unwrap(),
            vec![vec![1]]
        );
        // A report of another cycle size is not this cycle's: an error naming both sizes.
        let wrong = vec![vec![train[1].0], vec![]];
        let e = listed_under(&eps, Some(&wrong), &book_ids).unwrap_err();
        assert!(e.contains("lists 2 episodes, the cycle has 1"), "{e}");
    }
}
