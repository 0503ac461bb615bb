//! iceoryx2 plumbing shared by the roles: one node per process in a per-run namespace, the
//! services of the run with one fixed set of settings (so every process opens them
//! compatibly), and a wake-up event per role so nobody busy-waits.
//!
//! Every process of the run in directory `D` uses the iceoryx2 file prefix `im<tag>_` and the
//! root directory `<runtime dir>/<tag>/`, where the tag is a hash of `D`'s canonical path
//! (`Services::shm_prefix`, `ipc_root`; `imagine-config --ipc-paths D` prints them): two runs
//! never see each other, even with one id in two runs directories, and removing those files
//! clears a crashed run's stale state. The root holds a file naming `D`
//! ([`crate::wire::IPC_OWNER_FILE`]); a run whose tag collides with another's finds the other
//! directory there and is refused. Dead nodes are cleaned when a process starts.
//!
//! Every message carries its launch's token in iceoryx2's user header (the launcher draws one
//! per launch and gives it to every role, `--launch`): a receiver drops, counts and logs a
//! message of another launch of the same run (a process an earlier launch left behind), so
//! orders, episodes and parameters are only ever taken from one's own launch.

use std::time::Duration;

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::wire::{EpisodeMsg, Services};

/// Something went wrong with shared memory.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct IpcError(pub String);

/// Why a process could not join its run.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The run's names are not usable: a bad run id or directory, or names that collide with
    /// another run directory's. Starting again would meet it again.
    #[error("{0}")]
    Refused(String),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> IpcError + '_ {
    move |e| IpcError(format!("{what}: {e:?}"))
}

/// Services carrying a serialised blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobService {
    /// learner → actors: what to run next (history 1: a restarted actor gets the current order).
    Orders,
    /// learner → actors: policy parameters (history 1).
    Policy,
    /// reward-trainer → learner: encoder + reward-net parameters (history 1).
    RewardModel,
    /// reward-trainer → learner, actors: goal book (history 1).
    GoalBook,
    /// reward-trainer → learner: which cycle it has ingested, reward updates done.
    TrainerStatus,
    /// actors → learner: evaluation results.
    EvalResults,
}

impl BlobService {
    fn name(self) -> &'static str {
        match self {
            BlobService::Orders => "orders",
            BlobService::Policy => "policy",
            BlobService::RewardModel => "reward-model",
            BlobService::GoalBook => "goal-book",
            BlobService::TrainerStatus => "trainer-status",
            BlobService::EvalResults => "eval-results",
        }
    }
    /// (history, subscriber buffer, initial max payload bytes).
    fn settings(self) -> (usize, usize, usize) {
        match self {
            BlobService::Orders => (1, 16, 1 << 16),
            BlobService::Policy => (1, 2, 1 << 20),
            BlobService::RewardModel => (1, 2, 1 << 19),
            BlobService::GoalBook => (1, 4, 1 << 18),
            BlobService::TrainerStatus => (1, 64, 1 << 12),
            BlobService::EvalResults => (0, 256, 1 << 16),
        }
    }
}

/// Roles that can be woken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// The learner.
    Learner,
    /// Every actor.
    Actors,
    /// The reward-trainer.
    RewardTrainer,
}

impl Wake {
    fn name(self) -> &'static str {
        match self {
            Wake::Learner => "wake-learner",
            Wake::Actors => "wake-actors",
            Wake::RewardTrainer => "wake-reward-trainer",
        }
    }
}

