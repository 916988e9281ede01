//! `coordinator view`: the live arena in a browser. The [`Hub`] takes the run's
//! telemetry ([`protocol::telemetry`], checked on the way in) and the processes'
//! liveliness, keeps what a page opened late needs (the last arena, every
//! agent's last status, the whole learning curve, the faults, who is alive) and
//! hands every update to the pages as server-sent events; [`server`] is the web
//! server around it and the zenoh feed into it. The page itself (`index.html`,
//! `view.js`) is embedded in the binary: no CDN, no build step.

pub mod local;
pub mod server;

use std::collections::BTreeMap;
use std::sync::Mutex;

use protocol::keys::{self, Key, Role, Who};
use protocol::telemetry::{self, AgentStatus, Arena, CurveRow, FaultEvent};
use serde::Serialize;
use serde_json::Value;
use tokio::sync::broadcast;

/// Faults kept for a page opened late (the newest).
const KEPT_FAULTS: usize = 500;

/// One update for the pages: an SSE event named `kind` with JSON `data`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Update {
    /// `arena`, `agent`, `iteration`, `fault`, `alive` or `hello`.
    pub kind: &'static str,
    /// The message, as the telemetry has it (or the liveliness change).
    pub data: Value,
}

/// What a page opened late is sent first.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Snapshot {
    /// The run watched.
    pub run: String,
    /// The last arena.
    pub arena: Option<Value>,
    /// Every agent's last status, by robot.
    pub agents: BTreeMap<u16, Value>,
    /// The learning curve so far.
    pub curve: Vec<Value>,
    /// The newest faults, oldest first.
    pub faults: Vec<Value>,
    /// Liveliness by process (`role/id` in JSON).
    pub alive: BTreeMap<Who, bool>,
    /// Telemetry messages refused (not JSON of the documented shape, another
    /// version, or a key of no telemetry kind).
    pub refused: u64,
}

impl Snapshot {
    /// The snapshot as the updates that rebuild it on a fresh page.
    pub fn updates(&self) -> Vec<Update> {
        let mut out = vec![Update {
            kind: "hello",
            data: serde_json::json!({"run": self.run, "refused": self.refused}),
        }];
        for (who, up) in &self.alive {
            out.push(alive_update(*who, *up));
        }
        out.extend(self.arena.iter().map(|a| Update {
            kind: "arena",
            data: a.clone(),
        }));
        out.extend(self.agents.values().map(|a| Update {
            kind: "agent",
            data: a.clone(),
        }));
        out.extend(self.curve.iter().map(|c| Update {
            kind: "iteration",
            data: c.clone(),
        }));
        out.extend(self.faults.iter().map(|f| Update {
            kind: "fault",
            data: f.clone(),
        }));
        out
    }
}

fn alive_update(who: Who, up: bool) -> Update {
    Update {
        kind: "alive",
        data: serde_json::json!({"role": who.role.name(), "id": who.id, "alive": up}),
    }
}

/// The telemetry of one run, for every page that watches it.
pub struct Hub {
    run: String,
    state: Mutex<Snapshot>,
    tx: broadcast::Sender<Update>,
}

impl Hub {
    /// The hub of run `run`.
    pub fn new(run: &str) -> Hub {
        Hub {
            run: run.to_string(),
            state: Mutex::new(Snapshot {
                run: run.to_string(),
                ..Snapshot::default()
            }),
            tx: broadcast::channel(1024).0,
        }
    }

    /// The run watched.
    pub fn run(&self) -> &str {
        &self.run
    }

    /// What a page opened now is sent first, and the updates after it (none
    /// lost in between: both are taken under one lock).
    pub fn join(&self) -> (Vec<Update>, broadcast::Receiver<Update>) {
        let state = self.state.lock().expect("not poisoned");
        (state.updates(), self.tx.subscribe())
    }

    /// The state now (for `GET /state`).
    pub fn snapshot(&self) -> Snapshot {
        self.state.lock().expect("not poisoned").clone()
    }

    /// A telemetry sample on `key`; refused (and counted) unless it is a
    /// telemetry message of its key's kind, of this version, for this run.
    pub fn telemetry(&self, key: &str, payload: &[u8]) -> Result<(), String> {
        let update = self.check(key, payload);
        let mut state = self.state.lock().expect("not poisoned");
        let update = match update {
            Ok(u) => u,
            Err(e) => {
                state.refused += 1;
                return Err(e);
            }
        };
        match update.kind {
            "arena" => state.arena = Some(update.data.clone()),
            "agent" => {
                let robot = update.data["robot"].as_u64().unwrap_or(0) as u16;
                state.agents.insert(robot, update.data.clone());
            }
            "iteration" => {
                // A row again (a coordinator that attached replays them): replace it.
                let it = update.data["iteration"].as_u64();
                state.curve.retain(|c| c["iteration"].as_u64() != it);
                state.curve.push(update.data.clone());
                state
                    .curve
                    .sort_by_key(|c| c["iteration"].as_u64().unwrap_or(0));
            }
            _ => {
                state.faults.push(update.data.clone());
                let over = state.faults.len().saturating_sub(KEPT_FAULTS);
                state.faults.drain(..over);
            }
        }
        let _ = self.tx.send(update);
        Ok(())
    }

    /// A liveliness token of the run appeared (`up`) or went.
    pub fn alive(&self, role: Role, id: u32, up: bool) {
        let who = Who { role, id };
        let mut state = self.state.lock().expect("not poisoned");
        state.alive.insert(who, up);
        let _ = self.tx.send(alive_update(who, up));
    }

