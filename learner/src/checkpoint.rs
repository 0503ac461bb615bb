//! The learner's side of the run's checkpoint (docs/processes.md): `learner-<C>.bin` holds the
//! learner after C cycles — networks, targets, optimisers, replay, counters, RNG streams and
//! the running epoch's accumulators — through serde in a checked blob; `manifest.json`, written
//! last, names it. A kill at any instant leaves the previous manifest and the files it names.
//!
//! The epoch's seconds up to the checkpointed boundary are the blob's last field, so the files
//! of builds before it (the same fields without it) still load: their epoch's earlier seconds
//! are taken as the sum of its phase accumulators, the part of it those columns count.

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use imagine_common::config::{Architecture, Config};
use imagine_common::durable::write_atomic;
use imagine_common::exit::RoleError;
use imagine_common::run_dir::{Manifest, RunPaths};
use imagine_common::wire::{BlobError, Checkpointed, LayoutSamples, decode_checkpoint};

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
    /// `stats.t_epoch`: the epoch's seconds up to this boundary, over incarnations.
    epoch_seconds: f64,
}

/// What `learner-<C>.bin` held before [`LearnerCheckpoint::epoch_seconds`] (bincode has no
/// defaults for missing fields, so the older layout is read as such).
#[derive(Serialize, Deserialize)]
struct LearnerCheckpointWithoutEpochSeconds {
    counters: Counters,
    stats: EpochStats,
    ddpg: DdpgState,
    shards: Vec<ReplayShard>,
}

impl Checkpointed for LearnerCheckpoint {
    const FORMAT_4_LAYOUT: Option<u32> = Some(0x6bc2_30fd);
    fn layout_samples(s: &mut LayoutSamples) {
        ReplayShard::layout_samples(s);
    }
}

impl Checkpointed for LearnerCheckpointWithoutEpochSeconds {
    const FORMAT_4_LAYOUT: Option<u32> = Some(0xdb50_396e);
    fn layout_samples(s: &mut LayoutSamples) {
        ReplayShard::layout_samples(s);
    }
}

