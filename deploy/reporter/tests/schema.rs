//! The columns this tool reads are the contract's rows (`imagine_contract::metrics`), the ones
//! the learner and the reward-trainer write: the tool has no list of its own, and the columns a
//! report cannot do without are among them.

use imagine_contract::metrics::{EpochRow, RewardRow, header_of};
use imagine_report::data::{EPOCH_REQUIRED, REWARD_REQUIRED, epoch_columns, reward_columns};

#[test]
fn epochs_csv_columns_are_the_learners() {
    assert_eq!(epoch_columns(), header_of::<EpochRow>().as_slice());
    for c in EPOCH_REQUIRED {
        assert!(epoch_columns().iter().any(|k| k == c), "{c}");
    }
}

#[test]
fn reward_csv_columns_are_the_reward_trainers() {
    assert_eq!(reward_columns(), header_of::<RewardRow>().as_slice());
    for c in REWARD_REQUIRED {
        assert!(reward_columns().iter().any(|k| k == c), "{c}");
    }
}
