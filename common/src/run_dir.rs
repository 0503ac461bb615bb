//! The layout of a run directory and the run-id rule: the contract's
//! ([`imagine_contract::layout`], [`imagine_contract::run_id`]), re-exported for the roles.

pub use imagine_contract::layout::*;
pub use imagine_contract::run_id::check_run_id;
