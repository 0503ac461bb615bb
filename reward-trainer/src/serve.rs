//! The reward-trainer process of a run: it ingests every cycle's episodes (lock-step: in slot
//! order once all of them arrived; free-running: in arrival order, 12 at a time), lets the
//! social partner give feedback, keeps the known goals and the reward memory, runs goal
//! imagination from its onset, retrains the reward function at the end of every second epoch,
//! and publishes the goal book, the reward model and its status (`state.rs` does the work).
//!
//! Main loop: wait for the next complete cycle (or the learner's stop order) → ingest it →
//! journal it → at an epoch's end checkpoint → publish → repeat.

use std::collections::BTreeMap;
use std::path::Path;

use burn::prelude::Device;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;

use imagine_common::config::{Config, Deadlines, Schedule};
use imagine_common::contract::roles::Role;
use imagine_common::exit::RoleError;
use imagine_common::ipc::{
    BlobPublisher, BlobService, BlobSubscriber, EpisodeSubscriber, Ipc, IpcError, WaitError, Wake,
    Woken, wake,
};
use imagine_common::run_dir::RunPaths;
use imagine_common::wire::{BlobKind, EpisodeCheck, Order, decode, encode};

use crate::state::{Final, Trainer};

/// Every port the reward-trainer uses (and its node, dropped last).
struct Ports {
    episodes: EpisodeSubscriber,
    orders: BlobSubscriber,
    book: BlobPublisher,
    model: BlobPublisher,
    status: BlobPublisher,
    wake_learner: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    ipc: Ipc,
}

/// What the main loop waits for.
enum Next {
    /// A complete cycle's episodes (slot order in lock-step, arrival order free-running).
    Cycle(Vec<Final>),
    /// Free-running: a background reward update finished.
    Adopted,
    /// The learner finished the run.
    Stop,
}

/// Run the reward-trainer process until the learner's stop order (exit 0) or a signal;
/// `launch` is the launcher's token of this launch (`--launch`).
pub fn serve(cfg: Config, run_id: &str, run_dir: &Path, launch: u64) -> Result<(), RoleError> {
    let paths = RunPaths::new(run_dir);
    let deadline = Deadlines::of(&cfg).between_cycles;
    let per_epoch = cfg.run.cycles_per_epoch;
    let mut inbox = Inbox::new(cfg.run.schedule, cfg.run.episodes_per_cycle());
    let (mut t, mut next, ports) = start(cfg, run_id, &paths, launch)?;
    loop {
        // A background update adopted during the wait changes the version too.
        let before = t.reward_version;
        let what = format!("the episodes of cycle {next}");
        let got = ports
            .ipc
            .wait_for(&ports.listener, &what, deadline, |woken| {
                ports.greet(woken);
                if ports.stop_ordered() {
                    return Ok(Some(Next::Stop));
                }
                inbox.take(&ports.episodes, next)?;
                // (Only free-running ever has a reward update in the background.)
                if t.poll_background()
                    .map_err(|e| WaitError::Other(e.to_string()))?
                {
                    return Ok(Some(Next::Adopted));
                }
                Ok(inbox.cycle(next).map(Next::Cycle))
            })?;
        match got {
            Next::Stop => break,
            Next::Adopted => {
                t.save_checkpoint(&paths, (next / per_epoch).saturating_sub(1), next)?
            }
            Next::Cycle(episodes) => {
                t.ingest(next, &episodes)?;
                // Lock-step resumes to the learner's checkpoint, so it journals every cycle
                // after its own; free-running resumes from its own newest checkpoint.
                if inbox.journals() {
                    t.journal(&paths, next, &episodes)?;
                    imagine_common::fault::point("trainer.journal");
                }
                if next % per_epoch == per_epoch - 1 {
                    // Report the cycle first: the learner runs its updates with the old reward
                    // function while this one trains, as in the authors' order.
                    ports.publish(&t, false)?;
                    t.finish_epoch(next / per_epoch)?;
                    // Free-running: not while an update runs in the background (the optimiser
                    // state is with it).
                    if t.background.is_none() {
                        t.save_checkpoint(&paths, next / per_epoch, next + 1)?;
                    }
                }
                next += 1;
            }
        }
        ports.publish(&t, t.reward_version != before)?;
    }
    tracing::info!(cycles = next, "reward-trainer stopped: the run is finished");
    Ok(())
}

/// The plain device of `reward.device`; a device this build cannot open (its feature is not
/// compiled in, or it is absent) refuses the start with one line.
pub fn reward_device(cfg: &Config) -> Result<Device, RoleError> {
    let spec = cfg.reward.device_spec().map_err(RoleError::Refused)?;
    let device = spec.open("reward.device").map_err(RoleError::Refused)?;
    if spec != imagine_common::compute::DeviceSpec::Cpu {
        tracing::info!(device = %spec, "reward-trainer trains on {device:?}");
    }
    Ok(device)
}

