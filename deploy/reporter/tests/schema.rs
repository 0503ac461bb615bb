//! The columns the report tool reads are exactly the ones the roles write: the serde rows of
//! `imagine_common::metrics` give the headers, and this tool keeps its own light list (it does
//! not link burn), so a column added on one side only fails here.

use imagine_common::metrics::rows::header_of;
use imagine_common::metrics::{EpochRow, RewardRow};
use imagine_report::data::{EPOCH_COLUMNS, REWARD_COLUMNS};

#[test]
fn epochs_csv_columns_agree_with_the_learner() {
    assert_eq!(EPOCH_COLUMNS, header_of::<EpochRow>().as_slice());
}

#[test]
fn reward_csv_columns_agree_with_the_reward_trainer() {
    assert_eq!(REWARD_COLUMNS, header_of::<RewardRow>().as_slice());
}
