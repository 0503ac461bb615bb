//! What the actor reads: the learner's policy (history 1) and its orders (history 1: a
//! restarted actor gets the current one). [`Inbox::next`] turns them into the next piece of
//! work, waiting on the actor's wake-up event until there is one — except free-running, where
//! the actor never waits and only looks for news between batches.

use std::time::Duration;

use burn::prelude::Device;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;

use imagine_common::config::Config;
use imagine_common::contract::streak::BadStreak;
use imagine_common::exit::RoleError;
use imagine_common::ipc::{BlobService, BlobSubscriber, Ipc, WaitError};
use imagine_common::nets::{ActorNet, all_finite};
use imagine_common::wire::{BlobKind, EvalJob, Order, SlotOrder, TargetPool, decode};

/// The actor's next piece of work.
pub enum Work {
    /// Its share of an evaluation.
    Eval(EvalWork),
    /// Its slots of a lock-step cycle.
    Cycle(CycleWork),
    /// One free-running batch toward targets drawn from the pool (with the order's actor count).
    Free(u32, TargetPool),
    /// The learner finished the run.
    Stop,
}

/// This actor's jobs of an evaluation order.
pub struct EvalWork {
    /// Request id.
    pub id: u64,
    /// (job index, job): job k goes to actor k mod n.
    pub jobs: Vec<(usize, EvalJob)>,
    /// Send back final states and descriptions too.
    pub final_states: bool,
}

/// This actor's slots of a cycle order.
pub struct CycleWork {
    /// Run-wide cycle index.
    pub cycle: u64,
    /// Policy version the episodes use.
    pub policy_version: u64,
    /// Slot k goes to actor k mod n.
    pub slots: Vec<SlotOrder>,
}

/// The actor's subscriptions and what it has done with them.
pub struct Inbox {
    orders: BlobSubscriber,
    policy: BlobSubscriber,
    /// The policy, on the plain CPU device (actors infer 12 rows at a time).
    net: ActorNet,
    device: Device,
    version: Option<u64>,
    me: u32,
    workers: usize,
    /// The newest order of each kind: an evaluation may arrive while free-running targets are
    /// current, and neither may hide the other.
    cycle: Option<Order>,
    eval: Option<Order>,
    free: Option<(u32, TargetPool)>,
    /// (incarnation, id) of the last cycle and evaluation handed out.
    done_cycle: Option<(u64, u64)>,
    done_eval: Option<(u64, u64)>,
    /// Bad orders or policies in a row (the contract's rule ends the actor).
    bad: BadStreak,
}

impl Inbox {
    /// Subscribe to the learner's orders and policy.
    pub fn open(ipc: &Ipc, cfg: &Config, me: u32) -> Result<Inbox, RoleError> {
        let device = Device::flex();
        Ok(Inbox {
            orders: ipc.blob_subscriber(BlobService::Orders)?,
            policy: ipc.blob_subscriber(BlobService::Policy)?,
            net: cfg.policy.arch.policy(&device),
            device,
            version: None,
            me,
            workers: cfg.run.logical_workers,
            cycle: None,
            eval: None,
            free: None,
            done_cycle: None,
            done_eval: None,
            bad: BadStreak::default(),
        })
    }

    /// Deterministic actions of the current policy: states n×240, goals n×100 → n×3.
    pub fn act(&self, states: &[f32], goals: &[f32]) -> Vec<f32> {
        self.net.act(states, goals, &self.device)
    }

    /// The loaded policy's version (work is only handed out once it is loaded).
    pub fn version(&self) -> u64 {
        self.version.expect("work needs a policy")
    }

    /// The logical workers this actor runs free-running batches for (at least one).
    pub fn free_workers(&self, actors: u32) -> usize {
        (0..self.workers as u32)
            .filter(|w| w % actors == self.me)
            .count()
            .max(1)
    }

    /// The next piece of work; waits on `listener` at most `deadline` for one (free-running:
    /// not at all).
    pub fn next(
        &mut self,
        ipc: &Ipc,
        listener: &Listener<ipc::Service>,
        deadline: Duration,
    ) -> Result<Work, RoleError> {
        if self.free.is_some() && self.version.is_some() {
            ipc.poll(listener)?;
            return self
                .look()
                .map(|w| w.expect("free-running always has a batch"));
        }
        let work = ipc.wait_for(listener, "an order from the learner", deadline, |_| {
            self.look().map_err(|e| WaitError::Other(e.to_string()))
        })?;
        Ok(work)
    }

