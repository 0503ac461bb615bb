//! The learner's epoch, top to bottom, for both schedules (spec §7.7): epoch → cycle →
//! update. Everything a step calls is one function away: the cycle's episodes
//! (`lockstep.rs`: the learner's order and its 12 episodes; `free_running.rs`: 12 of the
//! episodes the actors keep sending), storing them and one update (`train.rs`), the epoch's end
//! (`evaluate.rs`).
//!
//! Boundaries: the state after every cycle is the last boundary, what a stop checkpoints. A
//! stop (SIGTERM or SIGINT) ends the run at the next boundary, or at once inside a wait (the
//! wait is abandoned; the work since the last boundary is redone on resume).

use std::time::Instant;

use imagine_common::config::Schedule;
use imagine_common::exit::RoleError;

use crate::learner::Learner;
use crate::ports::Ports;

impl Learner {
    /// Epochs until `run.epochs`; each: its cycles (episodes → store → updates → publish the
    /// policy), then its end (the reward-trainer's end of epoch → evaluate → record →
    /// checkpoint).
    pub(crate) fn run_epochs(&mut self, ports: &Ports) -> Result<(), RoleError> {
        let free = self.cfg.run.schedule == Schedule::FreeRunning;
        // Free-running: the (goal book, epoch) of the last target distribution sent.
        let mut sent: Option<(u64, u64)> = None;
        // Resumed after an epoch's last cycle but before its row: close it first.
        if self.epoch_end_pending() {
            self.end_epoch(ports)?;
        }
        while self.c.epoch < self.cfg.run.epochs {
            loop {
                let episodes = if free {
                    self.collect_free(ports, &mut sent)?
                } else {
                    let order = self.cycle_order();
                    self.collect_cycle(ports, &order)?
                };
                self.store_cycle(&episodes)?;
                drop(episodes);
                // Free-running, the actors keep publishing while the learner updates: take
                // their episodes in between, so the subscriber's buffer never overflows.
                self.train_cycle(|l| {
                    if free {
                        l.between_updates(ports, &mut sent)
                    } else {
                        Ok(())
                    }
                })?;
                imagine_common::fault::point("learner.cycle");
                self.close_cycle(ports)?;
                if self.epoch_end_pending() {
                    break;
                }
                self.stop_if_requested(ports)?;
            }
            self.end_epoch(ports)?;
            self.stop_if_requested(ports)?;
        }
        Ok(())
    }

    /// The cycle's updates (from `policy.first_update_epoch` on), `between` before each, then
    /// the soft target update.
    pub(crate) fn train_cycle(
        &mut self,
        mut between: impl FnMut(&mut Learner) -> Result<(), RoleError>,
    ) -> Result<(), RoleError> {
        if self.c.epoch < self.cfg.policy.first_update_epoch
            || self.cfg.policy.updates_per_cycle == 0
        {
            return Ok(());
        }
        let t = Instant::now();
        for _ in 0..self.cfg.policy.updates_per_cycle {
            between(self)?;
            self.update_once();
        }
        self.ddpg.soft_update();
        self.stats.t_update += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// The end of every cycle: publish the new policy, count the cycle, and remember the state
    /// as the last boundary.
    fn close_cycle(&mut self, ports: &Ports) -> Result<(), RoleError> {
        self.c.policy_version += 1;
        self.publish_policy(ports)?;
        self.c.cycle += 1;
        self.mark_boundary();
        Ok(())
    }

    /// At a boundary: stop now if a stop was requested.
    fn stop_if_requested(&self, ports: &Ports) -> Result<(), RoleError> {
        if ports.ipc.alive() {
            Ok(())
        } else {
            Err(RoleError::Stopped)
        }
    }
}