/// Processes of a run start together and race to create the same services; iceoryx2 then
/// reports a creation failure to the loser, which succeeds when it simply tries again.
fn retry<T, E: std::fmt::Debug>(
    what: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let mut last = None;
    for _ in 0..100 {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                last = Some(e);
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    Err(IpcError(format!("{what}: {:?}", last.expect("tried"))))
}

/// Most processes of one run (actors + learner + reward-trainer + tools).
pub const MAX_PROCESSES: usize = 72;
/// Episodes buffered per subscriber (a full cycle fits many times over).
pub const EPISODE_BUFFER: usize = 256;

/// The user header of every message: the token of the launch that sent it.
type Launch = u64;

/// Messages of other launches dropped by one receiver, logged now and then.
#[derive(Debug, Default)]
struct Foreign(std::cell::Cell<u64>);

impl Foreign {
    /// Whether a message stamped `theirs` is of launch `ours`; counts and logs it when not.
    fn ours(&self, theirs: Launch, ours: Launch, service: &str) -> bool {
        if theirs == ours {
            return true;
        }
        let n = self.0.get() + 1;
        self.0.set(n);
        if n.is_power_of_two() {
            tracing::warn!(
                service,
                dropped = n,
                "a message of another launch of this run (launch {theirs:016x}, ours \
                 {ours:016x}) dropped: a process of an earlier launch is still running"
            );
        }
        false
    }
}

/// A publisher of blobs.
pub struct BlobPublisher {
    publisher: Publisher<ipc::Service, [u8], Launch>,
    service: BlobService,
    launch: Launch,
}

impl BlobPublisher {
    /// Copy `bytes` into a loaned shared-memory sample and send it; returns how many subscribers
    /// received it.
    pub fn send(&self, bytes: &[u8]) -> Result<usize, IpcError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(err(self.service.name()))?;
        *sample.user_header_mut() = self.launch;
        let sample = sample.write_from_slice(bytes);
        sample.send().map_err(err(self.service.name()))
    }

    /// Deliver the history to subscribers that joined since the last call (late joiners and
    /// restarted processes get the latest blob); call it in the owner's main loop.
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }
}

/// A subscriber of blobs.
pub struct BlobSubscriber {
    subscriber: Subscriber<ipc::Service, [u8], Launch>,
    service: BlobService,
    launch: Launch,
    foreign: Foreign,
}

impl BlobSubscriber {
    /// Call `f` on every waiting message of this launch (in shared memory, no copy), oldest
    /// first; returns how many there were.
    pub fn drain(&self, mut f: impl FnMut(&[u8])) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(s) = self
            .subscriber
            .receive()
            .map_err(err(self.service.name()))?
        {
            if self
                .foreign
                .ours(*s.user_header(), self.launch, self.service.name())
            {
                f(s.payload());
                n += 1;
            }
        }
        Ok(n)
    }

    /// Only the newest waiting message, if any (parameter services).
    pub fn latest(&self) -> Result<Option<Vec<u8>>, IpcError> {
        let mut last = None;
        self.drain(|b| last = Some(b.to_vec()))?;
        Ok(last)
    }

    /// The newest waiting message that `read` accepts, and the reasons of those it rejected
    /// (a bad message must not hide a good one sent before it).
    pub fn latest_valid<T>(
        &self,
        mut read: impl FnMut(&[u8]) -> Result<T, String>,
    ) -> Result<(Option<T>, Vec<String>), IpcError> {
        let (mut last, mut bad) = (None, Vec::new());
        self.drain(|b| match read(b) {
            Ok(v) => last = Some(v),
            Err(e) => bad.push(e),
        })?;
        Ok((last, bad))
    }
}

/// A publisher of episodes (fixed-size, written in place).
pub struct EpisodePublisher {
    publisher: Publisher<ipc::Service, EpisodeMsg, Launch>,
    launch: Launch,
}

impl EpisodePublisher {
    /// Loan a sample, let `fill` write the episode into shared memory, send it; returns how
    /// many subscribers received it.
    pub fn send_with(&self, fill: impl FnOnce(&mut EpisodeMsg)) -> Result<usize, IpcError> {
        let mut sample = self.publisher.loan_uninit().map_err(err("episodes"))?;
        *sample.user_header_mut() = self.launch;
        let mut sample = sample.write_payload(EpisodeMsg::zeroed());
        fill(sample.payload_mut());
        sample.send().map_err(err("episodes"))
    }
}

/// A subscriber of episodes.
pub struct EpisodeSubscriber {
    subscriber: Subscriber<ipc::Service, EpisodeMsg, Launch>,
    launch: Launch,
    foreign: Foreign,
}

impl EpisodeSubscriber {
    /// Call `f` on every waiting episode of this launch (read in place), oldest first.
    pub fn drain(&self, mut f: impl FnMut(&EpisodeMsg)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(s) = self.subscriber.receive().map_err(err("episodes"))? {
            if self.foreign.ours(*s.user_header(), self.launch, "episodes") {
                f(s.payload());
                n += 1;
            }
        }
        Ok(n)
    }
}

/// One process's connection to the run.
pub struct Ipc {
    node: Node<ipc::Service>,
    services: Services,
    launch: Launch,
}