    /// Take the newest policy and orders, and hand out what is due.
    fn look(&mut self) -> Result<Option<Work>, RoleError> {
        self.take_policy()?;
        if self.take_orders()? {
            return Ok(Some(Work::Stop));
        }
        let Some(v) = self.version else {
            return Ok(None);
        };
        if let Some(Order::Eval {
            incarnation,
            id,
            policy_version,
            actors,
            jobs,
            final_states,
        }) = &self.eval
            && self.done_eval != Some((*incarnation, *id))
            && v == *policy_version
        {
            self.done_eval = Some((*incarnation, *id));
            let me = self.me;
            let jobs = jobs
                .iter()
                .cloned()
                .enumerate()
                .filter(|(k, _)| imagine_env::evaluation::owner(*k, *actors) == me)
                .collect();
            return Ok(Some(Work::Eval(EvalWork {
                id: *id,
                jobs,
                final_states: *final_states,
            })));
        }
        if let Some(Order::Cycle {
            incarnation,
            cycle,
            policy_version,
            actors,
            slots,
            ..
        }) = &self.cycle
            && self.done_cycle != Some((*incarnation, *cycle))
            && v == *policy_version
        {
            self.done_cycle = Some((*incarnation, *cycle));
            let slots = slots
                .iter()
                .filter(|s| s.slot % actors == self.me)
                .cloned()
                .collect();
            return Ok(Some(Work::Cycle(CycleWork {
                cycle: *cycle,
                policy_version: v,
                slots,
            })));
        }
        Ok(self
            .free
            .clone()
            .map(|(actors, pool)| Work::Free(actors, pool)))
    }

    /// Load the newest policy if it is new; a blob that does not decode, load or is not finite
    /// is counted, logged and dropped.
    fn take_policy(&mut self) -> Result<(), RoleError> {
        let (newest, bad) = self
            .policy
            .latest_valid(|b| decode::<Vec<u8>>(BlobKind::Policy, b).map_err(|e| e.to_string()))?;
        for e in bad {
            self.bad_message(&format!("bad policy message dropped: {e}"))?;
        }
        let Some((v, params)) = newest else {
            return Ok(());
        };
        if self.version == Some(v) {
            return Ok(());
        }
        let loaded = self
            .net
            .clone()
            .load(&params)
            .map_err(|e| e.to_string())
            .and_then(|net| {
                if all_finite(&net) {
                    Ok(net)
                } else {
                    Err(format!(
                        "policy version {v} has a NaN or infinite parameter"
                    ))
                }
            });
        match loaded {
            Ok(net) => {
                self.net = net;
                self.version = Some(v);
                self.bad.good();
                tracing::debug!(version = v, "policy loaded");
            }
            Err(e) => self.bad_message(&format!("bad policy message dropped: {e}"))?,
        }
        Ok(())
    }

    /// Take every waiting order; true if the learner said stop.
    fn take_orders(&mut self) -> Result<bool, RoleError> {
        let mut got = Vec::new();
        self.orders.drain(|b| {
            got.push(decode::<Order>(BlobKind::CycleOrder, b).map_err(|e| e.to_string()))
        })?;
        let mut stop = false;
        for o in got {
            let o = o.and_then(|(_, o)| o.validate().map(|()| o));
            if o.is_ok() {
                self.bad.good();
            }
            match o {
                Ok(o @ Order::Eval { .. }) => self.eval = Some(o),
                Ok(Order::Free { actors, pool, .. }) => {
                    self.free = Some((actors, pool));
                    self.cycle = None;
                }
                Ok(o @ Order::Cycle { .. }) => {
                    self.cycle = Some(o);
                    self.free = None;
                }
                Ok(Order::Stop) => stop = true,
                Err(e) => self.bad_message(&format!("bad order dropped: {e}"))?,
            }
        }
        Ok(stop)
    }

    fn bad_message(&mut self, what: &str) -> Result<(), RoleError> {
        let streak = self.bad.bad();
        tracing::error!(bad = self.bad.get(), "{what}");
        streak.map(|_| ()).map_err(|e| {
            RoleError::crash(format!("{} bad messages from the learner; stopping", e.0))
        })
    }
}
