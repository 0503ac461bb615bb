//! A cycle's episodes in the lock-step schedule (the default, faithful one; spec §7.7): the
//! learner decides every cycle's targets and seeds, so a run is reproducible from its seed and
//! independent of the number of actor processes. The loop around it: `epoch.rs`.

use std::time::Instant;

use imagine_common::exit::RoleError;
use imagine_common::ipc::WaitError;
use imagine_common::wire::{EpisodeMsg, Order, SlotOrder};
use imagine_env::rng::Rng;

use crate::learner::Learner;
use crate::ports::Ports;

impl Learner {
    /// The order of the next cycle (spec §7.6): its targets (all imagined or all known, per
    /// cycle; imagined only while imagination is active), each logical worker's exploit flag,
    /// and each slot's seed (from the cycle and the slot only, so results do not depend on
    /// which actor runs it).
    pub(crate) fn cycle_order(&mut self) -> Order {
        let per_worker = self.cfg.run.episodes_per_worker;
        let active = self.cfg.imagination.active(self.c.epoch);
        let targets = self
            .target_pool(active)
            .draw(self.cfg.run.episodes_per_cycle(), &mut self.c.rng);
        let exploit: Vec<bool> = (0..self.cfg.run.logical_workers)
            .map(|_| self.c.rng.bernoulli(self.cfg.policy.p_exploit))
            .collect();
        let slots = targets
            .into_iter()
            .enumerate()
            .map(|(k, t)| SlotOrder {
                slot: k as u32,
                goal_id: t.id,
                goal: t.text,
                embedding: t.embedding,
                exploit: exploit[k / per_worker],
                seed: Rng::derive(self.cfg.run.seed, (self.c.cycle << 8) | k as u64).next_u64(),
            })
            .collect();
        Order::Cycle {
            incarnation: self.incarnation,
            cycle: self.c.cycle,
            epoch: self.c.epoch,
            policy_version: self.c.policy_version,
            actors: self.cfg.run.actors as u32,
            slots,
        }
    }

    /// Publish the order, then wait for every slot's episode and for the reward-trainer to
    /// have ingested the cycle. Episodes arrive in any order; they are returned in slot order.
    pub(crate) fn collect_cycle(
        &mut self,
        ports: &Ports,
        order: &Order,
    ) -> Result<Vec<Box<EpisodeMsg>>, RoleError> {
        let t0 = Instant::now();
        ports.send_order(self.c.cycle, order)?;
        let per_cycle = self.cfg.run.episodes_per_cycle();
        let cycle = self.c.cycle;
        let mut got: Vec<Option<Box<EpisodeMsg>>> = (0..per_cycle).map(|_| None).collect();
        let what = format!("the episodes of cycle {cycle}");
        let deadline = self.deadlines.cycle;
        // A second wait after the actors that owe episodes were replaced (peers.rs).
        for replaced in [false, true] {
            let check = &self.check;
            let waited = ports
                .ipc
                .wait_for(&ports.listener, &what, deadline, |woken| {
                    ports.greet(woken);
                    ports.episodes.drain(|m| {
                        // Every episode is checked first, even one of an older cycle (a malformed
                        // message is counted and logged whatever its cycle field says); a duplicate
                        // from a restarted actor, or an older cycle's episode, is then skipped.
                        if check.accept_with(m, crate::replay::storable) && m.cycle == cycle {
                            got[m.slot as usize] = Some(Box::new(*m));
                        }
                    })?;
                    check.too_many()?;
                    Ok(got.iter().all(|e| e.is_some()).then_some(()))
                });
            match waited {
                Ok(()) => break,
                Err(WaitError::Deadline { seconds, .. }) if !replaced => {
                    let owing =
                        crate::peers::owing(got.iter().map(Option::is_some), self.cfg.run.actors);
                    self.replace_actors(&owing, &what, seconds)?;
                }
                Err(e) => return Err(e.into()),
            }
        }
        self.stats.t_rollout += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let what = format!("the reward-trainer's report of cycle {cycle}");
        ports
            .ipc
            .wait_for(&ports.listener, &what, self.deadlines.cycle, |woken| {
                ports.greet(woken);
                self.refresh(ports).map_err(WaitError::Other)?;
                // The next cycle's targets come from the book this status names, so that book
                // must be here too (`trainer_news` reads the status first for this).
                let ingested = self.trainer.status.cycle.is_some_and(|c| c >= cycle);
                let book_here = self.trainer.book.version >= self.trainer.status.goal_book_version;
                Ok((ingested && book_here).then_some(()))
            })?;
        self.stats.t_trainer += t1.elapsed().as_secs_f64();
        Ok(got.into_iter().map(|e| e.expect("all slots")).collect())
    }
}
