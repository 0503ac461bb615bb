//! The reward-trainer's metrics files: one row per reward update in
//! `runs/<id>/metrics/reward.csv`, one row per goal and update in `reward_goals.csv`, and the
//! same scalars in a TensorBoard event file. Files are appended to (header only when new), so a
//! restarted process continues them, after checking that they hold exactly the updates its
//! checkpoint covers (`imagine_common::metrics::files`).

use imagine_common::exit::RoleError;
use imagine_common::metrics::tensorboard::EventWriter;
use imagine_common::metrics::{
    CsvAppender, GoalF1, Real, RewardGoalRow, RewardRow, RowKey, summarise,
};
use imagine_common::run_dir::RunPaths;
use imagine_env::grammar::{DescrId, Split, catalog};

/// The goals each update reports in `reward_goals.csv`, in file order: the train goals, then
/// the test goals.
pub fn reported_goals() -> Vec<DescrId> {
    let c = catalog();
    c.ids(Split::Train).chain(c.ids(Split::Test)).collect()
}

/// What one update reports besides the per-goal F1.
#[derive(Clone, Debug)]
pub struct UpdateRow {
    /// Updates done so far, this one included (1-based).
    pub update: u64,
    /// Epoch after which it ran.
    pub epoch: u64,
    /// Episodes generated so far in the run.
    pub episodes: u64,
    /// States in the reward memory.
    pub memory_states: usize,
    /// Training epochs run.
    pub epochs_trained: usize,
    /// Epoch whose parameters were kept (0-based).
    pub best_epoch: Option<usize>,
    /// Seconds the update took (F1 measurement excluded).
    pub seconds: f64,
}

/// The rows of one update: (reward.csv row, reward_goals.csv rows).
pub fn rows(row: &UpdateRow, per_goal: &[GoalF1]) -> (RewardRow, Vec<RewardGoalRow>) {
    let s = summarise(per_goal);
    let main = RewardRow {
        update: row.update,
        epoch: row.epoch,
        episodes: row.episodes,
        memory_states: row.memory_states as u64,
        f1_train: Real(s.train),
        f1_test: Real(s.test),
        f1_type1: Real(s.by_type[0]),
        f1_type2: Real(s.by_type[1]),
        f1_type3: Real(s.by_type[2]),
        f1_type4: Real(s.by_type[3]),
        f1_type5: Real(s.by_type[4]),
        epochs_trained: row.epochs_trained as u64,
        best_epoch: row.best_epoch.map(|e| e as u64),
        seconds: Real(row.seconds),
    };
    let c = catalog();
    let goals = per_goal
        .iter()
        .map(|g| RewardGoalRow {
            update: row.update,
            episodes: row.episodes,
            goal: c.text(g.goal).to_string(),
            split: c.split(g.goal).name().to_string(),
            ty: c.test_type(g.goal),
            f1: Real(g.f1),
            positives: g.positives as u64,
            negatives: g.negatives as u64,
        })
        .collect();
    (main, goals)
}

/// The open metrics files of the reward-trainer.
pub struct RewardMetrics {
    main: CsvAppender<RewardRow>,
    goals: CsvAppender<RewardGoalRow>,
    tb: Option<EventWriter>,
}

impl RewardMetrics {
    /// Open (or continue) the files of the run: they must hold the rows of updates
    /// 1…`next_update` − 1 (every reported goal of each in `reward_goals.csv`), else the start
    /// is refused naming the file and the first bad row; rows of updates from `next_update` on
    /// and TensorBoard points after episode `last_step` were written after the checkpoint the
    /// trainer resumes from, and are dropped first (they are written again).
    pub fn open(
        paths: &RunPaths,
        next_update: u64,
        last_step: i64,
    ) -> Result<RewardMetrics, RoleError> {
        let main = paths.metrics_of::<RewardRow>();
        let goals = paths.metrics_of::<RewardGoalRow>();
        let dir = main.parent().expect("metrics dir");
        std::fs::create_dir_all(dir)
            .map_err(|e| imagine_common::durable::WriteError::at(dir, e))?;
        let updates: Vec<RowKey> = (1..next_update).map(RowKey::update).collect();
        let (main, _) = CsvAppender::resume(&main, &updates)?;
        let c = catalog();
        let reported = reported_goals();
        let update_goals: Vec<RowKey> = (1..next_update)
            .flat_map(|u| reported.iter().map(move |&g| RowKey::goal(u, c.text(g))))
            .collect();
        let (goals, _) = CsvAppender::resume(&goals, &update_goals)?;
        let trainer = imagine_common::contract::roles::Role::Trainer;
        let tb = EventWriter::resume_until(&paths.tensorboard(trainer), trainer.name(), last_step);
        Ok(RewardMetrics { main, goals, tb })
    }

    /// Append one update's rows and scalars, and flush everything.
    pub fn record(&mut self, row: &UpdateRow, per_goal: &[GoalF1]) -> Result<(), RoleError> {
        let (main, goals) = rows(row, per_goal);
        self.main.append(&main)?;
        for g in &goals {
            self.goals.append(g)?;
        }
        if let Some(tb) = &mut self.tb {
            let s = summarise(per_goal);
            let mut v = vec![
                ("reward/f1_train", s.train),
                ("reward/f1_test", s.test),
                ("reward/update", row.update as f64),
                ("reward/memory_states", row.memory_states as f64),
                ("reward/epochs_trained", row.epochs_trained as f64),
                (
                    "reward/best_epoch",
                    row.best_epoch.map_or(f64::NAN, |e| e as f64),
                ),
                ("reward/seconds", row.seconds),
            ];
            let names = [
                "reward/f1_type1",
                "reward/f1_type2",
                "reward/f1_type3",
                "reward/f1_type4",
                "reward/f1_type5",
            ];
            v.extend(names.iter().copied().zip(s.by_type));
            if let Err(e) = tb.scalars(row.episodes as i64, &v).and_then(|_| tb.flush()) {
                tracing::warn!("TensorBoard events not written: {e}");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row as the CSV file holds it.
    fn csv_line<R: serde::Serialize>(r: &R) -> String {
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(Vec::new());
        w.serialize(r).unwrap();
        String::from_utf8(w.into_inner().unwrap())
            .unwrap()
            .trim_end()
            .to_string()
    }

    #[test]
    fn rows_follow_the_headers() {
        let c = catalog();
        let train = c.ids(Split::Train).next().unwrap();
        let test = c.ids(Split::Test).next().unwrap();
        let per = [
            GoalF1 {
                goal: train,
                f1: 0.5,
                positives: 2,
                negatives: 8,
            },
            GoalF1 {
                goal: test,
                f1: f64::NAN,
                positives: 0,
                negatives: 10,
            },
        ];
        let row = UpdateRow {
            update: 3,
            epoch: 4,
            episodes: 3000,
            memory_states: 2400,
            epochs_trained: 17,
            best_epoch: Some(1),
            seconds: 2.5,
        };
        let (main, goals) = rows(&row, &per);
        assert_eq!(
            csv_line(&main),
            "3,4,3000,2400,0.500000,,,,,,,17,1,2.500000"
        );
        assert_eq!(goals.len(), 2);
        assert_eq!(
            csv_line(&goals[0]),
            format!("3,3000,{},train,,0.500000,2,8", c.text(train))
        );
        let t = c.test_type(test).unwrap();
        assert_eq!(
            csv_line(&goals[1]),
            format!("3,3000,{},test,{t},,0,10", c.text(test))
        );
    }
}
