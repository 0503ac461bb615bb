//! What a run records, defined once: the rows of `epochs.csv`, `reward.csv` and
//! `reward_goals.csv` (`rows`: one serde struct each, which gives the CSV header, the row and the
//! TensorBoard tags), appending and resuming those files (`files`), the TensorBoard writer
//! (`tensorboard`), and the F1 rule below.
//!
//! Reward-function F1 per goal on labelled states, and its means by split and generalisation
//! type: shared by the learner (zero-shot F1 on evaluation final states) and the reward-trainer
//! (F1 on its held-out states after each update), so both files use one definition.
//!
//! Rule: a goal's F1 is defined only when the goal has at least one positive state in the set
//! (otherwise precision and recall say nothing about it); with positives, F1 = 2·TP / (2·TP +
//! FP + FN), which is 0 when there is no true positive. Means are plain means over the goals
//! whose F1 is defined; NaN (an empty CSV cell) when there is none.

pub mod files;
pub mod tensorboard;

/// The rows of the metrics files: the contract's ([`imagine_contract::metrics`]).
pub mod rows {
    pub use imagine_contract::metrics::*;
}

pub use files::{CsvAppender, ResumeError, read_rows};
pub use rows::{EpochRow, MetricsRow, Real, RewardGoalRow, RewardRow, RowKey};

use imagine_env::grammar::{DescrId, Split, catalog};

/// Confusion counts and F1 of one goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalF1 {
    /// The goal (catalog id).
    pub goal: DescrId,
    /// F1, NaN when the goal has no positive state.
    pub f1: f64,
    /// States where the goal holds.
    pub positives: usize,
    /// States where it does not.
    pub negatives: usize,
}

/// F1 of each goal from goal-major labels and predictions: entry `g * n + i` is goal `goals[g]`
/// on state `i`, with `n = labels.len() / goals.len()`.
pub fn f1_by_goal(goals: &[DescrId], labels: &[bool], predictions: &[bool]) -> Vec<GoalF1> {
    assert_eq!(labels.len(), predictions.len());
    if goals.is_empty() {
        return Vec::new();
    }
    let n = labels.len() / goals.len();
    goals
        .iter()
        .enumerate()
        .map(|(g, &goal)| {
            let (mut tp, mut fp, mut fn_, mut pos) = (0usize, 0usize, 0usize, 0usize);
            for i in g * n..(g + 1) * n {
                match (labels[i], predictions[i]) {
                    (true, true) => tp += 1,
                    (false, true) => fp += 1,
                    (true, false) => fn_ += 1,
                    (false, false) => {}
                }
                pos += labels[i] as usize;
            }
            let f1 = if pos == 0 {
                f64::NAN
            } else {
                2.0 * tp as f64 / (2 * tp + fp + fn_) as f64
            };
            GoalF1 {
                goal,
                f1,
                positives: pos,
                negatives: n - pos,
            }
        })
        .collect()
}

/// Goal-major labels: whether `goals[g]` is among the descriptions of state `i`.
pub fn labels_from_descriptions(goals: &[DescrId], descriptions: &[Vec<DescrId>]) -> Vec<bool> {
    let mut out = Vec::with_capacity(goals.len() * descriptions.len());
    for g in goals {
        out.extend(descriptions.iter().map(|d| d.contains(g)));
    }
    out
}

/// Mean F1 by split and by test type (NaN where no goal of the group has positives).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F1Summary {
    /// Over train goals.
    pub train: f64,
    /// Over test goals.
    pub test: f64,
    /// Over the test goals of type 1 … 5.
    pub by_type: [f64; 5],
}

pub use imagine_env::evaluation::mean;

/// Means of the defined per-goal F1s, by catalog split and test type.
pub fn summarise(per_goal: &[GoalF1]) -> F1Summary {
    let c = catalog();
    let defined = || per_goal.iter().filter(|g| !g.f1.is_nan());
    let of_split = |s: Split| mean(defined().filter(|g| c.split(g.goal) == s).map(|g| g.f1));
    let mut by_type = [f64::NAN; 5];
    for (t, out) in by_type.iter_mut().enumerate() {
        *out = mean(
            defined()
                .filter(|g| c.test_type(g.goal) == Some(t as u8 + 1))
                .map(|g| g.f1),
        );
    }
    F1Summary {
        train: of_split(Split::Train),
        test: of_split(Split::Test),
        by_type,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f1_by_hand_with_the_positives_rule() {
        let c = catalog();
        let train: Vec<DescrId> = c.ids(Split::Train).take(2).collect();
        let test: Vec<DescrId> = c.ids(Split::Test).collect();
        let t1 = *test.iter().find(|&&g| c.test_type(g) == Some(1)).unwrap();
        let t3 = *test.iter().find(|&&g| c.test_type(g) == Some(3)).unwrap();
        let goals = [train[0], train[1], t1, t3];
        // 4 states. train[0]: labels 1100, preds 1010 → TP 1, FP 1, FN 1 → F1 0.5.
        // train[1]: no positive → undefined even with a false positive.
        // t1: labels 0001, preds 0001 → 1.0. t3: labels 0110, preds 0000 → 0.
        let labels = [
            [true, true, false, false],
            [false; 4],
            [false, false, false, true],
            [false, true, true, false],
        ]
        .concat();
        let preds = [
            [true, false, true, false],
            [false, true, false, false],
            [false, false, false, true],
            [false; 4],
        ]
        .concat();
        let per = f1_by_goal(&goals, &labels, &preds);
        assert_eq!(per[0].f1, 0.5);
        assert_eq!((per[0].positives, per[0].negatives), (2, 2));
        assert!(per[1].f1.is_nan());
        assert_eq!((per[1].positives, per[1].negatives), (0, 4));
        assert_eq!(per[2].f1, 1.0);
        assert_eq!(per[3].f1, 0.0);
        let s = summarise(&per);
        assert_eq!(s.train, 0.5, "the goal without positives is left out");
        assert_eq!(s.test, 0.5);
        assert_eq!(s.by_type[0], 1.0);
        assert_eq!(s.by_type[2], 0.0);
        assert!(s.by_type[1].is_nan() && s.by_type[3].is_nan() && s.by_type[4].is_nan());
    }

    #[test]
    fn labels_come_from_descriptions() {
        let (a, b) = (DescrId(3), DescrId(7));
        let d = vec![vec![a], vec![a, b], vec![]];
        assert_eq!(
            labels_from_descriptions(&[a, b], &d),
            vec![true, true, false, false, true, false]
        );
        assert!(summarise(&[]).test.is_nan());
    }
}