impl From<LearnerCheckpointWithoutEpochSeconds> for LearnerCheckpoint {
    fn from(old: LearnerCheckpointWithoutEpochSeconds) -> LearnerCheckpoint {
        let s = &old.stats;
        // The untimed rest of the earlier part (publishing, bookkeeping) is not known: the
        // lower bound keeps epoch_seconds ≥ the phases it covers.
        let epoch_seconds = s.t_rollout + s.t_trainer + s.t_store + s.t_update;
        LearnerCheckpoint {
            counters: old.counters,
            stats: old.stats,
            ddpg: old.ddpg,
            shards: old.shards,
            epoch_seconds,
        }
    }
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
        epoch_seconds: stats.t_epoch,
    };
    let file = paths.learner_checkpoint(counters.cycle);
    let blob =
        imagine_common::wire::encode_checkpoint_as::<LearnerCheckpoint, _>(counters.cycle, &ck);
    write_atomic(&file, &blob)?;
    imagine_common::fault::point("learner.checkpoint");
    // The inference networks in the `playground --checkpoint DIR` format, so a user can render
    // or evaluate the policy (modular policies only: that command builds the modular actor).
    if l.cfg.policy.arch == Architecture::Modular {
        let actor = l.ddpg.actor_bytes().map_err(RoleError::crash)?;
        write_atomic(&paths.network("actor"), &actor)?;
        let encoder = imagine_common::nets::to_bytes(l.trainer.scorer.net.encoder())
            .map_err(RoleError::crash)?;
        write_atomic(&paths.network("encoder"), &encoder)?;
        if let imagine_common::nets::RewardModel::Modular(n) = &l.trainer.scorer.net {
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
    epoch_seconds: f64,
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
    let ck = decode_learner(&bytes).map_err(|e| {
        RoleError::Refused(format!(
            "{}: {}",
            file.display(),
            e.unloadable("checkpoint")
        ))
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
    let stats = EpochStats {
        t_epoch: ck.epoch_seconds,
        t_earlier: ck.epoch_seconds,
        ..ck.stats
    };
    Ok(Some(Restored {
        counters: ck.counters,
        stats,
        ddpg,
        shards: ck.shards,
    }))
}

/// A learner file of this build, or of a build before the epoch's seconds were saved.
fn decode_learner(bytes: &[u8]) -> Result<LearnerCheckpoint, BlobError> {
    match decode_checkpoint::<LearnerCheckpoint>(bytes) {
        Ok((_, ck)) => Ok(ck),
        // The checksum held, so the payload is what a build wrote: the older layout ends where
        // today's last field would begin.
        Err(e @ BlobError::Decode(_)) => {
            match decode_checkpoint::<LearnerCheckpointWithoutEpochSeconds>(bytes) {
                Ok((_, old)) => {
                    tracing::warn!(
                        "a learner checkpoint of an older build (no epoch seconds): the \
                         interrupted epoch's earlier seconds are taken as its phases' sum"
                    );
                    Ok(old.into())
                }
                Err(_) => Err(e),
            }
        }
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A learner file of the build before the epoch's seconds were saved still loads; the
    /// epoch's earlier seconds are its phases' sum. A file whose checksum fails is still refused.
    #[test]
    fn a_checkpoint_without_the_epoch_seconds_loads() {
        let dir = std::env::temp_dir().join(format!("imagine-old-ck-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = Config::default();
        let mut l = Learner::new(cfg.clone(), &dir).unwrap();
        l.c.cycle = 1;
        l.stats.t_update = 3.0;
        l.stats.t_rollout = 1.0;
        l.stats.t_store = 0.25;
        l.mark_boundary();
        save_boundary(&l).unwrap();
        let old = LearnerCheckpointWithoutEpochSeconds {
            counters: l.c.clone(),
            stats: l.stats.clone(),
            ddpg: l.ddpg.state().unwrap(),
            shards: l.shards.clone(),
        };
        let file = l.paths.learner_checkpoint(1);
        let mut bytes = imagine_common::wire::encode_legacy_checkpoint(1, &old);
        std::fs::write(&file, &bytes).unwrap();
        let device = l.ddpg.device().clone();
        let r = load(&l.paths, &cfg, device.clone())
            .unwrap()
            .expect("a checkpoint");
        assert_eq!((r.stats.t_epoch, r.stats.t_earlier), (4.25, 4.25));
        assert_eq!(r.counters.cycle, 1);

        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&file, &bytes).unwrap();
        let Err(RoleError::Refused(line)) = load(&l.paths, &cfg, device) else {
            panic!("a damaged file loaded")
        };
        assert!(line.contains("corrupted checkpoint"), "{line}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[cfg(test)]
mod layout_tests {
    use super::*;

    /// Every type a learner file holds is traced to a layout; the layouts of the two learner
    /// layouts differ, and a file of one is refused as the other with the layout error.
    #[test]
    fn the_learner_files_have_derived_layouts() {
        let now = LearnerCheckpoint::layout();
        let old = LearnerCheckpointWithoutEpochSeconds::layout();
        let shard = ReplayShard::layout();
        let ddpg = DdpgState::layout();
        eprintln!(
            "layouts: learner {now:08x}, without epoch seconds {old:08x}, shard {shard:08x}, \
             ddpg {ddpg:08x}"
        );
        assert_eq!(now, LearnerCheckpoint::layout(), "stable");
        let all = [now, old, shard, ddpg];
        for (i, a) in all.iter().enumerate() {
            assert!(!all[..i].contains(a), "two layouts alike: {all:08x?}");
        }
        let blob = imagine_common::wire::encode_checkpoint(3, &ReplayShard::new(2));
        let e = decode_checkpoint::<LearnerCheckpoint>(&blob)
            .err()
            .expect("refused");
        assert!(
            matches!(e, BlobError::Schema { found, expected, .. } if found == shard && expected == now),
            "{e}"
        );
        assert!(e.to_string().starts_with("checkpoint layout "), "{e}");
    }
}
