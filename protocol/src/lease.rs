//! The liveliness lease's rules that every process keeps, pure so that the
//! in-process test bed keeps them too: the default lease, and the
//! [`PauseDetector`] by which a process notices that it was stopped for so long
//! that the others have declared it dead.

use std::time::Duration;

/// The default liveliness lease of every process (`--lease-ms`): a hung peer is
/// declared dead this long after it stopped answering.
pub const DEFAULT_LEASE: Duration = Duration::from_millis(1000);

/// Notices that this process was stopped (SIGSTOP, a frozen machine) for a
/// liveliness lease or longer: the others declare a peer dead once they have
/// heard nothing from it for a lease, so by then they have gone on without it
/// and it must not carry on as if nothing happened. (It was twice the lease,
/// for a busy machine that holds a process's event loop for about a lease
/// without anyone declaring it dead; but a process stopped between one and two
/// leases was declared dead without noticing, and held particles the others
/// had adopted. `bus::PauseGuard` now tells a held loop from a stopped process
/// by a thread of its own.) Pure: give it the time of each of a regular
/// timer's ticks (`bus::PauseGuard` is that timer).
#[derive(Debug, Clone)]
pub struct PauseDetector {
    last: Option<Duration>,
    limit: Duration,
}

impl PauseDetector {
    /// A detector for a process announcing `lease_ms`.
    pub fn new(lease_ms: u64) -> PauseDetector {
        PauseDetector {
            last: None,
            limit: Duration::from_millis(lease_ms.max(100)),
        }
    }

    /// The shortest gap between ticks that is a pause: the lease.
    pub fn limit(&self) -> Duration {
        self.limit
    }

    /// One tick at `now`: `Err(gap)` if the last tick was the limit or longer
    /// ago. The first tick only starts the clock.
    pub fn tick(&mut self, now: Duration) -> Result<(), Duration> {
        let gap = self.last.map(|l| now.saturating_sub(l));
        self.last = Some(now);
        match gap {
            Some(g) if g >= self.limit => Err(g),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pause_of_a_lease_or_longer_is_noticed_once() {
        let mut p = PauseDetector::new(1000);
        let ms = Duration::from_millis;
        assert_eq!(p.tick(ms(0)), Ok(()));
        assert_eq!(p.tick(ms(100)), Ok(()));
        // Held for less than a lease: the others still count it alive.
        assert_eq!(p.tick(ms(1050)), Ok(()));
        // Stopped for 1.5 leases: declared dead, so it must notice.
        assert_eq!(p.tick(ms(2550)), Err(ms(1500)));
        assert_eq!(p.tick(ms(2650)), Ok(()));
        assert_eq!(p.tick(ms(3650)), Err(ms(1000)));
    }
}
