//! The learner's records: one [`EpochRow`] per epoch in `metrics/epochs.csv`, the same scalars
//! in TensorBoard, and the launcher's status line. A resumed learner first checks that
//! `epochs.csv` holds exactly the epochs its checkpoint covers (refusing the start if not) and
//! cuts every record back to them, so each epoch is recorded exactly once.
//!
//! Timing columns of a row count one span, the epoch's: from its start to its row, summed over
//! incarnations, each incarnation up to its last cycle boundary (what its checkpoint holds) and
//! the last one to the row; what a stopped or killed incarnation did after its last boundary,
//! and the time the learner was down, are in none of them (docs/processes.md).

use std::time::Instant;

use imagine_common::config::Config;
use imagine_common::durable::{WriteError, write_atomic};
use imagine_common::exit::RoleError;
use imagine_common::metrics::tensorboard::EventWriter;
use imagine_common::metrics::{CsvAppender, EpochRow, F1Summary, Real, RowKey};
use imagine_common::run_dir::RunPaths;
use imagine_env::grammar::{Split, catalog};
use imagine_env::imagination::coverage_precision;

use crate::learner::{EpochStats, Learner};
use crate::metrics::GoalCounts;

/// What an epoch's evaluation measured.
pub(crate) struct EvalOutcome {
    pub sr_train: f64,
    pub sr_test: f64,
    pub by_type: Vec<f64>,
    pub by_predicate: Vec<f64>,
    /// (water, food) fractions on the adaptation goals, on test epochs.
    pub adaptation: Option<(f64, f64)>,
    /// Zero-shot reward F1 on the test goals, on test epochs.
    pub zero_shot: Option<F1Summary>,
}

impl EvalOutcome {
    /// No evaluation this epoch (`eval.train_every`): every success rate is an empty cell.
    pub fn none() -> EvalOutcome {
        EvalOutcome {
            sr_train: f64::NAN,
            sr_test: f64::NAN,
            by_type: vec![f64::NAN; 5],
            by_predicate: vec![f64::NAN; 3],
            adaptation: None,
            zero_shot: None,
        }
    }
}

/// The open record files.
pub struct Recorder {
    epochs: CsvAppender<EpochRow>,
    tb: Option<EventWriter>,
    /// When this process started, and the `wall_seconds` of the last row an earlier
    /// incarnation wrote: together they make `wall_seconds` cumulative across resumes.
    started: Instant,
    wall_offset: f64,
}

impl Recorder {
    /// Open the records of a learner that has closed `epochs_done` epochs: `epochs.csv` must
    /// hold the rows of epochs 0…epochs_done − 1 (else the start is refused, naming the file and
    /// the first bad row); rows and points of later epochs (written after its checkpoint) are
    /// dropped.
    pub fn open(paths: &RunPaths, cfg: &Config, epochs_done: u64) -> Result<Recorder, RoleError> {
        let csv = paths.metrics_of::<EpochRow>();
        std::fs::create_dir_all(csv.parent().expect("metrics dir"))
            .map_err(|e| WriteError::at(&csv, e))?;
        let covered: Vec<RowKey> = (0..epochs_done).map(RowKey::epoch).collect();
        let (epochs, kept) = CsvAppender::<EpochRow>::resume(&csv, &covered)?;
        let wall_offset = kept
            .last()
            .map(|r| r.wall_seconds.0)
            .filter(|w| w.is_finite())
            .unwrap_or(0.0);
        // TensorBoard's step is the episode count at the end of each epoch.
        let last_step = (epochs_done * cfg.run.episodes_per_epoch()) as i64;
        let learner = imagine_common::contract::roles::Role::Learner;
        let tb = EventWriter::resume_until(&paths.tensorboard(learner), learner.name(), last_step);
        Ok(Recorder {
            epochs,
            tb,
            started: Instant::now(),
            wall_offset,
        })
    }

    /// Learner wall time so far, summed over incarnations.
    fn wall_seconds(&self) -> f64 {
        self.wall_offset + self.started.elapsed().as_secs_f64()
    }
}

impl Learner {
    /// Seconds of the current epoch so far, over incarnations (the span every timing column of
    /// its row counts; see the module's docs).
    pub(crate) fn epoch_seconds(&self) -> f64 {
        self.stats.t_earlier + self.epoch_start.elapsed().as_secs_f64()
    }