impl Ipc {
    /// Join run `run_id` in `run_dir` as node `name` (e.g. "actor-3") of launch `launch` (its
    /// token: messages are stamped with it and only its messages are received); cleans up dead
    /// nodes of the run. Refused when the run's iceoryx2 root belongs to another run directory.
    pub fn open(
        run_id: &str,
        run_dir: &std::path::Path,
        name: &str,
        launch: u64,
    ) -> Result<Ipc, OpenError> {
        let services = Services::new(run_id, run_dir).map_err(OpenError::Refused)?;
        // Our logs go through tracing; iceoryx2's own notices (e.g. "no config file") are noise.
        set_log_level(LogLevel::Error);
        let mut cfg = Config::global_config().clone();
        cfg.global.prefix =
            FileName::new(services.shm_prefix().as_bytes()).map_err(err("prefix"))?;
        let runtime = runtime_dir();
        ensure_private_dir(&runtime)?;
        let root = services.ipc_root();
        ensure_private_dir(std::path::Path::new(&root))?;
        claim_root(&services)?;
        cfg.global
            .set_root_path(&Path::new(root.as_bytes()).map_err(err("root path"))?);
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(err("node name"))?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(err("node"))?;
        node.try_cleanup_dead_nodes();
        make_private(&services.shm_prefix())?;
        Ok(Ipc {
            node,
            services,
            launch,
        })
    }

    /// The run's service names.
    pub fn services(&self) -> &Services {
        &self.services
    }

    fn service_name(&self, s: &str) -> Result<ServiceName, IpcError> {
        ServiceName::new(&self.services.name(s)).map_err(err("service name"))
    }

