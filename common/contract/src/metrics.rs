//! The rows of the metrics files, one serde struct each: the field order is the CSV column
//! order, the field names are the CSV header (docs/metrics.md's table is checked against them
//! by a test), [`MetricsRow::FILE`] is the file under `metrics/`, and [`EpochRow::scalars`] gives
//! the TensorBoard points ([`tag_of`]). Tools read columns by name ([`header_of`]).
//!
//! Cells: integers as integers; reals ([`Real`]) with 6 decimals, and an empty cell for "not
//! measured this time" (NaN: no test evaluation this epoch, nothing imagined, …), which
//! TensorBoard simply does not get.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A real-valued cell: 6 decimals; NaN (not measured) is an empty cell.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Real(pub f64);

impl Serialize for Real {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_nan() {
            s.serialize_str("")
        } else {
            s.serialize_str(&format!("{:.6}", self.0))
        }
    }
}

impl<'de> Deserialize<'de> for Real {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Real, D::Error> {
        let text = String::deserialize(d)?;
        if text.is_empty() {
            return Ok(Real(f64::NAN));
        }
        text.parse()
            .map(Real)
            .map_err(|_| serde::de::Error::custom(format!("{text:?} is not a number")))
    }
}

impl From<f64> for Real {
    fn from(x: f64) -> Real {
        Real(x)
    }
}

/// One row of `metrics/epochs.csv` (the learner, once per epoch). Columns after
/// `epoch_seconds` were appended later; the order never changes for existing columns.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    /// 0-based epoch.
    pub epoch: u64,
    /// Episodes since the start of the run.
    pub episodes: u64,
    /// Cycles since the start of the run.
    pub cycles: u64,
    /// DDPG updates since the start of the run.
    pub updates: u64,
    /// Mean over the 191 train goals of the per-goal success rate.
    pub sr_train: Real,
    /// The same over the 64 test goals (test-evaluation epochs).
    pub sr_test: Real,
    /// Test goals of generalisation type 1.
    pub sr_test_type1: Real,
    /// Type 2.
    pub sr_test_type2: Real,
    /// Type 3.
    pub sr_test_type3: Real,
    /// Type 4.
    pub sr_test_type4: Real,
    /// Type 5.
    pub sr_test_type5: Real,
    /// I2C over the epoch's episodes, train interactions.
    pub i2c_train: u64,
    /// Test interactions.
    pub i2c_test: u64,
    /// Extra interactions.
    pub i2c_extra: u64,
    /// `sr_train` over the Go goals.
    pub sr_train_go: Real,
    /// Over the Grasp goals.
    pub sr_train_grasp: Real,
    /// Over the Grow goals.
    pub sr_train_grow: Real,
    /// Goals the social partner described.
    pub known_goals: u64,
    /// Imagined goals.
    pub imagined_goals: u64,
    /// Imagined goals that are test goals.
    pub imagined_in_test: u64,
    /// Held-out F1 of the latest reward update (−1 before the first).
    pub reward_f1: Real,
    /// Reward updates so far.
    pub reward_updates: u64,
    /// Mean critic loss per update.
    pub critic_loss: Real,
    /// Mean actor loss per update.
    pub actor_loss: Real,
    /// Mean Q per update.
    pub mean_q: Real,
    /// Mean fraction of relabelled positives per update.
    pub pos_rew_ratio: Real,
    /// Epoch episodes / epoch seconds.
    pub episodes_per_s: Real,
    /// Updates / update seconds.
    pub updates_per_s: Real,
    /// Largest policy lag of the epoch's episodes.
    pub policy_lag: u64,
    /// Seconds running and waiting for rollouts.
    pub seconds_rollout: Real,
    /// Seconds waiting for the reward-trainer.
    pub seconds_trainer: Real,
    /// Seconds storing episodes.
    pub seconds_store: Real,
    /// Seconds of updates (hindsight included).
    pub seconds_update: Real,
    /// Seconds of hindsight scoring and relabelling.
    pub seconds_hindsight: Real,
    /// Seconds of evaluation.
    pub seconds_eval: Real,
    /// Seconds of the whole epoch.
    pub epoch_seconds: Real,
    /// Learner wall time up to this row, summed over incarnations.
    pub wall_seconds: Real,
    /// 1 if imagination is active this epoch.
    pub imagination_active: u64,
    /// Known goals that are train goals.
    pub known_train: u64,
    /// Known goals that are test goals.
    pub known_test: u64,
    /// Other known goals.
    pub known_other: u64,
    /// Imagined train goals.
    pub imagined_train: u64,
    /// Imagined test goals.
    pub imagined_test: u64,
    /// Other imagined goals.
    pub imagined_other: u64,
    /// Coverage of the imagined goals.
    pub imagined_coverage: Real,
    /// Precision of the imagined goals.
    pub imagined_precision: Real,
    /// Zero-shot reward F1 on the test goals.
    pub reward_f1_zs_test: Real,
    /// By type 1.
    pub reward_f1_zs_type1: Real,
    /// Type 2.
    pub reward_f1_zs_type2: Real,
    /// Type 3.
    pub reward_f1_zs_type3: Real,
    /// Type 4.
    pub reward_f1_zs_type4: Real,
    /// Type 5.
    pub reward_f1_zs_type5: Real,
    /// Adaptation: water touching the target plant.
    pub adapt_water: Real,
    /// Adaptation: food touching the target plant.
    pub adapt_food: Real,
    /// Mean policy lag of the epoch's episodes.
    pub policy_lag_mean: Real,
    /// Free-running: received episodes skipped so far.
    pub episodes_skipped: u64,
    /// The learner's peak resident memory.
    pub learner_peak_rss_mib: Real,
}

