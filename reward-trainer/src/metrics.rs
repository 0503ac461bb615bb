//! The reward-trainer's metrics files: one row per reward update in
//! `runs/<id>/metrics/reward.csv`, one row per goal and update in `reward_goals.csv`, and the
//! same scalars in a TensorBoard event file. Files are appended to (header only when new), so a
//! restarted process continues them.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use imagine_common::metrics::{GoalF1, append_csv, summarise};
use imagine_common::tensorboard::EventWriter;
use imagine_env::grammar::catalog;

/// Header of `reward.csv`.
pub const REWARD_HEADER: &str = "update,epoch,episodes,memory_states,f1_train,f1_test,f1_type1,\
f1_type2,f1_type3,f1_type4,f1_type5,epochs_trained,best_epoch,seconds";

/// Header of `reward_goals.csv`.
pub const REWARD_GOALS_HEADER: &str = "update,episodes,goal,split,type,f1,positives,negatives";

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

fn cell(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x:.6}")
    }
}

/// The CSV rows of one update: (reward.csv line, reward_goals.csv lines).
pub fn rows(row: &UpdateRow, per_goal: &[GoalF1]) -> (String, Vec<String>) {
    let s = summarise(per_goal);
    let mut main = vec![
        row.update.to_string(),
        row.epoch.to_string(),
        row.episodes.to_string(),
        row.memory_states.to_string(),
        cell(s.train),
        cell(s.test),
    ];
    main.extend(s.by_type.iter().map(|&x| cell(x)));
    main.extend([
        row.epochs_trained.to_string(),
        row.best_epoch.map_or(String::new(), |e| e.to_string()),
        cell(row.seconds),
    ]);
    let c = catalog();
    let goals = per_goal
        .iter()
        .map(|g| {
            format!(
                "{},{},{},{},{},{},{},{}",
                row.update,
                row.episodes,
                c.text(g.goal),
                c.split(g.goal).name(),
                c.test_type(g.goal).map_or(String::new(), |t| t.to_string()),
                cell(g.f1),
                g.positives,
                g.negatives
            )
        })
        .collect();
    (main.join(","), goals)
}

/// The open metrics files of the reward-trainer.
pub struct RewardMetrics {
    main: File,
    goals: File,
    tb: Option<EventWriter>,
}

impl RewardMetrics {
    /// Open (or continue) the files of the run in `run_dir`.
    pub fn open(run_dir: &Path) -> std::io::Result<RewardMetrics> {
        let dir = run_dir.join("metrics");
        std::fs::create_dir_all(&dir)?;
        let main = append_csv(&dir.join("reward.csv"), REWARD_HEADER)?;
        let goals = append_csv(&dir.join("reward_goals.csv"), REWARD_GOALS_HEADER)?;
        let tb = match EventWriter::create(
            &run_dir.join("tensorboard").join("reward-trainer"),
            "reward-trainer",
        ) {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("no TensorBoard events: {e}");
                None
            }
        };
        Ok(RewardMetrics { main, goals, tb })
    }

    /// Append one update's rows and scalars, and flush everything.
    pub fn record(&mut self, row: &UpdateRow, per_goal: &[GoalF1]) -> std::io::Result<()> {
        let (main, goals) = rows(row, per_goal);
        writeln!(self.main, "{main}")?;
        for g in goals {
            writeln!(self.goals, "{g}")?;
        }
        self.main.flush()?;
        self.goals.flush()?;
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
            tb.scalars(row.episodes as i64, &v)?;
            tb.flush()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_env::grammar::Split;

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
        assert_eq!(main.split(',').count(), REWARD_HEADER.split(',').count());
        assert_eq!(main, "3,4,3000,2400,0.500000,,,,,,,17,1,2.500000");
        assert_eq!(goals.len(), 2);
        assert_eq!(
            goals[0],
            format!("3,3000,{},train,,0.500000,2,8", c.text(train))
        );
        let t = c.test_type(test).unwrap();
        assert_eq!(goals[1], format!("3,3000,{},test,{t},,0,10", c.text(test)));
        for g in &goals {
            assert_eq!(g.split(',').count(), REWARD_GOALS_HEADER.split(',').count());
        }
    }
}