    fn blob_factory(
        &self,
        s: BlobService,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], Launch>,
        IpcError,
    > {
        let (history, buffer, _) = s.settings();
        let name = self.service_name(s.name())?;
        retry(s.name(), || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<[u8]>()
                .user_header::<Launch>()
                .max_publishers(MAX_PROCESSES)
                .max_subscribers(MAX_PROCESSES)
                .max_nodes(MAX_PROCESSES)
                .history_size(history)
                .subscriber_max_buffer_size(buffer)
                .enable_safe_overflow(true)
                .open_or_create()
        })
    }

    /// A publisher on a blob service.
    pub fn blob_publisher(&self, s: BlobService) -> Result<BlobPublisher, IpcError> {
        let (_, _, initial) = s.settings();
        let publisher = self
            .blob_factory(s)?
            .publisher_builder()
            .initial_max_slice_len(initial)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(err(s.name()))?;
        Ok(BlobPublisher {
            publisher,
            service: s,
            launch: self.launch,
        })
    }

    /// A subscriber on a blob service.
    pub fn blob_subscriber(&self, s: BlobService) -> Result<BlobSubscriber, IpcError> {
        let (_, buffer, _) = s.settings();
        let subscriber = self
            .blob_factory(s)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(err(s.name()))?;
        Ok(BlobSubscriber {
            subscriber,
            service: s,
            launch: self.launch,
            foreign: Foreign::default(),
        })
    }

    fn episode_factory(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<
            ipc::Service,
            EpisodeMsg,
            Launch,
        >,
        IpcError,
    > {
        let name = self.service_name("episodes")?;
        retry("episodes", || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<EpisodeMsg>()
                .user_header::<Launch>()
                .max_publishers(MAX_PROCESSES)
                .max_subscribers(8)
                .max_nodes(MAX_PROCESSES)
                .history_size(0)
                .subscriber_max_buffer_size(EPISODE_BUFFER)
                .enable_safe_overflow(false)
                .open_or_create()
        })
    }

    /// A publisher of episodes. A full subscriber buffer drops the sample for that subscriber;
    /// `send_with` returns the delivery count so the caller counts and logs every drop.
    pub fn episode_publisher(&self) -> Result<EpisodePublisher, IpcError> {
        let publisher = self
            .episode_factory()?
            .publisher_builder()
            .max_loaned_samples(4)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(err("episodes"))?;
        Ok(EpisodePublisher {
            publisher,
            launch: self.launch,
        })
    }

    /// A subscriber of episodes.
    pub fn episode_subscriber(&self) -> Result<EpisodeSubscriber, IpcError> {
        let subscriber = self
            .episode_factory()?
            .subscriber_builder()
            .buffer_size(EPISODE_BUFFER)
            .create()
            .map_err(err("episodes"))?;
        Ok(EpisodeSubscriber {
            subscriber,
            launch: self.launch,
            foreign: Foreign::default(),
        })
    }

    fn event_factory(
        &self,
        w: Wake,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = self.service_name(w.name())?;
        retry(w.name(), || {
            self.node
                .service_builder(&name)
                .event()
                .max_notifiers(MAX_PROCESSES)
                .max_listeners(MAX_PROCESSES)
                .max_nodes(MAX_PROCESSES)
                .open_or_create()
        })
    }

    /// A notifier that wakes role `w`.
    pub fn notifier(&self, w: Wake) -> Result<Notifier<ipc::Service>, IpcError> {
        self.event_factory(w)?
            .notifier_builder()
            .create()
            .map_err(err(w.name()))
    }

    /// A listener for this process's wake-ups.
    pub fn listener(&self, w: Wake) -> Result<Listener<ipc::Service>, IpcError> {
        self.event_factory(w)?
            .listener_builder()
            .create()
            .map_err(err(w.name()))
    }

    /// Wait on `listener` until `ready` returns `Some` (it is asked at once, then after every
    /// wake-up) or `deadline` passes, without polling: an iceoryx2 WaitSet blocks on the
    /// listener. `ready` learns whether a [`Event::Hello`] arrived (a process joined and may
    /// need the history of the publishers). `what` names the wait in the deadline error.
    pub fn wait_for<T>(
        &self,
        listener: &Listener<ipc::Service>,
        what: &str,
        deadline: Duration,
        mut ready: impl FnMut(Woken) -> Result<Option<T>, WaitError>,
    ) -> Result<T, WaitError> {
        let start = std::time::Instant::now();
        let ws = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(err("waitset"))?;
        let guard = ws.attach_notification(listener).map_err(err("waitset"))?;
        let mut woken = Woken::default();
        loop {
            if let Some(v) = ready(woken)? {
                return Ok(v);
            }
            if !self.alive() {
                return Err(WaitError::Stopped);
            }
            let left = deadline.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Err(WaitError::Deadline {
                    what: what.to_string(),
                    seconds: deadline.as_secs_f64(),
                });
            }
            woken = Woken::default();
            let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
                if id.has_event_from(&guard) {
                    let _ = listener.try_wait(|e| {
                        woken.any = true;
                        woken.hello |= e.id == Event::Hello.id();
                    });
                }
                CallbackProgression::Continue
            };
            match ws
                .wait_and_process_once_with_timeout(on_event, left)
                .map_err(err("waitset"))?
            {
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => {
                    return Err(WaitError::Stopped);
                }
                WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {}
            }
        }
    }

    /// Drain pending wake-ups without blocking (a busy process looks for news between work
    /// items); returns what arrived, or `Err(Stopped)` once SIGTERM or SIGINT was received.
    pub fn poll(&self, listener: &Listener<ipc::Service>) -> Result<Woken, WaitError> {
        let mut woken = Woken::default();
        let _ = listener.try_wait(|e| {
            woken.any = true;
            woken.hello |= e.id == Event::Hello.id();
        });
        if self.alive() {
            Ok(woken)
        } else {
            Err(WaitError::Stopped)
        }
    }

    /// False once a termination request (SIGTERM, SIGINT) arrived.
    pub fn alive(&self) -> bool {
        !matches!(
            self.node.wait(Duration::ZERO),
            Err(NodeWaitFailure::TerminationRequest | NodeWaitFailure::Interrupt)
        )
    }
}

/// What woke a waiting process.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Woken {
    /// Any wake-up arrived.
    pub any: bool,
    /// A process announced itself ([`Event::Hello`]).
    pub hello: bool,
}

/// Why a wait ended without what it waited for.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// SIGTERM or SIGINT arrived.
    #[error("stopped by a signal")]
    Stopped,
    /// The peer did not answer in time.
    #[error("no {what} within {seconds:.0} s")]
    Deadline {
        /// What was waited for.
        what: String,
        /// The deadline.
        seconds: f64,
    },
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The caller's check failed.
    #[error("{0}")]
    Other(String),
}

/// Kinds of wake-up (iceoryx2 event ids).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// New data in a service the woken role reads.
    Data,
    /// A process (re)joined the run: publishers should deliver their history to it
    /// (`update_connections`) and wake it.
    Hello,
}

