//! IMAGINE learner: the DDPG update (spec §7.1–7.3) over the MA or flat actor/critic.

pub mod ddpg;

pub use ddpg::{
    Arch, Batch, Ddpg, DdpgConfig, DdpgError, FlatArch, MaArch, PhaseTimes, UpdateOptions,
    UpdateStats,
};