/// Resume the trainer from the run's checkpoint (lock-step: to the learner's; free-running:
/// its newest), then open the ports and publish the model, book and status.
fn start(
    cfg: Config,
    run_id: &str,
    paths: &RunPaths,
    launch: u64,
) -> Result<(Trainer, u64, Ports), RoleError> {
    let free = cfg.run.schedule == Schedule::FreeRunning;
    let device = reward_device(&cfg)?;
    let mut t = Trainer::new(cfg, device.autodiff())?;
    let next = if free {
        t.resume_free(paths)?
    } else {
        t.resume_lock_step(paths)?
    };
    let ports = Ports::open(Ipc::open(
        run_id,
        paths.root(),
        Role::Trainer.name(),
        launch,
    )?)?;
    ports.publish(&t, true)?;
    tracing::info!(
        run = run_id,
        free,
        next_cycle = next,
        "reward-trainer started"
    );
    Ok((t, next, ports))
}

impl Ports {
    fn open(ipc: Ipc) -> Result<Ports, IpcError> {
        Ok(Ports {
            episodes: ipc.episode_subscriber()?,
            orders: ipc.blob_subscriber(BlobService::Orders)?,
            book: ipc.blob_publisher(BlobService::GoalBook)?,
            model: ipc.blob_publisher(BlobService::RewardModel)?,
            status: ipc.blob_publisher(BlobService::TrainerStatus)?,
            wake_learner: ipc.notifier(Wake::Learner)?,
            listener: ipc.listener(Wake::RewardTrainer)?,
            ipc,
        })
    }

    /// Deliver the parameter services' history to subscribers that joined (a restarted
    /// learner), and wake the learner when it announced itself so it reads them.
    fn greet(&self, woken: Woken) {
        self.book.update_connections();
        self.model.update_connections();
        self.status.update_connections();
        if woken.hello {
            wake(&self.wake_learner);
        }
    }

    /// Whether the learner sent its stop order (the run is finished).
    fn stop_ordered(&self) -> bool {
        let mut stop = false;
        let _ = self.orders.drain(|b| {
            stop |= matches!(
                decode::<Order>(BlobKind::CycleOrder, b),
                Ok((_, Order::Stop))
            );
        });
        stop
    }

    /// Publish the goal book and the status (and the model when it changed), then wake the
    /// learner.
    fn publish(&self, t: &Trainer, model_too: bool) -> Result<(), RoleError> {
        if model_too {
            let bytes = t.trainer.model_bytes().map_err(RoleError::crash)?;
            self.model
                .send(&encode(BlobKind::RewardModel, t.reward_version, &bytes))?;
        }
        self.book
            .send(&encode(BlobKind::GoalBook, t.book.version, &t.book))?;
        self.status.send(&encode(
            BlobKind::Status,
            t.status.cycle.unwrap_or(0),
            &t.status,
        ))?;
        wake(&self.wake_learner);
        Ok(())
    }
}

/// Received episodes until their cycle is complete, as the schedule completes a cycle.
enum Inbox {
    /// Each cycle's slots, complete when every slot arrived (a cycle's episodes in slot order).
    LockStep {
        check: EpisodeCheck,
        pending: BTreeMap<u64, Vec<Option<Final>>>,
        per_cycle: usize,
    },
    /// Episodes in arrival order, a cycle every `per_cycle` of them.
    Free {
        check: EpisodeCheck,
        arrived: Vec<Final>,
        per_cycle: usize,
    },
}

impl Inbox {
    fn new(schedule: Schedule, per_cycle: usize) -> Inbox {
        let check = EpisodeCheck::new(per_cycle);
        match schedule {
            Schedule::LockStep => Inbox::LockStep {
                check,
                pending: BTreeMap::new(),
                per_cycle,
            },
            Schedule::FreeRunning => Inbox::Free {
                check,
                arrived: Vec::new(),
                per_cycle,
            },
        }
    }

    /// Whether each ingested cycle is journalled (lock-step).
    fn journals(&self) -> bool {
        matches!(self, Inbox::LockStep { .. })
    }

    /// Take in every waiting episode (validated; lock-step drops duplicates of ingested
    /// cycles and episodes far ahead).
    fn take(&mut self, episodes: &EpisodeSubscriber, next: u64) -> Result<(), WaitError> {
        match self {
            Inbox::Free { check, arrived, .. } => {
                episodes.drain(|m| {
                    if check.accept(m) {
                        arrived.push(Final::of(m));
                    }
                })?;
                check.too_many()
            }
            Inbox::LockStep {
                check,
                pending,
                per_cycle,
            } => {
                episodes.drain(|m| {
                    if check.accept(m) && m.cycle >= next && m.cycle < next + 2 {
                        let slots = pending
                            .entry(m.cycle)
                            .or_insert_with(|| (0..*per_cycle).map(|_| None).collect());
                        slots[m.slot as usize] = Some(Final::of(m));
                    }
                })?;
                check.too_many()
            }
        }
    }

    /// Cycle `next`'s episodes, if it is complete.
    fn cycle(&mut self, next: u64) -> Option<Vec<Final>> {
        match self {
            Inbox::Free {
                arrived, per_cycle, ..
            } => (arrived.len() >= *per_cycle).then(|| arrived.drain(..*per_cycle).collect()),
            Inbox::LockStep { pending, .. } => {
                if !pending.get(&next)?.iter().all(|e| e.is_some()) {
                    return None;
                }
                let slots = pending.remove(&next).expect("checked");
                Some(slots.into_iter().map(|e| e.expect("complete")).collect())
            }
        }
    }
}