impl Event {
    fn id(self) -> EventId {
        EventId::new(match self {
            Event::Data => 0,
            Event::Hello => 1,
        })
    }
}

/// This user's private directory for run-time files: `$XDG_RUNTIME_DIR/im` when
/// `XDG_RUNTIME_DIR` is a real directory owned by the user with mode 0700 (and short enough for
/// iceoryx2's 108-byte socket paths), else `/tmp/imagine-<uid>`. It is created and checked by
/// [`ensure_private_dir`] before use, never trusted because of its name.
pub fn runtime_dir() -> std::path::PathBuf {
    // SAFETY: getuid cannot fail and has no side effects.
    let uid = unsafe { libc::getuid() };
    if let Some(x) = std::env::var_os("XDG_RUNTIME_DIR") {
        let p = std::path::PathBuf::from(x);
        // Short enough that root + prefix + iceoryx2's own names stay under 108 bytes.
        if p.is_absolute() && p.as_os_str().len() <= 21 && check_private_dir(&p, uid).is_ok() {
            return p.join("im");
        }
    }
    std::path::PathBuf::from(format!("/tmp/imagine-{uid}"))
}

/// `dir` (checked with lstat) is a directory, not a symlink, owned by `uid`, with mode 0700.
fn check_private_dir(dir: &std::path::Path, uid: u32) -> Result<(), String> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let m = std::fs::symlink_metadata(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    if !m.file_type().is_dir() {
        return Err(format!(
            "{}: not a directory (a symlink or a file)",
            dir.display()
        ));
    }
    if m.uid() != uid {
        return Err(format!(
            "{}: owned by uid {}, not by this user (uid {uid})",
            dir.display(),
            m.uid()
        ));
    }
    if m.permissions().mode() & 0o777 != 0o700 {
        return Err(format!(
            "{}: mode {:o}, expected 700 (private to this user)",
            dir.display(),
            m.permissions().mode() & 0o777
        ));
    }
    Ok(())
}

/// Create `dir` (and missing parents) with mode 0700 if it does not exist, then check it is a
/// private directory of this user ([`runtime_dir`]'s rules); a planted symlink or a directory
/// of another user is refused, never used.
pub fn ensure_private_dir(dir: &std::path::Path) -> Result<(), IpcError> {
    use std::os::unix::fs::DirBuilderExt;
    if std::fs::symlink_metadata(dir).is_err() {
        let _ = std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir);
    }
    // SAFETY: getuid cannot fail and has no side effects.
    check_private_dir(dir, unsafe { libc::getuid() }).map_err(IpcError)
}

/// iceoryx2 makes its node-id counter (`/dev/shm/<prefix>node.<version>.global_mgmt`) readable
/// and writable by every user, so that nodes of many users in one iceoryx2 domain can share
/// it; a run's domain is this user's alone (its prefix), so the counter is made 0600 like
/// every other file of the run. It stays usable: iceoryx2 opens it when its owner can read it.
fn make_private(prefix: &str) -> Result<(), IpcError> {
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt, PermissionsExt};
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return Ok(());
    };
    // SAFETY: getuid cannot fail and has no side effects.
    let uid = unsafe { libc::getuid() };
    for e in dir.flatten() {
        let name = e.file_name();
        let name = name.to_string_lossy();
        if !name.starts_with(prefix) || !name.ends_with(".global_mgmt") {
            continue;
        }
        // Opened without following a link, then changed through the descriptor.
        let Ok(f) = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NOFOLLOW)
            .open(e.path())
        else {
            continue;
        };
        let m = f
            .metadata()
            .map_err(|err| IpcError(format!("{}: {err}", e.path().display())))?;
        if m.uid() == uid && m.permissions().mode() & 0o077 != 0 {
            f.set_permissions(std::fs::Permissions::from_mode(0o600))
                .map_err(|err| IpcError(format!("{}: {err}", e.path().display())))?;
        }
    }
    Ok(())
}

