//! The learner's side of the run's checkpoint (docs/processes.md): `learner-<C>.bin` holds the
//! learner after C cycles — networks, targets, optimisers, replay, counters, RNG streams and
//! the running epoch's accumulators — through serde in a checked blob; `manifest.json`, written
//! last, names it. A kill at any instant leaves the previous manifest and the files it names.

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use imagine_common::config::{Architecture, Config};
use imagine_common::durable::write_atomic;
use imagine_common::exit::RoleError;
use imagine_common::run_dir::{Manifest, RunPaths};
use imagine_common::wire::{BlobKind, decode, encode};

use crate::ddpg::{Ddpg, DdpgState};
use crate::learner::{Counters, EpochStats, Learner};
use crate::replay::ReplayShard;

/// What `learner-<C>.bin` holds.
#[derive(Serialize, Deserialize)]
struct LearnerCheckpoint {
    counters: Counters,
    stats: EpochStats,
    ddpg: DdpgState,
    shards: Vec<ReplayShard>,
}

/// A learner restored from the run's checkpoint.
pub(crate) struct Restored {
    pub counters: Counters,
    pub stats: EpochStats,
    pub ddpg: Ddpg,
    pub shards: Vec<ReplayShard>,
}

/// Write the learner at the current cycle boundary (also the end of an epoch), then the
/// inference networks, then the manifest; older learner files go afterwards.
pub(crate) fn save(l: &Learner) -> Result<(), RoleError> {
    write(l, &l.c, &l.stats)
}

/// Write the learner at the last cycle boundary (a stop arrived before the next one; between
/// boundaries only the counters and the epoch accumulators change before a wait).
pub(crate) fn save_boundary(l: &Learner) -> Result<(), RoleError> {
    write(l, &l.boundary.counters, &l.boundary.stats)
}

fn write(l: &Learner, counters: &Counters, stats: &EpochStats) -> Result<(), RoleError> {
    let paths = &l.paths;
    std::fs::create_dir_all(paths.checkpoints())
        .map_err(|e| imagine_common::durable::WriteError::at(&paths.checkpoints(), e))?;
    let ck = CheckpointRef {
        counters,
        stats,
        ddpg: &l.ddpg.state().map_err(RoleError::crash)?,
        shards: &l.shards,
    };
    let file = paths.learner_checkpoint(counters.cycle);
    write_atomic(&file, &encode(BlobKind::Control, counters.cycle, &ck))?;
    imagine_common::fault::point("learner.checkpoint");
    // The inference networks in the `playground --checkpoint DIR` format, so a user can render
    // or evaluate the policy (modular policies only: that command builds the modular actor).
    if l.cfg.policy.arch == Architecture::Modular {
        let actor = l.ddpg.actor_bytes().map_err(RoleError::crash)?;
        write_atomic(&paths.network("actor"), &actor)?;
        let encoder =
            imagine_common::nets::to_bytes(l.scorer.net.encoder()).map_err(RoleError::crash)?;
        write_atomic(&paths.network("encoder"), &encoder)?;
        if let imagine_common::nets::RewardModel::Modular(n) = &l.scorer.net {
            let reward = imagine_common::nets::to_bytes(n).map_err(RoleError::crash)?;
            write_atomic(&paths.network("reward"), &reward)?;
        }
    }
    let manifest = Manifest {
        epoch: counters.epoch,
        cycle: counters.cycle,
        learner: file
            .file_name()
            .expect("a file")
            .to_string_lossy()
            .into_owned(),
    };
    manifest.write(paths)?;
    for old in paths.numbered("learner-") {
        if old != counters.cycle {
            let _ = std::fs::remove_file(paths.learner_checkpoint(old));
        }
    }
    // The encoded blob (≈ the replay's bytes, twice over while it is built) is gone.
    crate::trim_allocator();
    Ok(())
}

/// [`LearnerCheckpoint`], borrowed, for writing without copying the replay.
#[derive(Serialize)]
struct CheckpointRef<'a> {
    counters: &'a Counters,
    stats: &'a EpochStats,
    ddpg: &'a DdpgState,
    shards: &'a [ReplayShard],
}

/// The run's checkpoint, if it has one: the manifest's learner file, checked against the
/// manifest and the run's config. Anything that does not fit refuses the start with one line
/// naming the files.
pub(crate) fn load(
    paths: &RunPaths,
    cfg: &Config,
    device: Device,
) -> Result<Option<Restored>, RoleError> {
    let Some(m) = Manifest::read(paths).map_err(RoleError::Refused)? else {
        return Ok(None);
    };
    let file = paths.checkpoints().join(&m.learner);
    let bytes = std::fs::read(&file).map_err(|e| {
        RoleError::Refused(format!(
            "{}: {e} (named by {})",
            file.display(),
            paths.manifest().display()
        ))
    })?;
    let (_, ck): (u64, LearnerCheckpoint) = decode(BlobKind::Control, &bytes).map_err(|e| {
        RoleError::Refused(format!("{}: corrupted checkpoint: {e}", file.display()))
    })?;
    if (ck.counters.epoch, ck.counters.cycle) != (m.epoch, m.cycle) {
        return Err(RoleError::Refused(format!(
            "{} is epoch {} cycle {} but {} says epoch {} cycle {}: inconsistent checkpoint",
            file.display(),
            ck.counters.epoch,
            ck.counters.cycle,
            paths.manifest().display(),
            m.epoch,
            m.cycle
        )));
    }
    if ck.shards.len() != cfg.run.logical_workers
        || ck.counters.worker_rngs.len() != cfg.run.logical_workers
    {
        return Err(RoleError::Refused(format!(
            "{}: {} replay shards, the config has {} logical workers",
            file.display(),
            ck.shards.len(),
            cfg.run.logical_workers
        )));
    }
    let ddpg = Ddpg::from_state(&ck.ddpg, &cfg.policy, device)
        .map_err(|e| RoleError::Refused(format!("{}: {e}", file.display())))?;
    Ok(Some(Restored {
        counters: ck.counters,
        stats: ck.stats,
        ddpg,
        shards: ck.shards,
    }))
}