    /// Write the metrics row of `epoch`, its TensorBoard points and the status line.
    pub(crate) fn record(
        &mut self,
        epoch: u64,
        ev: &EvalOutcome,
        t_eval: f64,
    ) -> Result<(), RoleError> {
        let row = self.epoch_row(epoch, ev, t_eval);
        self.recorder.epochs.append(&row)?;
        if let Some(tb) = &mut self.recorder.tb {
            let points = row.scalars();
            let refs: Vec<(&str, f64)> = points.iter().map(|(t, v)| (t.as_str(), *v)).collect();
            if let Err(e) = tb
                .scalars(row.episodes as i64, &refs)
                .and_then(|_| tb.flush())
            {
                tracing::warn!("TensorBoard events not written: {e}");
            }
        }
        let status = format!(
            "epoch {} cycle {} episodes {} sr_train {} known {} imagined {} eps/s {:.1}\n",
            epoch + 1,
            self.c.cycle,
            row.episodes,
            csv_cell(ev.sr_train),
            row.known_goals,
            row.imagined_goals,
            row.episodes_per_s.0
        );
        // The status line is for humans: a failure to write it (even a full disk) must not stop
        // a run whose records are intact, so it is only logged.
        if let Err(e) = write_atomic(&self.paths.status(), status.as_bytes()) {
            tracing::warn!("status line not written: {e}");
        }
        Ok(())
    }

    /// The [`EpochRow`] of `epoch` from the epoch's accumulators and its evaluation.
    fn epoch_row(&self, epoch: u64, ev: &EvalOutcome, t_eval: f64) -> EpochRow {
        let st: &EpochStats = &self.stats;
        let c = catalog();
        let imagined: Vec<String> = self
            .trainer
            .book
            .goals
            .iter()
            .filter(|g| g.imagined)
            .map(|g| g.text.clone())
            .collect();
        let in_test = imagined
            .iter()
            .filter(|t| c.id(t).is_some_and(|id| c.split(id) == Split::Test))
            .count();
        let counts = GoalCounts::of(&self.trainer.book);
        let (coverage, precision) = if imagined.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            coverage_precision(&imagined)
        };
        let zs = ev.zero_shot;
        let zs_type = |t: usize| Real(zs.map_or(f64::NAN, |z| z.by_type[t]));
        let (water, food) = ev.adaptation.unwrap_or((f64::NAN, f64::NAN));
        let u = st.updates.max(1) as f64;
        let epoch_seconds = self.epoch_seconds();
        let known = self.trainer.book.goals.len() - imagined.len();
        EpochRow {
            epoch,
            episodes: self.c.cycle * self.cfg.run.episodes_per_cycle() as u64,
            cycles: self.c.cycle,
            updates: self.c.updates,
            sr_train: Real(ev.sr_train),
            sr_test: Real(ev.sr_test),
            sr_test_type1: Real(ev.by_type[0]),
            sr_test_type2: Real(ev.by_type[1]),
            sr_test_type3: Real(ev.by_type[2]),
            sr_test_type4: Real(ev.by_type[3]),
            sr_test_type5: Real(ev.by_type[4]),
            i2c_train: st.i2c.i2c(Split::Train),
            i2c_test: st.i2c.i2c(Split::Test),
            i2c_extra: st.i2c.i2c(Split::Extra),
            sr_train_go: Real(ev.by_predicate[0]),
            sr_train_grasp: Real(ev.by_predicate[1]),
            sr_train_grow: Real(ev.by_predicate[2]),
            known_goals: known as u64,
            imagined_goals: imagined.len() as u64,
            imagined_in_test: in_test as u64,
            reward_f1: Real(self.trainer.status.reward_f1),
            reward_updates: self.trainer.status.reward_updates,
            critic_loss: Real(st.critic_loss / u),
            actor_loss: Real(st.actor_loss / u),
            mean_q: Real(st.mean_q / u),
            pos_rew_ratio: Real(st.positive_ratio / u),
            episodes_per_s: Real(st.episodes as f64 / epoch_seconds),
            updates_per_s: Real(st.updates as f64 / st.t_update.max(1e-9)),
            policy_lag: st.lag,
            seconds_rollout: Real(st.t_rollout),
            seconds_trainer: Real(st.t_trainer),
            seconds_store: Real(st.t_store),
            seconds_update: Real(st.t_update),
            seconds_hindsight: Real(st.t_hindsight),
            seconds_eval: Real(t_eval),
            epoch_seconds: Real(epoch_seconds),
            wall_seconds: Real(self.recorder.wall_seconds()),
            imagination_active: self.cfg.imagination.active(epoch) as u64,
            known_train: counts.known[0] as u64,
            known_test: counts.known[1] as u64,
            known_other: counts.known[2] as u64,
            imagined_train: counts.imagined[0] as u64,
            imagined_test: counts.imagined[1] as u64,
            imagined_other: counts.imagined[2] as u64,
            imagined_coverage: Real(coverage),
            imagined_precision: Real(precision),
            reward_f1_zs_test: Real(zs.map_or(f64::NAN, |z| z.test)),
            reward_f1_zs_type1: zs_type(0),
            reward_f1_zs_type2: zs_type(1),
            reward_f1_zs_type3: zs_type(2),
            reward_f1_zs_type4: zs_type(3),
            reward_f1_zs_type5: zs_type(4),
            adapt_water: Real(water),
            adapt_food: Real(food),
            policy_lag_mean: Real(st.lag_sum as f64 / st.episodes.max(1) as f64),
            episodes_skipped: self.c.skipped,
            learner_peak_rss_mib: Real(
                imagine_common::logging::resident_mib().map_or(f64::NAN, |m| m.1),
            ),
        }
    }
}

