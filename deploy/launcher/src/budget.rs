//! Restart budgets: at most K restarts of one process kind in any sliding hour, with a back-off
//! of 1, 2, 4, … 60 s between them (docs/processes.md, "The roles' exit statuses").

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The window a budget counts restarts in.
pub const WINDOW: Duration = Duration::from_secs(3600);

/// The longest back-off between two restarts of one kind.
pub const MAX_BACKOFF: Duration = Duration::from_secs(60);

/// One granted restart: its number inside the window (1-based) and how long to wait first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grant {
    /// This restart's number among the restarts of the window (1 = the first).
    pub number: u32,
    /// The back-off before the restart.
    pub delay: Duration,
}

/// The restarts of one process kind over the last [`WINDOW`].
#[derive(Debug)]
pub struct RestartBudget {
    max: u32,
    window: Duration,
    restarts: VecDeque<Instant>,
}

impl RestartBudget {
    /// A budget of `max` restarts per [`WINDOW`].
    pub fn new(max: u32) -> RestartBudget {
        RestartBudget::with_window(max, WINDOW)
    }

    /// A budget of `max` restarts per `window` (tests use short windows).
    pub fn with_window(max: u32, window: Duration) -> RestartBudget {
        RestartBudget {
            max,
            window,
            restarts: VecDeque::new(),
        }
    }

    /// The most restarts the window allows.
    pub fn max(&self) -> u32 {
        self.max
    }

    /// Ask for a restart at `now`: `None` when the window already holds `max` restarts.
    pub fn take(&mut self, now: Instant) -> Option<Grant> {
        while self
            .restarts
            .front()
            .is_some_and(|&t| now.saturating_duration_since(t) >= self.window)
        {
            self.restarts.pop_front();
        }
        if self.restarts.len() as u32 >= self.max {
            return None;
        }
        self.restarts.push_back(now);
        let number = self.restarts.len() as u32;
        Some(Grant {
            number,
            delay: backoff(number),
        })
    }
}

/// The back-off before the `n`-th restart of a window: 1, 2, 4, … s, at most [`MAX_BACKOFF`].
pub fn backoff(n: u32) -> Duration {
    let secs = 1u64
        .checked_shl(n.saturating_sub(1))
        .unwrap_or(u64::MAX)
        .min(MAX_BACKOFF.as_secs());
    Duration::from_secs(secs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_a_minute() {
        let secs: Vec<u64> = (1..=9).map(|n| backoff(n).as_secs()).collect();
        assert_eq!(secs, [1, 2, 4, 8, 16, 32, 60, 60, 60]);
        assert_eq!(backoff(200), MAX_BACKOFF);
    }

    #[test]
    fn a_budget_grants_max_restarts_per_window_then_refuses() {
        let t0 = Instant::now();
        let mut b = RestartBudget::new(3);
        let grants: Vec<Grant> = (0..3)
            .map(|i| b.take(t0 + Duration::from_secs(i)).unwrap())
            .collect();
        assert_eq!(
            grants
                .iter()
                .map(|g| (g.number, g.delay.as_secs()))
                .collect::<Vec<_>>(),
            [(1, 1), (2, 2), (3, 4)]
        );
        assert_eq!(b.take(t0 + Duration::from_secs(10)), None);
        // Refused asks do not count: the window still holds exactly the three restarts.
        assert_eq!(b.take(t0 + Duration::from_secs(3599)), None);
    }

    #[test]
    fn the_window_slides() {
        let t0 = Instant::now();
        let mut b = RestartBudget::new(2);
        b.take(t0).unwrap();
        b.take(t0 + Duration::from_secs(1800)).unwrap();
        assert_eq!(b.take(t0 + Duration::from_secs(3599)), None);
        // An hour after the first restart it leaves the window: one more is allowed, and it is
        // the window's second (back-off 2 s), not a fresh start.
        let g = b.take(t0 + Duration::from_secs(3600)).unwrap();
        assert_eq!((g.number, g.delay), (2, Duration::from_secs(2)));
        assert_eq!(b.take(t0 + Duration::from_secs(3601)), None);
        // After a quiet hour the back-off starts over.
        let g = b.take(t0 + Duration::from_secs(3 * 3600)).unwrap();
        assert_eq!((g.number, g.delay), (1, Duration::from_secs(1)));
    }

    #[test]
    fn a_zero_budget_never_restarts() {
        assert_eq!(RestartBudget::new(0).take(Instant::now()), None);
    }
}