/// Write the run directory into the run's iceoryx2 root if nobody has, else check that it is
/// this run's: a tag collision between two run directories is an error naming both.
fn claim_root(services: &Services) -> Result<(), OpenError> {
    use std::io::Write;
    use std::os::unix::ffi::OsStrExt;
    let owner = std::path::Path::new(&services.ipc_root()).join(crate::wire::IPC_OWNER_FILE);
    let ours = services.run_dir().as_os_str().as_bytes();
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&owner)
    {
        // Processes of one run race to create it; each writes the same bytes.
        Ok(mut f) => f
            .write_all(ours)
            .map_err(|e| IpcError(format!("{}: {e}", owner.display())).into()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let theirs =
                std::fs::read(&owner).map_err(|e| IpcError(format!("{}: {e}", owner.display())))?;
            // Empty: another process of this run created it and is writing it now.
            if theirs.is_empty() || theirs == ours {
                Ok(())
            } else {
                Err(OpenError::Refused(format!(
                    "the shared-memory names of {} collide with those of the run in {} \
                     ({}); use another run id",
                    services.run_dir().display(),
                    String::from_utf8_lossy(&theirs),
                    owner.display()
                )))
            }
        }
        Err(e) => Err(IpcError(format!("{}: {e}", owner.display())).into()),
    }
}

/// Remove every shared-memory file and the iceoryx2 root directory of a run (after all its
/// processes have exited, or to clear a crashed run's stale state). Returns the files removed.
pub fn remove_run_files(run_id: &str, run_dir: &std::path::Path) -> std::io::Result<usize> {
    let services = Services::new(run_id, run_dir).map_err(std::io::Error::other)?;
    let prefix = services.shm_prefix();
    let mut n = 0;
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                std::fs::remove_file(e.path())?;
                n += 1;
            }
        }
    }
    match std::fs::remove_dir_all(services.ipc_root()) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    Ok(n)
}

/// Wake a role, ignoring failures (a wake-up is a hint; the data is in the services).
pub fn wake(n: &Notifier<ipc::Service>) {
    let _ = n.notify_with_custom_event_id(Event::Data.id());
}