/// A real as the CSV writes it (6 decimals, empty for NaN), for the status line.
fn csv_cell(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x:.6}")
    }
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use imagine_common::config::Config;
    use imagine_common::metrics::EpochRow;

    use super::EvalOutcome;
    use crate::learner::Learner;

    /// The row of epoch 0 from a learner resumed in `dir`.
    fn resumed_row(cfg: &Config, dir: &std::path::Path) -> EpochRow {
        let l = Learner::new(cfg.clone(), dir).unwrap();
        assert_eq!(l.c.cycle, 1, "resumed mid-epoch");
        l.epoch_row(0, &EvalOutcome::none(), 0.25)
    }

    /// A learner stopped at a cycle boundary 6 s into epoch 0 (5 s of it updating, 0.5 s
    /// collecting) and resumed at once: every timing column of the epoch's row counts the same
    /// span, the whole epoch, so the phases fit in `epoch_seconds` and the rates use it.
    #[test]
    fn a_resumed_epoch_counts_one_span_in_every_timing_column() {
        let dir = std::env::temp_dir().join(format!("imagine-timing-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = Config::default();
        let mut l = Learner::new(cfg.clone(), &dir).unwrap();
        l.epoch_start = Instant::now()
            .checked_sub(Duration::from_secs(6))
            .expect("the machine has been up 6 s");
        l.c.cycle = 1;
        l.stats.t_update = 5.0;
        l.stats.t_rollout = 0.5;
        l.stats.updates = 50;
        l.stats.episodes = 12;
        l.mark_boundary();
        crate::checkpoint::save_boundary(&l).unwrap();
        drop(l);

        let row = resumed_row(&cfg, &dir);
        let phases = row.seconds_rollout.0
            + row.seconds_trainer.0
            + row.seconds_store.0
            + row.seconds_update.0
            + row.seconds_eval.0;
        assert_eq!((row.seconds_update.0, row.seconds_rollout.0), (5.0, 0.5));
        assert!(row.epoch_seconds.0 >= 6.0, "{}", row.epoch_seconds.0);
        assert!(
            row.epoch_seconds.0 >= phases,
            "{} < {phases}",
            row.epoch_seconds.0
        );
        // This process's part since the resume is well under a minute.
        assert!(row.epoch_seconds.0 < 60.0, "{}", row.epoch_seconds.0);
        let rate = 12.0 / row.epoch_seconds.0;
        assert!((row.episodes_per_s.0 - rate).abs() < 1e-5, "{row:?}");
        assert!((row.updates_per_s.0 - 10.0).abs() < 1e-9);

        // Stopped again right away, at the same boundary: the epoch's seconds carry over again.
        let mut l = Learner::new(cfg.clone(), &dir).unwrap();
        l.epoch_start = Instant::now()
            .checked_sub(Duration::from_secs(2))
            .expect("the machine has been up 2 s");
        l.mark_boundary();
        crate::checkpoint::save_boundary(&l).unwrap();
        drop(l);
        let again = resumed_row(&cfg, &dir);
        // The 6 s saved by the first incarnation plus this one's 2 s (the resumed row above
        // also counted its own process's time since the resume, which is not saved).
        assert!(
            again.epoch_seconds.0 >= 8.0 && again.epoch_seconds.0 < 60.0,
            "{} then {}",
            row.epoch_seconds.0,
            again.epoch_seconds.0
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