/// The column names of a row type, in file order.
pub fn header_of<R: Serialize + Default>() -> Vec<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(R::default()).expect("rows serialise");
    let bytes = w.into_inner().expect("in memory");
    let text = String::from_utf8(bytes).expect("utf-8");
    text.lines()
        .next()
        .unwrap_or("")
        .split(',')
        .map(String::from)
        .collect()
}

impl EpochRow {
    /// The TensorBoard points of this row: (tag, value) for every column that has a tag and a
    /// value (the step, `episodes`, is not a point).
    pub fn scalars(&self) -> Vec<(String, f64)> {
        let serde_json::Value::Object(m) = serde_json::to_value(self).expect("rows serialise")
        else {
            unreachable!("a struct serialises to an object")
        };
        let mut out: Vec<(String, f64)> = m
            .iter()
            .filter_map(|(k, v)| {
                let x = match v {
                    serde_json::Value::Number(n) => n.as_f64()?,
                    serde_json::Value::String(s) => s.parse().ok()?,
                    _ => return None,
                };
                Some((tag_of(k)?, x))
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }
}

/// The TensorBoard tag of an `epochs.csv` column (`None` for the step itself, `episodes`).
pub fn tag_of(column: &str) -> Option<String> {
    let fixed = match column {
        "episodes" => return None,
        "epoch" => "progress/epoch",
        "cycles" => "progress/cycles",
        "updates" => "progress/updates",
        "known_goals" => "goals/known",
        "imagined_goals" => "goals/imagined",
        "imagined_in_test" => "goals/imagined_in_test",
        "imagination_active" => "goals/imagination_active",
        "reward_f1" => "reward/f1_heldout",
        "reward_updates" => "reward/updates",
        "critic_loss" => "loss/critic",
        "actor_loss" => "loss/actor",
        "mean_q" => "q/mean",
        "pos_rew_ratio" => "replay/pos_rew_ratio",
        "episodes_per_s" => "speed/episodes_per_s",
        "updates_per_s" => "speed/updates_per_s",
        "policy_lag" => "policy/lag_max",
        "policy_lag_mean" => "policy/lag_mean",
        "episodes_skipped" => "speed/episodes_skipped",
        "learner_peak_rss_mib" => "speed/learner_peak_rss_mib",
        "epoch_seconds" => "time/epoch_seconds",
        "wall_seconds" => "time/wall_seconds",
        "adapt_water" => "adaptation/water",
        "adapt_food" => "adaptation/food",
        _ => "",
    };
    if !fixed.is_empty() {
        return Some(fixed.to_string());
    }
    let mapped = if let Some(r) = column.strip_prefix("sr_") {
        format!("success/{r}")
    } else if let Some(r) = column.strip_prefix("i2c_") {
        format!("i2c/{r}")
    } else if let Some(r) = column.strip_prefix("seconds_") {
        format!("time/{r}")
    } else if let Some(r) = column.strip_prefix("reward_") {
        format!("reward/{r}")
    } else if column.starts_with("known_") || column.starts_with("imagined_") {
        format!("goals/{column}")
    } else {
        format!("other/{column}")
    };
    Some(mapped)
}

/// One row of `metrics/reward.csv` (the reward-trainer, once per reward update).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardRow {
    /// Updates done so far, this one included (1-based).
    pub update: u64,
    /// Epoch after which it ran.
    pub epoch: u64,
    /// Episodes generated so far in the run.
    pub episodes: u64,
    /// States in the reward memory.
    pub memory_states: u64,
    /// Held-out F1 over the train goals with positives.
    pub f1_train: Real,
    /// Over the test goals with positives.
    pub f1_test: Real,
    /// Test goals of type 1.
    pub f1_type1: Real,
    /// Type 2.
    pub f1_type2: Real,
    /// Type 3.
    pub f1_type3: Real,
    /// Type 4.
    pub f1_type4: Real,
    /// Type 5.
    pub f1_type5: Real,
    /// Training epochs run.
    pub epochs_trained: u64,
    /// Epoch whose parameters were kept (0-based; empty if none improved).
    pub best_epoch: Option<u64>,
    /// Seconds the update took (F1 measurement excluded).
    pub seconds: Real,
}

/// One row of `metrics/reward_goals.csv` (per goal and reward update).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardGoalRow {
    /// The update (as in `reward.csv`).
    pub update: u64,
    /// Episodes generated so far in the run.
    pub episodes: u64,
    /// The goal sentence.
    pub goal: String,
    /// `train` or `test`.
    pub split: String,
    /// Generalisation type 1–5 of a test goal; empty for train goals.
    #[serde(rename = "type")]
    pub ty: Option<u8>,
    /// Held-out F1 (empty without positives).
    pub f1: Real,
    /// Held-out states where the goal holds.
    pub positives: u64,
    /// Held-out states where it does not.
    pub negatives: u64,
}