    fn check(&self, key: &str, payload: &[u8]) -> Result<Update, String> {
        fn typed<T: serde::de::DeserializeOwned + Serialize>(
            bytes: &[u8],
        ) -> Result<Value, String> {
            let message: T = telemetry::from_json(bytes)?;
            Ok(serde_json::to_value(message).expect("telemetry encodes"))
        }
        let (kind, data) = match keys::parse(&self.run, key) {
            Some(Key::TelemetryArena) => ("arena", typed::<Arena>(payload)?),
            Some(Key::TelemetryAgent(r)) => {
                let data = typed::<AgentStatus>(payload)?;
                if data["robot"].as_u64() != Some(r as u64) {
                    return Err(format!(
                        "a status of robot {} on the key of robot {r}",
                        data["robot"]
                    ));
                }
                ("agent", data)
            }
            Some(Key::TelemetryIteration) => ("iteration", typed::<CurveRow>(payload)?),
            Some(Key::TelemetryFault) => ("fault", typed::<FaultEvent>(payload)?),
            _ => return Err(format!("`{key}` is no telemetry key of run `{}`", self.run)),
        };
        Ok(Update { kind, data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::telemetry::{to_json, AgentState, TELEMETRY_VERSION};

    fn row(iteration: u32, best: f64) -> CurveRow {
        CurveRow {
            v: TELEMETRY_VERSION,
            iteration,
            evaluations: 10 * iteration as u64,
            best,
            mean: best / 2.0,
            worst: 0.0,
            best_so_far: best,
            holders: BTreeMap::new(),
        }
    }

    fn status(robot: u16, state: AgentState) -> AgentStatus {
        AgentStatus {
            v: TELEMETRY_VERSION,
            robot,
            state,
            iteration: 1,
            slot: Some(0),
            particle: Some(robot as u32),
            particles: vec![robot as u32],
            evaluations: 0,
            best_fitness: None,
            timing: None,
            neighbourhoods: Default::default(),
        }
    }

    #[test]
    fn a_late_page_gets_the_curve_the_last_status_of_each_agent_and_who_is_alive() {
        let hub = Hub::new("r");
        hub.alive(Role::Agent, 1, true);
        hub.telemetry("swarm/r/telemetry/iteration", &to_json(&row(2, 0.5)))
            .unwrap();
        hub.telemetry("swarm/r/telemetry/iteration", &to_json(&row(1, 0.25)))
            .unwrap();
        for state in [AgentState::Evaluating, AgentState::Waiting] {
            hub.telemetry("swarm/r/telemetry/agent/1", &to_json(&status(1, state)))
                .unwrap();
        }
        hub.alive(Role::Agent, 1, false);
        let (first, _) = hub.join();
        let kinds: Vec<&str> = first.iter().map(|u| u.kind).collect();
        assert_eq!(kinds, ["hello", "alive", "agent", "iteration", "iteration"]);
        assert_eq!(
            first[1].data,
            serde_json::json!({"role": "agent", "id": 1, "alive": false})
        );
        assert_eq!(first[2].data["state"], "waiting");
        // The curve in iteration order, whatever order the rows came in.
        assert_eq!(first[3].data["iteration"], 1);
        assert_eq!(first[4].data["iteration"], 2);
    }

    #[test]
    fn a_pages_updates_follow_its_snapshot_without_a_gap() {
        let hub = Hub::new("r");
        let (_, mut rx) = hub.join();
        hub.telemetry("swarm/r/telemetry/iteration", &to_json(&row(1, 0.25)))
            .unwrap();
        let u = rx.try_recv().unwrap();
        assert_eq!((u.kind, u.data["best"].as_f64()), ("iteration", Some(0.25)));
    }

    #[test]
    fn malformed_foreign_and_mislabelled_telemetry_is_refused_and_counted() {
        let hub = Hub::new("r");
        let (_, mut rx) = hub.join();
        let good = to_json(&status(3, AgentState::Done));
        assert!(hub
            .telemetry("swarm/r/telemetry/agent/3", b"{not json")
            .is_err());
        assert!(hub.telemetry("swarm/r/telemetry/agent/4", &good).is_err());
        assert!(hub
            .telemetry("swarm/other/telemetry/agent/3", &good)
            .is_err());
        assert!(hub.telemetry("swarm/r/telemetry/iteration", &good).is_err());
        assert!(hub.telemetry("swarm/r/report/3", &good).is_err());
        let mut old = status(3, AgentState::Done);
        old.v = TELEMETRY_VERSION + 1;
        assert!(hub
            .telemetry("swarm/r/telemetry/agent/3", &to_json(&old))
            .is_err());
        assert_eq!(hub.snapshot().refused, 6);
        assert!(hub.snapshot().agents.is_empty());
        assert!(rx.try_recv().is_err(), "nothing refused reaches a page");
        hub.telemetry("swarm/r/telemetry/agent/3", &good).unwrap();
        assert_eq!(rx.try_recv().unwrap().kind, "agent");
    }

    #[test]
    fn only_the_newest_faults_are_kept() {
        let hub = Hub::new("r");
        for i in 0..KEPT_FAULTS + 5 {
            let f = FaultEvent {
                v: TELEMETRY_VERSION,
                source: "world".into(),
                kind: "agent_lost".into(),
                robot: None,
                detail: format!("{i}"),
            };
            hub.telemetry("swarm/r/telemetry/fault", &to_json(&f))
                .unwrap();
        }
        let faults = hub.snapshot().faults;
        assert_eq!(faults.len(), KEPT_FAULTS);
        assert_eq!(faults[0]["detail"], "5");
    }
}
