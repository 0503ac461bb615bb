//! The end of an epoch: wait for the reward-trainer's end-of-epoch work, evaluate the policy on
//! the actors (the evaluation of `imagine_env::evaluation`: each train goal
//! `eval.train_episodes` times, and at epochs 0, `test_every`, 2·`test_every`, … and the last
//! each test goal `test_episodes` times, deterministic, oracle on s_T), write the metrics row
//! and checkpoint.

use std::collections::BTreeMap;
use std::time::Instant;

use imagine_common::config::Schedule;
use imagine_common::exit::RoleError;
use imagine_common::ipc::WaitError;
use imagine_common::metrics::{F1Summary, f1_by_goal, labels_from_descriptions, summarise};
use imagine_common::wire::{BlobKind, EvalFinal, EvalJob, EvalResult, Order, decode};
use imagine_env::evaluation::{self as eval, Outcome};
use imagine_env::grammar::{DescrId, Split, catalog};

use crate::learner::{EpochStats, Learner};
use crate::ports::Ports;
use crate::record::EvalOutcome;

/// One answered evaluation: per job its outcome, and the final states when they were asked
/// for.
struct Answers {
    outcomes: BTreeMap<u32, Outcome>,
    finals: BTreeMap<u32, EvalFinal>,
}

impl Learner {
    /// Close the epoch of the cycles done: reward-trainer's end of epoch → evaluate → record →
    /// checkpoint.
    pub(crate) fn end_epoch(&mut self, ports: &Ports) -> Result<(), RoleError> {
        let epoch = self.c.epoch;
        // Lock-step: the reward function of the evaluation is the one updated after this
        // epoch's last cycle (free-running, the reward-trainer counts its own epochs).
        if self.cfg.run.schedule == Schedule::LockStep {
            let what = format!("the reward-trainer's end of epoch {epoch}");
            let deadline = self.deadlines.reward_update;
            ports
                .ipc
                .wait_for(&ports.listener, &what, deadline, |woken| {
                    ports.greet(woken);
                    self.refresh(ports).map_err(WaitError::Other)?;
                    Ok((self.trainer.status.epochs_done > epoch).then_some(()))
                })?;
        } else if epoch + 1 == self.cfg.run.epochs {
            self.settle_reward_function(ports)?;
        }
        let t = Instant::now();
        let eval = self.evaluate(ports, epoch)?;
        let t_eval = t.elapsed().as_secs_f64();
        self.c.epoch += 1;
        self.record(epoch, &eval, t_eval)?;
        // The checkpoint is the state at the start of the next epoch: empty accumulators.
        self.stats = EpochStats::default();
        self.epoch_start = Instant::now();
        self.mark_boundary();
        crate::checkpoint::save(self)?;
        let (rss, peak) = imagine_common::logging::resident_mib().unwrap_or((-1.0, -1.0));
        tracing::info!(
            epoch,
            episodes_skipped = self.c.skipped,
            stale_trainer_statuses = self.trainer.status_order.stale,
            rss_mib = rss,
            peak_rss_mib = peak,
            "epoch done"
        );
        Ok(())
    }

    /// Free-running, before the last evaluation: wait until the reward-trainer has closed the
    /// run's epochs and no reward update of them is still running, and load its newest model, so
    /// the last row, the trainer's last checkpoint and the reward function the run ends with
    /// hold every update the schedule made due (otherwise which ones made it depends on timing).
    fn settle_reward_function(&mut self, ports: &Ports) -> Result<(), RoleError> {
        let epochs = self.cfg.run.epochs;
        let what = format!("the reward updates of the run's {epochs} epochs");
        let deadline = self.deadlines.reward_update;
        ports
            .ipc
            .wait_for(&ports.listener, &what, deadline, |woken| {
                ports.greet(woken);
                // The actors keep publishing meanwhile.
                self.drain_free(ports)
                    .map_err(|e| WaitError::Other(e.to_string()))?;
                self.refresh(ports).map_err(WaitError::Other)?;
                let s = &self.trainer.status;
                let settled = s.epochs_done >= epochs
                    && s.background_epoch.is_none_or(|e| e >= epochs)
                    && self.trainer.reward_version >= Some(s.reward_version);
                Ok(settled.then_some(()))
            })?;
        tracing::info!(
            version = self.trainer.reward_version.unwrap_or(0),
            updates = self.trainer.status.reward_updates,
            "reward function settled for the last evaluation"
        );
        Ok(())
    }

    /// Evaluate on the actors. Success rates, adaptation and the zero-shot reward F1.
    fn evaluate(&mut self, ports: &Ports, epoch: u64) -> Result<EvalOutcome, RoleError> {
        let e = &self.cfg.eval;
        let (train_now, test_now) =
            eval::evaluated_sets(epoch, self.cfg.run.epochs, e.train_every, e.test_every);
        let goals = eval::goal_list(train_now, test_now, e.train_episodes, e.test_episodes);
        if goals.is_empty() {
            return Ok(EvalOutcome::none());
        }
        let jobs = eval::jobs(self.cfg.run.seed, epoch, &goals);
        let answers = self.run_evaluation(ports, epoch, &goals, &jobs, test_now)?;
        let outcomes: Vec<(DescrId, Outcome)> = answers
            .outcomes
            .iter()
            .map(|(k, o)| (jobs[*k as usize].goal, *o))
            .collect();
        // Without train (test) goals their rates are NaN and there is no adaptation.
        let summary = eval::summarise(&outcomes);
        let sr = summary.rates;
        // The zero-shot reward F1 is a test-set measure: only on test epochs.
        let zero_shot =
            (test_now && !answers.finals.is_empty()).then(|| self.zero_shot_f1(&answers.finals));
        tracing::info!(
            epoch,
            sr_train = sr.train,
            sr_test = sr.test,
            f1_zs_test = zero_shot.map_or(f64::NAN, |z| z.test),
            "evaluation"
        );
        Ok(EvalOutcome {
            sr_train: sr.train,
            sr_test: sr.test,
            by_type: sr.by_type,
            by_predicate: sr.by_predicate,
            adaptation: summary.adaptation.map(|a| (a.water, a.food)),
            zero_shot,
        })
    }

