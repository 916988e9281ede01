//! The live view of a local run (`coordinator run --view ADDR` with the local
//! driver): the same telemetry the processes of a distributed run publish, made
//! in this process and handed straight to the [`Hub`]. It wraps the run's own
//! progress display.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::keys;
use protocol::telemetry::to_json;
use protocol::SlotId;
use robot_agent::swarm::block;
use sim_world::World;

use super::Hub;
use crate::run::result::Progress;
use crate::run::rows::IterationRow;

/// A [`Progress`] that also feeds a [`Hub`].
pub struct LocalFeed<'a> {
    inner: &'a dyn Progress,
    hub: Arc<Hub>,
    robots: u32,
    population: u32,
    every: Duration,
    /// The slot whose world the view follows, and when it last sent it.
    followed: Mutex<(Option<SlotId>, Option<Instant>)>,
    best_so_far: Mutex<f64>,
}

impl<'a> LocalFeed<'a> {
    /// Feeds `hub` with the arena at most `hz` times a second, and every
    /// iteration's row, around `inner`.
    pub fn new(
        inner: &'a dyn Progress,
        hub: Arc<Hub>,
        robots: u32,
        population: u32,
        hz: f64,
    ) -> LocalFeed<'a> {
        LocalFeed {
            inner,
            hub,
            robots,
            population,
            every: Duration::from_secs_f64(1.0 / hz.max(0.01)),
            followed: Mutex::new((None, None)),
            best_so_far: Mutex::new(f64::NEG_INFINITY),
        }
    }
}

impl Progress for LocalFeed<'_> {
    fn start(&self, total: u64, what: &str) {
        self.inner.start(total, what);
    }
    fn advance(&self, n: u64) {
        self.inner.advance(n);
    }
    fn finish(&self) {
        self.inner.finish();
    }

    fn iteration(&self, row: &IterationRow) {
        self.inner.iteration(row);
        let mut best = self.best_so_far.lock().expect("not poisoned");
        let mut curve = crate::run::rows::curve_row(row, *best, &[]);
        *best = curve.best_so_far;
        // Without faults each agent holds its block all run long.
        curve.holders = (0..self.robots)
            .map(|r| (r as u16, block(self.population, self.robots, r).collect()))
            .collect();
        let key = keys::telemetry::iteration(self.hub.run());
        let _ = self.hub.telemetry(&key, &to_json(&curve));
    }

    fn world(&self, slot: SlotId, world: &World) {
        let mut f = self.followed.lock().expect("not poisoned");
        let since = f.1.map(|t| t.elapsed());
        let due = since.is_none_or(|s| s >= self.every);
        // One slot at a time (slots may run on several threads): another one
        // is taken up only once the followed one has gone quiet.
        let ours = f.0.is_none_or(|s| s == slot) || since.is_none_or(|s| s >= 2 * self.every);
        if !(due && ours) {
            return;
        }
        *f = (Some(slot), Some(Instant::now()));
        drop(f);
        let key = keys::telemetry::arena(self.hub.run());
        let _ = self.hub.telemetry(&key, &to_json(&world.telemetry()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::local::{run_learning, LocalOptions, Silent};
    use crate::RunConfig;

    #[test]
    fn a_local_run_feeds_the_view_its_curve_and_arenas_and_the_same_result() {
        let mut config = RunConfig {
            robots: 2,
            ..RunConfig::default()
        };
        config.pso.population = 4;
        config.pso.iterations = 3;
        config.eval_span_s = 2.0;
        config.final_evaluations = 1;
        config.final_span_s = 1.0;
        config.validate().unwrap();
        let hub = Arc::new(Hub::new("local"));
        // A rate high enough that a short run sends many arenas.
        let feed = LocalFeed::new(&Silent, hub.clone(), 2, 4, 1e6);
        let (_, mut rx) = hub.join();
        let watched = run_learning(&config, &LocalOptions::default(), &feed);
        let plain = run_learning(&config, &LocalOptions::default(), &Silent);
        assert_eq!(
            watched.best_weights, plain.best_weights,
            "watching changed the run"
        );
        assert_eq!(watched.final_fitness, plain.final_fitness);
        let snapshot = hub.snapshot();
        assert_eq!(snapshot.refused, 0);
        let curve: Vec<f64> = snapshot
            .curve
            .iter()
            .map(|c| c["best"].as_f64().unwrap())
            .collect();
        let rows: Vec<f64> = plain.iterations.iter().map(|r| r.best_fitness).collect();
        assert_eq!(curve, rows);
        assert_eq!(snapshot.curve[0]["holders"]["1"], serde_json::json!([2, 3]));
        let mut arenas = 0;
        while let Ok(u) = rx.try_recv() {
            if u.kind == "arena" {
                arenas += 1;
                assert_eq!(u.data["robots"].as_array().unwrap().len(), 2);
            }
        }
        assert!(arenas > 10, "only {arenas} arenas");
    }
}
