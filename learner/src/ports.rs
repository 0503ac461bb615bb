//! The learner's iceoryx2 ports in one struct, and what it reads from them: the goal book, the
//! reward model and the reward-trainer's status (parameter services with history 1, so the
//! newest message is what counts).

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use imagine_common::contract::streak::BadStreak;
use imagine_common::ipc::{
    BlobPublisher, BlobService, BlobSubscriber, EpisodeSubscriber, Ipc, IpcError, Wake, Woken,
    hello, wake,
};
use imagine_common::wire::{BlobKind, GoalBook, Order, TrainerStatus, decode, encode};

/// Every port the learner uses (and its node, dropped last).
pub struct Ports {
    /// learner → actors: what to run next.
    pub orders: BlobPublisher,
    /// learner → actors: policy parameters.
    pub policy: BlobPublisher,
    /// actors → learner: episodes.
    pub episodes: EpisodeSubscriber,
    /// reward-trainer → learner: the goal book.
    pub book: BlobSubscriber,
    /// reward-trainer → learner: the reward model.
    pub model: BlobSubscriber,
    /// reward-trainer → learner: its status.
    pub status: BlobSubscriber,
    /// actors → learner: evaluation results.
    pub results: BlobSubscriber,
    /// Wakes the actors.
    pub wake_actors: Notifier<ipc::Service>,
    /// Wakes the reward-trainer.
    pub wake_trainer: Notifier<ipc::Service>,
    /// The learner's own wake-ups.
    pub listener: Listener<ipc::Service>,
    /// The learner's node of the run.
    pub ipc: Ipc,
    /// Bad messages received so far.
    bad: BadStreak,
}

/// The newest message of each reward-trainer service, decoded (or why it did not decode).
#[derive(Default)]
pub struct TrainerNews {
    /// A new goal book.
    pub book: Option<GoalBook>,
    /// A new reward model: (version, burnpack bytes).
    pub model: Option<(u64, Vec<u8>)>,
    /// A new status.
    pub status: Option<TrainerStatus>,
}

impl Ports {
    /// Open the learner's ports on its node.
    pub fn open(ipc: Ipc) -> Result<Ports, IpcError> {
        Ok(Ports {
            orders: ipc.blob_publisher(BlobService::Orders)?,
            policy: ipc.blob_publisher(BlobService::Policy)?,
            episodes: ipc.episode_subscriber()?,
            book: ipc.blob_subscriber(BlobService::GoalBook)?,
            model: ipc.blob_subscriber(BlobService::RewardModel)?,
            status: ipc.blob_subscriber(BlobService::TrainerStatus)?,
            results: ipc.blob_subscriber(BlobService::EvalResults)?,
            wake_actors: ipc.notifier(Wake::Actors)?,
            wake_trainer: ipc.notifier(Wake::RewardTrainer)?,
            listener: ipc.listener(Wake::Learner)?,
            ipc,
            bad: BadStreak::default(),
        })
    }

    /// A process joined (or any wake-up): deliver the orders' and the policy's history to new
    /// subscribers, and wake the actors when one announced itself so it looks.
    pub fn greet(&self, woken: Woken) {
        self.orders.update_connections();
        self.policy.update_connections();
        if woken.hello {
            wake(&self.wake_actors);
        }
    }

    /// Announce the learner to the reward-trainer and the actors: they deliver their
    /// publishers' history to it (the trainer's first model, book and status).
    pub fn announce(&self) {
        hello(&self.wake_trainer);
        hello(&self.wake_actors);
    }

    /// Publish an order and wake the actors.
    pub fn send_order(&self, version: u64, order: &Order) -> Result<(), IpcError> {
        self.orders
            .send(&encode(BlobKind::CycleOrder, version, order))?;
        wake(&self.wake_actors);
        if matches!(order, Order::Stop) {
            // The reward-trainer reads the stop order too (it ends with the run).
            wake(&self.wake_trainer);
        }
        Ok(())
    }

    /// The newest valid goal book, reward model and status the reward-trainer published since
    /// the last call. A message that does not decode or validate is logged, counted and
    /// dropped; [`BadStreak::LIMIT`] of them in a row end the learner (a broken or foreign
    /// reward-trainer).
    ///
    /// The status is read first: the trainer sends its model and book before the status that
    /// names them, so a status read here comes with its book and model (or newer ones). Read
    /// the other way round, a trainer that published between the reads left a new status with
    /// an old book, and a lock-step cycle could draw its targets from it (a lock-step run was
    /// once seen to differ from its reruns from epoch 0 on; this race fits, but that run was
    /// not reproduced).
    pub fn trainer_news(&self) -> Result<TrainerNews, String> {
        let ipc = |e: IpcError| e.to_string();
        let (status, bad_status) = self
            .status
            .latest_valid(|b| {
                let (_, s) =
                    decode::<TrainerStatus>(BlobKind::Status, b).map_err(|e| e.to_string())?;
                s.validate().map(|()| s)
            })
            .map_err(ipc)?;
        let (book, bad_books) = self
            .book
            .latest_valid(|b| {
                let (_, book) =
                    decode::<GoalBook>(BlobKind::GoalBook, b).map_err(|e| e.to_string())?;
                book.validate().map(|()| book)
            })
            .map_err(ipc)?;
        let (model, bad_models) = self
            .model
            .latest_valid(|b| {
                decode::<Vec<u8>>(BlobKind::RewardModel, b).map_err(|e| e.to_string())
            })
            .map_err(ipc)?;
        for (service, errors) in [
            ("goal-book", bad_books),
            ("reward-model", bad_models),
            ("trainer-status", bad_status),
        ] {
            for e in errors {
                self.keep::<()>(service, Err(e))?;
            }
        }
        let good = book.is_some() || model.is_some() || status.is_some();
        if good {
            self.bad.good();
        }
        Ok(TrainerNews {
            book,
            model,
            status,
        })
    }

    /// `Ok(Some(value))`, or log and count a bad message (`Err` after too many).
    pub fn keep<T>(&self, service: &str, got: Result<T, String>) -> Result<Option<T>, String> {
        match got {
            Ok(v) => Ok(Some(v)),
            Err(e) => {
                let streak = self.bad.bad();
                tracing::error!(bad = self.bad.get(), "bad {service} message dropped: {e}");
                streak
                    .map(|_| None)
                    .map_err(|e| format!("{} bad messages from the reward-trainer", e.0))
            }
        }
    }
}