/// What identifies a row of a metrics file on resume: its counter (the epoch of an
/// `epochs.csv` row, the update of a reward row) and, in `reward_goals.csv`, its goal. Shown as
/// a refusal names it: `epoch 3`, `update 2`, `update 2 goal "Go left"`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowKey {
    /// The counter column (`epoch` or `update`).
    pub column: &'static str,
    /// Its value.
    pub counter: u64,
    /// The goal of a `reward_goals.csv` row.
    pub goal: Option<String>,
}

impl RowKey {
    /// An `epochs.csv` row.
    pub fn epoch(epoch: u64) -> RowKey {
        RowKey {
            column: "epoch",
            counter: epoch,
            goal: None,
        }
    }

    /// A `reward.csv` row.
    pub fn update(update: u64) -> RowKey {
        RowKey {
            column: "update",
            counter: update,
            goal: None,
        }
    }

    /// A `reward_goals.csv` row.
    pub fn goal(update: u64, goal: &str) -> RowKey {
        RowKey {
            goal: Some(goal.to_string()),
            ..RowKey::update(update)
        }
    }
}

impl std::fmt::Display for RowKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}", self.column, self.counter)?;
        match &self.goal {
            Some(g) => write!(f, " goal {g:?}"),
            None => Ok(()),
        }
    }
}

/// A row type of a metrics file: its header comes from the serde struct, its [`RowKey`] is what
/// a resumed process checks against its checkpoint.
pub trait MetricsRow: Serialize + serde::de::DeserializeOwned + Default {
    /// Its file's name under `metrics/`.
    const FILE: &'static str;

    /// The row's identity in its file.
    fn key(&self) -> RowKey;
}

impl MetricsRow for EpochRow {
    const FILE: &'static str = "epochs.csv";

    fn key(&self) -> RowKey {
        RowKey::epoch(self.epoch)
    }
}

impl MetricsRow for RewardRow {
    const FILE: &'static str = "reward.csv";

    fn key(&self) -> RowKey {
        RowKey::update(self.update)
    }
}

impl MetricsRow for RewardGoalRow {
    const FILE: &'static str = "reward_goals.csv";

    fn key(&self) -> RowKey {
        RowKey::goal(self.update, &self.goal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_come_from_the_structs_and_cells_keep_their_format() {
        let h = header_of::<EpochRow>();
        assert_eq!(h.len(), 57);
        assert_eq!(&h[..4], ["epoch", "episodes", "cycles", "updates"]);
        assert_eq!(h.last().unwrap(), "learner_peak_rss_mib");
        assert_eq!(header_of::<RewardGoalRow>()[4], "type");
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(Vec::new());
        let row = EpochRow {
            epoch: 3,
            sr_train: Real(0.25),
            sr_test: Real(f64::NAN),
            reward_f1: Real(-1.0),
            ..Default::default()
        };
        w.serialize(&row).unwrap();
        let line = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert!(line.starts_with("3,0,0,0,0.250000,,"), "{line}");
        let back: EpochRow = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(line.as_bytes())
            .deserialize()
            .next()
            .unwrap()
            .unwrap();
        assert_eq!(back.sr_train, Real(0.25));
        assert!(back.sr_test.0.is_nan());
        let tags = row.scalars();
        assert!(tags.iter().any(|(t, v)| t == "success/train" && *v == 0.25));
        assert!(
            !tags.iter().any(|(t, _)| t == "success/test"),
            "NaN gives no point"
        );
        assert_eq!(tag_of("episodes"), None, "the step is not a point");
    }

    #[test]
    fn every_column_has_a_distinct_tag() {
        let cols = header_of::<EpochRow>();
        let tags: Vec<String> = cols.iter().filter_map(|c| tag_of(c)).collect();
        assert_eq!(tags.len(), cols.len() - 1, "all but `episodes`");
        let mut uniq = tags.clone();
        uniq.sort();
        uniq.dedup();
        assert_eq!(uniq.len(), tags.len());
        assert!(tags.iter().all(|t| !t.starts_with("other/")), "{tags:?}");
        assert_eq!(tag_of("sr_test_type3").unwrap(), "success/test_type3");
        assert_eq!(tag_of("reward_f1_zs_type2").unwrap(), "reward/f1_zs_type2");
        assert_eq!(tag_of("seconds_rollout").unwrap(), "time/rollout");
    }
}