    /// Send the evaluation order (job k goes to actor `eval::owner(k, n)`) and gather every
    /// answer. The goals are embedded in one call, in list order, with the current encoder.
    fn run_evaluation(
        &mut self,
        ports: &Ports,
        epoch: u64,
        goals: &[(DescrId, usize)],
        eval_jobs: &[eval::Job],
        final_states: bool,
    ) -> Result<Answers, RoleError> {
        let c = catalog();
        let texts: Vec<&str> = goals.iter().map(|(g, _)| c.text(*g)).collect();
        let emb: BTreeMap<DescrId, Vec<f32>> = goals
            .iter()
            .map(|g| g.0)
            .zip(self.trainer.scorer.embed(&texts))
            .collect();
        let jobs: Vec<EvalJob> = eval_jobs
            .iter()
            .map(|j| EvalJob {
                goal: c.text(j.goal).to_string(),
                embedding: emb[&j.goal].clone(),
                seed: j.seed,
            })
            .collect();
        self.c.eval_id += 1;
        let id = self.c.eval_id;
        let n = jobs.len();
        let order = Order::Eval {
            incarnation: self.incarnation,
            id,
            policy_version: self.c.policy_version,
            actors: self.cfg.run.actors as u32,
            jobs,
            final_states,
        };
        ports.send_order(id, &order)?;
        imagine_common::fault::point("learner.evaluation");
        let mut answers = Answers {
            outcomes: BTreeMap::new(),
            finals: BTreeMap::new(),
        };
        let free = self.cfg.run.schedule == Schedule::FreeRunning;
        let what = format!("evaluation results of epoch {epoch} ({n} episodes)");
        let deadline = self.deadlines.evaluation;
        // The contract's bad-message rule: a valid result ends the streak.
        let bad = imagine_common::contract::streak::BadStreak::default();
        // A second wait after the actors that owe results were replaced (peers.rs).
        for replaced in [false, true] {
            let waited = ports
                .ipc
                .wait_for(&ports.listener, &what, deadline, |woken| {
                    ports.greet(woken);
                    if free {
                        // Actors keep publishing while they evaluate: keep their episodes.
                        self.drain_free(ports)
                            .map_err(|e| WaitError::Other(e.to_string()))?;
                    }
                    ports
                        .results
                        .drain(|b| match decode::<EvalResult>(BlobKind::Eval, b) {
                            Ok((_, r)) if r.id == id => match r.validate(n) {
                                Ok(()) => {
                                    bad.good();
                                    answers.outcomes.extend(r.outcomes.iter().map(
                                        |&(k, success, water, food)| {
                                            (
                                                k,
                                                Outcome {
                                                    success,
                                                    water,
                                                    food,
                                                },
                                            )
                                        },
                                    ));
                                    answers
                                        .finals
                                        .extend(r.finals.into_iter().map(|f| (f.job, f)));
                                }
                                Err(e) => {
                                    let _ = bad.bad();
                                    tracing::error!(
                                        actor = r.actor,
                                        "bad evaluation result dropped: {e}"
                                    );
                                }
                            },
                            Ok(_) => {}
                            Err(e) => {
                                let _ = bad.bad();
                                tracing::error!("bad evaluation result dropped: {e}");
                            }
                        })?;
                    bad.check().map_err(|e| {
                        WaitError::Other(format!(
                            "{} bad evaluation results in a row; stopping",
                            e.0
                        ))
                    })?;
                    Ok((answers.outcomes.len() == n).then_some(()))
                });
            match waited {
                Ok(()) => break,
                Err(WaitError::Deadline { seconds, .. }) if !replaced => {
                    let done = (0..n as u32).map(|k| answers.outcomes.contains_key(&k));
                    let owing = crate::peers::owing(done, self.cfg.run.actors);
                    self.replace_actors(&owing, &what, seconds)?;
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(answers)
    }

    /// Zero-shot F1 of the current reward function on the test goals, over the final states of
    /// the evaluation episodes, labelled by the social partner's descriptions of those states.
    fn zero_shot_f1(&self, finals: &BTreeMap<u32, EvalFinal>) -> F1Summary {
        let c = catalog();
        let goals: Vec<DescrId> = c.ids(Split::Test).collect();
        let texts: Vec<&str> = goals.iter().map(|&g| c.text(g)).collect();
        let emb = self.trainer.scorer.embed(&texts).concat();
        let states: Vec<f32> = finals
            .values()
            .flat_map(|f| f.state.iter().copied())
            .collect();
        let descriptions: Vec<Vec<DescrId>> = finals
            .values()
            .map(|f| f.descriptions.iter().map(|&d| DescrId(d)).collect())
            .collect();
        let labels = labels_from_descriptions(&goals, &descriptions);
        let predictions = self.trainer.scorer.reward_matrix(&states, &emb);
        let per_goal = f1_by_goal(&goals, &labels, &predictions);
        let summary = summarise(&per_goal);
        tracing::info!(
            states = descriptions.len(),
            goals_with_positives = per_goal.iter().filter(|g| g.positives > 0).count(),
            f1_test = summary.test,
            "zero-shot reward F1"
        );
        summary
    }
}
