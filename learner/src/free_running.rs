//! The free-running schedule: actors never wait; the learner takes the received episodes a
//! cycle (12) at a time and runs the cycle's 50 updates before taking the next, so the
//! update-to-episode ratio is the lock-step one. Episodes that pile up beyond
//! `run.free_pending_cycles` cycles while it updates are skipped (oldest first, counted); the
//! reward-trainer still sees them all. Not bit-reproducible: which episodes form a cycle depends
//! on timing. The loop around it: `epoch.rs`.

use std::time::Instant;

use imagine_common::exit::RoleError;
use imagine_common::ipc::WaitError;
use imagine_common::wire::{EpisodeMsg, Order};

use crate::learner::Learner;
use crate::ports::Ports;

impl Learner {
    /// A cycle's episodes: publish the target distribution when it changed, then wait for a
    /// cycle's worth of received episodes and take them (oldest first).
    pub(crate) fn collect_free(
        &mut self,
        ports: &Ports,
        sent: &mut Option<(u64, u64)>,
    ) -> Result<Vec<Box<EpisodeMsg>>, RoleError> {
        let per_cycle = self.cfg.run.episodes_per_cycle();
        self.publish_pool(ports, sent)?;
        let t = Instant::now();
        let what = format!("{per_cycle} episodes for cycle {}", self.c.cycle);
        let deadline = self.deadlines.cycle;
        // A second wait after the actors with no episode pending were replaced (peers.rs).
        for replaced in [false, true] {
            let waited = ports
                .ipc
                .wait_for(&ports.listener, &what, deadline, |woken| {
                    ports.greet(woken);
                    self.drain_free(ports)
                        .map_err(|e| WaitError::Other(e.to_string()))?;
                    Ok((self.free_pending.len() >= per_cycle).then_some(()))
                });
            match waited {
                Ok(()) => break,
                Err(WaitError::Deadline { seconds, .. }) if !replaced => {
                    let actors = self.cfg.run.actors;
                    let heard: Vec<bool> = (0..actors as u32)
                        .map(|k| self.free_pending.iter().any(|m| m.actor == k))
                        .collect();
                    let owing = crate::peers::owing(heard, actors);
                    self.replace_actors(&owing, &what, seconds)?;
                }
                Err(e) => return Err(e.into()),
            }
        }
        self.stats.t_rollout += t.elapsed().as_secs_f64();
        Ok(self.free_pending.drain(..per_cycle).collect())
    }

    /// Between two of the cycle's updates: take in received episodes (the actors keep
    /// publishing; the subscriber's buffer must not overflow while the learner updates) and
    /// send a new target distribution if it changed.
    pub(crate) fn between_updates(
        &mut self,
        ports: &Ports,
        sent: &mut Option<(u64, u64)>,
    ) -> Result<(), RoleError> {
        ports.greet(ports.ipc.poll(&ports.listener)?);
        self.drain_free(ports)?;
        self.publish_pool(ports, sent)
    }

    /// Read the reward-trainer's news and send a new target distribution when the goal book or
    /// the epoch changed (`sent` remembers the last one sent).
    fn publish_pool(
        &mut self,
        ports: &Ports,
        sent: &mut Option<(u64, u64)>,
    ) -> Result<(), RoleError> {
        self.refresh(ports).map_err(RoleError::crash)?;
        if *sent != Some((self.trainer.book.version, self.c.epoch)) {
            ports.send_order(self.c.cycle, &self.free_order())?;
            *sent = Some((self.trainer.book.version, self.c.epoch));
        }
        Ok(())
    }

    /// The free-running order: actors draw from the target distribution themselves. The
    /// reward-trainer decides the onset: imagined goals exist only after it.
    fn free_order(&self) -> Order {
        Order::Free {
            incarnation: self.incarnation,
            epoch: self.c.epoch,
            actors: self.cfg.run.actors as u32,
            pool: self.target_pool(true),
        }
    }

    /// Move received episodes into the pending queue, keeping at most
    /// `run.free_pending_cycles` cycles of them (the newest).
    pub(crate) fn drain_free(&mut self, ports: &Ports) -> Result<(), RoleError> {
        let check = &self.check;
        let pending = &mut self.free_pending;
        ports.episodes.drain(|m| {
            if check.accept_with(m, crate::replay::storable) {
                pending.push_back(Box::new(*m));
            }
        })?;
        check.too_many()?;
        let cap = self.cfg.run.episodes_per_cycle() * self.cfg.run.free_pending_cycles;
        while self.free_pending.len() > cap {
            self.free_pending.pop_front();
            self.c.skipped += 1;
        }
        Ok(())
    }
}