/// Announce this process to a role (it delivers its publishers' history and wakes us).
pub fn hello(n: &Notifier<ipc::Service>) {
    let _ = n.notify_with_custom_event_id(Event::Hello.id());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{BlobKind, decode, encode};

    #[test]
    fn blobs_and_episodes_cross_between_nodes_of_one_run_only() {
        let run = format!("ipctest{}", std::process::id());
        // The same run id in two runs directories: two runs that must not meet.
        let d = tempfile::tempdir().unwrap();
        let (dir, other_dir) = (d.path().join("a").join(&run), d.path().join("b").join(&run));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::create_dir_all(&other_dir).unwrap();
        let a = Ipc::open(&run, &dir, "a", 7).unwrap();
        let b = Ipc::open(&run, &dir, "b", 7).unwrap();
        let other = Ipc::open(&run, &other_dir, "c", 7).unwrap();
        // No file of the run is open to other users (iceoryx2's node counter included).
        let prefix = Services::new(&run, &dir).unwrap().shm_prefix();
        let mut counter = false;
        for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
            use std::os::unix::fs::PermissionsExt;
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) {
                counter |= name.ends_with(".global_mgmt");
                let mode = e.metadata().unwrap().permissions().mode() & 0o777;
                assert_eq!(mode & 0o077, 0, "{name}: mode {mode:o}");
            }
        }
        assert!(
            counter,
            "iceoryx2's node counter was not found under {prefix}"
        );
        let pub_ = a.blob_publisher(BlobService::Policy).unwrap();
        let msg = encode(BlobKind::Policy, 3, &vec![1u8, 2, 3]);
        pub_.send(&msg).unwrap();
        // A late subscriber gets the latest (history 1).
        let sub = b.blob_subscriber(BlobService::Policy).unwrap();
        pub_.update_connections();
        let got = sub
            .latest()
            .unwrap()
            .expect("history delivers the last blob");
        let (v, payload): (u64, Vec<u8>) = decode(BlobKind::Policy, &got).unwrap();
        assert_eq!((v, payload), (3, vec![1, 2, 3]));
        let foreign = other.blob_subscriber(BlobService::Policy).unwrap();
        assert!(foreign.latest().unwrap().is_none(), "runs are isolated");

        let listener = b.listener(Wake::Learner).unwrap();
        let notifier = a.notifier(Wake::Learner).unwrap();
        let esub = b.episode_subscriber().unwrap();
        let epub = a.episode_publisher().unwrap();
        let delivered = epub
            .send_with(|m| {
                m.slot = 7;
                m.observations[50][3] = 0.25;
            })
            .unwrap();
        assert_eq!(delivered, 1);
        wake(&notifier);
        let mut seen = Vec::new();
        b.wait_for(&listener, "the episode", Duration::from_secs(2), |_| {
            esub.drain(|m| seen.push((m.slot, m.observations[50][3])))?;
            Ok((!seen.is_empty()).then_some(()))
        })
        .unwrap();
        assert_eq!(seen, vec![(7, 0.25)]);
        // A wait that nobody answers ends at its deadline, naming what it waited for.
        let t = std::time::Instant::now();
        let e = b
            .wait_for(&listener, "nothing", Duration::from_millis(200), |_| {
                Ok(None::<()>)
            })
            .unwrap_err();
        assert!(matches!(e, WaitError::Deadline { .. }), "{e}");
        assert!(e.to_string().contains("nothing"));
        assert!(t.elapsed() >= Duration::from_millis(200));
        drop((
            pub_, sub, foreign, listener, notifier, esub, epub, a, b, other,
        ));
        remove_run_files(&run, &dir).unwrap();
        remove_run_files(&run, &other_dir).unwrap();
        for dir in [&dir, &other_dir] {
            let prefix = Services::new(&run, dir).unwrap().shm_prefix();
            let left = std::fs::read_dir("/dev/shm")
                .unwrap()
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .count();
            assert_eq!(left, 0);
        }
    }

    #[test]
    fn messages_of_another_launch_of_the_run_are_dropped() {
        let run = format!("ipclaunch{}", std::process::id());
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join(&run);
        std::fs::create_dir_all(&dir).unwrap();
        let ours = Ipc::open(&run, &dir, "ours", 0xA).unwrap();
        let stale = Ipc::open(&run, &dir, "stale", 0xB).unwrap();
        let sub = ours.blob_subscriber(BlobService::Orders).unwrap();
        let esub = ours.episode_subscriber().unwrap();
        let (mine, theirs) = (
            ours.blob_publisher(BlobService::Orders).unwrap(),
            stale.blob_publisher(BlobService::Orders).unwrap(),
        );
        let (emine, etheirs) = (
            ours.episode_publisher().unwrap(),
            stale.episode_publisher().unwrap(),
        );
        theirs.send(b"stop, from an earlier launch").unwrap();
        mine.send(b"cycle 3").unwrap();
        etheirs.send_with(|m| m.slot = 1).unwrap();
        emine.send_with(|m| m.slot = 2).unwrap();
        let mut got = Vec::new();
        assert_eq!(sub.drain(|b| got.push(b.to_vec())).unwrap(), 1);
        assert_eq!(got, vec![b"cycle 3".to_vec()]);
        assert_eq!(sub.foreign.0.get(), 1, "counted");
        let mut slots = Vec::new();
        assert_eq!(esub.drain(|m| slots.push(m.slot)).unwrap(), 1);
        assert_eq!(slots, vec![2]);
        drop((sub, esub, mine, theirs, emine, etheirs, ours, stale));
        remove_run_files(&run, &dir).unwrap();
    }

    #[test]
    fn a_root_owned_by_another_run_directory_is_refused_naming_it() {
        let run = format!("ipcowner{}", std::process::id());
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join(&run);
        std::fs::create_dir_all(&dir).unwrap();
        let s = Services::new(&run, &dir).unwrap();
        // What a run whose directory hashes to the same tag would have left.
        ensure_private_dir(&runtime_dir()).unwrap();
        ensure_private_dir(std::path::Path::new(&s.ipc_root())).unwrap();
        let owner = std::path::Path::new(&s.ipc_root()).join(crate::wire::IPC_OWNER_FILE);
        std::fs::write(&owner, "/elsewhere/runs/x").unwrap();
        let e = Ipc::open(&run, &dir, "a", 1).err().expect("refused");
        let ours = dir.canonicalize().unwrap().display().to_string();
        assert!(matches!(e, OpenError::Refused(_)), "{e}");
        assert!(
            e.to_string().contains("/elsewhere/runs/x") && e.to_string().contains(&ours),
            "{e}"
        );
        // Its own name is accepted, again and again.
        std::fs::write(
            &owner,
            dir.canonicalize().unwrap().as_os_str().as_encoded_bytes(),
        )
        .unwrap();
        let a = Ipc::open(&run, &dir, "a", 1).unwrap();
        drop(a);
        remove_run_files(&run, &dir).unwrap();
        assert!(!owner.exists());
    }
}
