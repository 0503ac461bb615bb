//! The bad-message rule: a receiver validates every message, logs and drops a bad one, and gives
//! up after [`BadStreak::LIMIT`] bad ones **in a row** (a broken peer or one of another build);
//! any good message ends the streak. Messages of another launch of the run are dropped without
//! counting (they are not bad, only stale).

use std::cell::Cell;

/// The bad messages in a row a receiver has seen (a `Cell`, so a receiver shared by reference can
/// count).
#[derive(Debug, Default)]
pub struct BadStreak(Cell<u64>);

/// The streak reached [`BadStreak::LIMIT`]: the receiver gives up (its message names the count).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0} bad messages in a row")]
pub struct TooManyBad(pub u64);

impl BadStreak {
    /// Bad messages in a row after which a receiver gives up.
    pub const LIMIT: u64 = 64;

    /// A good message: the streak ends.
    pub fn good(&self) {
        self.0.set(0);
    }

    /// A bad message: the streak so far (this one included), or [`TooManyBad`] once it reached
    /// the limit.
    pub fn bad(&self) -> Result<u64, TooManyBad> {
        let n = self.0.get() + 1;
        self.0.set(n);
        if n >= BadStreak::LIMIT {
            return Err(TooManyBad(n));
        }
        Ok(n)
    }

    /// The streak now, [`TooManyBad`] when it is at the limit.
    pub fn check(&self) -> Result<(), TooManyBad> {
        match self.0.get() {
            n if n >= BadStreak::LIMIT => Err(TooManyBad(n)),
            _ => Ok(()),
        }
    }

    /// Bad messages in a row so far.
    pub fn get(&self) -> u64 {
        self.0.get()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_good_message_ends_the_streak_and_the_limit_ends_the_receiver() {
        let s = BadStreak::default();
        // Any number of bad messages that never reach the limit in a row pass.
        for _ in 0..10 {
            for k in 1..BadStreak::LIMIT {
                assert_eq!(s.bad(), Ok(k));
            }
            s.good();
            assert_eq!(s.get(), 0);
        }
        assert_eq!(s.check(), Ok(()));
        for _ in 1..BadStreak::LIMIT {
            s.bad().unwrap();
        }
        assert_eq!(s.bad(), Err(TooManyBad(BadStreak::LIMIT)));
        assert_eq!(s.check(), Err(TooManyBad(64)));
        assert_eq!(TooManyBad(64).to_string(), "64 bad messages in a row");
    }
}
