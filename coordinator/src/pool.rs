//! The one worker pool: slots of an iteration, runs of a benchmark, runs of a
//! sweep. Items are handed out in order to `threads` threads; results come back
//! in item order whatever the thread count, so a result never depends on it.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Runs `job` on every item on `threads` threads (1: in order on this thread),
/// each thread with its own state from `init` (a world to simulate in, say);
/// returns the results in item order, or the first error, after which no new
/// item is started.
pub fn try_map<T, S, R, E>(
    items: &[T],
    threads: usize,
    init: impl Fn() -> S + Sync,
    job: impl Fn(&mut S, &T) -> Result<R, E> + Sync,
) -> Result<Vec<R>, E>
where
    T: Sync,
    R: Send,
    E: Send,
{
    let threads = threads.clamp(1, items.len().max(1));
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    let failure: Mutex<Option<E>> = Mutex::new(None);
    let failed = AtomicBool::new(false);
    let next = AtomicUsize::new(0);
    let worker = || {
        let mut state = init();
        while !failed.load(Ordering::Relaxed) {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(i) else { break };
            match job(&mut state, item) {
                Ok(r) => results.lock().expect("no worker panics holding it")[i] = Some(r),
                Err(e) => {
                    failed.store(true, Ordering::Relaxed);
                    failure
                        .lock()
                        .expect("no worker panics holding it")
                        .get_or_insert(e);
                }
            }
        }
    };
    if threads == 1 {
        worker();
    } else {
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(worker);
            }
        });
    }
    if let Some(e) = failure.into_inner().expect("no worker panicked") {
        return Err(e);
    }
    Ok(results
        .into_inner()
        .expect("no worker panicked")
        .into_iter()
        .map(|r| r.expect("without a failure every item ran"))
        .collect())
}

/// [`try_map`] for jobs that cannot fail.
pub fn map<T, S, R>(
    items: &[T],
    threads: usize,
    init: impl Fn() -> S + Sync,
    job: impl Fn(&mut S, &T) -> R + Sync,
) -> Vec<R>
where
    T: Sync,
    R: Send,
{
    match try_map(items, threads, init, |s, t| {
        Ok::<R, std::convert::Infallible>(job(s, t))
    }) {
        Ok(v) => v,
        Err(never) => match never {},
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_item_order_for_any_thread_count() {
        let items: Vec<u64> = (0..200).collect();
        let want: Vec<u64> = items.iter().map(|i| i * i).collect();
        for threads in [1, 2, 3, 8, 500] {
            assert_eq!(map(&items, threads, || (), |_, i| i * i), want);
        }
        assert!(map(&Vec::<u8>::new(), 4, || (), |_, i| *i).is_empty());
    }

    #[test]
    fn each_thread_keeps_its_own_state() {
        // Each worker counts the items it ran.
        let items: Vec<u32> = (0..50).collect();
        let count = |n: &mut u32, _: &u32| {
            *n += 1;
            *n
        };
        assert_eq!(map(&items, 1, || 0u32, count), (1..=50).collect::<Vec<_>>());
        // With 4 workers, each first item sees a fresh state: 1 to 4 of them.
        let seen = map(&items, 4, || 0u32, count);
        let firsts = seen.iter().filter(|n| **n == 1).count();
        assert!((1..=4).contains(&firsts), "{seen:?}");
    }

    #[test]
    fn the_first_error_is_returned_and_stops_new_items() {
        let items: Vec<u32> = (0..1000).collect();
        let ran = AtomicUsize::new(0);
        // Items after the failing one wait for it to fail: a worker that the
        // scheduler holds back with item 10 cannot let the other run them all.
        let failed = std::sync::atomic::AtomicBool::new(false);
        let r = try_map(
            &items,
            2,
            || (),
            |_, i| {
                ran.fetch_add(1, Ordering::Relaxed);
                if *i == 10 {
                    failed.store(true, Ordering::SeqCst);
                    Err(format!("item {i}"))
                } else {
                    while *i > 10 && !failed.load(Ordering::SeqCst) {
                        std::thread::yield_now();
                    }
                    Ok(*i)
                }
            },
        );
        assert_eq!(r, Err("item 10".to_string()));
        assert!(ran.load(Ordering::Relaxed) < 1000);
    }
}
