//! Telemetry: JSON for outside clients (a Python notebook, the zenoh command-line
//! tools, a dashboard) and for `coordinator view`. It is published on its own keys
//! under `swarm/<run>/telemetry/` ([`crate::keys::telemetry`]) with congestion
//! control *drop*, and is never read by the swarm itself: losing it changes no
//! result. Every message carries `"v"` ([`TELEMETRY_VERSION`]); fields are only
//! ever added within a version. README.md, "Telemetry", lists every field.
//!
//! | key | from | when |
//! |---|---|---|
//! | `telemetry/arena` | `sim-world` | at most `--telemetry-hz` (10) times a wall-clock second |
//! | `telemetry/agent/<id>` | `robot-agent` | when its state changes (at most 10 Hz, the last one always) |
//! | `telemetry/iteration` | `coordinator` | each iteration of the learning curve, as it completes |
//! | `telemetry/fault` | any | each fault as it is seen |

use std::collections::BTreeMap;

use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::agent_to_coordinator::TickTiming;
use crate::ids::{ParticleId, RobotId};

/// Version of the telemetry's JSON; bump it when a field changes meaning or goes.
pub const TELEMETRY_VERSION: u32 = 1;

/// The arena at one tick (`telemetry/arena`, from the world).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Arena {
    /// [`TELEMETRY_VERSION`].
    pub v: u32,
    /// The world's tick (control periods since the run started).
    pub tick: u64,
    /// Simulated seconds since the run started.
    pub sim_time_s: f64,
    /// Side of the square arena, m; the origin is its centre, x to the right, y up.
    pub arena_side_m: f64,
    /// Body radius of a robot, m.
    pub robot_radius_m: f64,
    /// Reach of an IR sensor, m.
    pub sensor_range_m: f64,
    /// The IR sensors on a body, in the robot's frame (x forward, y left).
    pub sensors: Vec<SensorMount>,
    /// Every robot, by id.
    pub robots: Vec<RobotView>,
    /// The radio's range, m, when the swarm's neighbours are those in radio
    /// range (`pso.topology = "range"`, SPEC §9.2); `null` without a radio.
    #[serde(default)]
    pub radio_range_m: Option<f64>,
}

/// Where one IR sensor sits on the body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorMount {
    /// Forward offset from the centre, m.
    pub x: f64,
    /// Leftward offset from the centre, m.
    pub y: f64,
    /// Direction it looks, degrees anticlockwise from the heading.
    pub direction_deg: f64,
}

/// One robot as the world sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotView {
    /// Robot id.
    pub id: RobotId,
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Heading, rad anticlockwise from +x.
    pub heading: f64,
    /// Measured wheel speeds [left, right], m/s.
    pub wheels: [f64; 2],
    /// The IR readings (0..4095, higher is nearer), one per sensor.
    pub ir: Vec<f64>,
    /// Whether its agent is alive (a dead one's body stays as an obstacle).
    pub alive: bool,
    /// Whether its robot is away, out of the arena (it left, and may come
    /// back; SPEC §9.3): not drawn, no obstacle.
    #[serde(default)]
    pub away: bool,
    /// The robots its radio hears now, by id (SPEC §9.2; empty without a
    /// radio): a best it publishes now reaches exactly these.
    #[serde(default)]
    pub hears: Vec<RobotId>,
}

/// What an agent is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentState {
    /// Evaluating a particle's candidate controller.
    Evaluating,
    /// A real body driving the avoider before an evaluation, to get clear.
    Recovering,
    /// Evaluating the best controller in the final test.
    Testing,
    /// Waiting for its ring neighbours' bests (or the world).
    Waiting,
    /// Every evaluation done: waiting for a coordinator to collect the results.
    Done,
}

/// One agent's state (`telemetry/agent/<id>`, from that agent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentStatus {
    /// [`TELEMETRY_VERSION`].
    pub v: u32,
    /// Robot id.
    pub robot: RobotId,
    /// What it does now.
    pub state: AgentState,
    /// The iteration under way (1-based; `iterations + 1` in the final test).
    pub iteration: u32,
    /// The evaluation slot in progress or next, within its iteration.
    pub slot: Option<u32>,
    /// The particle under evaluation (`None` in the final test or between jobs).
    pub particle: Option<ParticleId>,
    /// The particles it holds: its own block and any adopted ones.
    pub particles: Vec<ParticleId>,
    /// Evaluations done so far.
    pub evaluations: u64,
    /// The best personal-best fitness among its particles, once one is known.
    pub best_fitness: Option<f64>,
    /// How its control ticks keep time (a real-time body only).
    pub timing: Option<TickTiming>,
    /// Each held particle's neighbourhood size at its last move (the particle
    /// counted): 3 on a ring, Np with `global`, its robot's particles and the
    /// ones heard within the time to live with `range`. Keys are particle ids
    /// (strings in JSON); a particle not moved yet is not listed.
    #[serde(default)]
    pub neighbourhoods: BTreeMap<ParticleId, u32>,
}

/// One row of the learning curve (`telemetry/iteration`, from the coordinator),
/// as `iterations.csv` has it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// [`TELEMETRY_VERSION`].
    pub v: u32,
    /// The iteration (1-based).
    pub iteration: u32,
    /// Evaluations of the whole swarm so far.
    pub evaluations: u64,
    /// Best personal-best fitness of the population.
    pub best: f64,
    /// Mean personal-best fitness.
    pub mean: f64,
    /// Worst personal-best fitness.
    pub worst: f64,
    /// The best of every row so far.
    pub best_so_far: f64,
    /// Which robot reported which particles for this iteration (keys are robot
    /// ids, as strings in JSON).
    pub holders: BTreeMap<RobotId, Vec<ParticleId>>,
}

/// A fault as it is seen (`telemetry/fault`, from whoever saw it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// [`TELEMETRY_VERSION`].
    pub v: u32,
    /// Who saw it: `world`, `coordinator` or `agent/<id>`.
    pub source: String,
    /// A short tag: `agent_lost`, `agent_back`, `world_lost`, `world_back`,
    /// `adopted`, `dead_reappeared`.
    pub kind: String,
    /// The robot it is about, if any.
    pub robot: Option<RobotId>,
    /// The sentence a log would print.
    pub detail: String,
}

/// The JSON bytes of a telemetry message.
pub fn to_json<T: Serialize>(message: &T) -> Vec<u8> {
    serde_json::to_vec(message).expect("telemetry encodes as JSON")
}

/// A telemetry message from JSON bytes, refused when it is not JSON of that
/// shape or of another [`TELEMETRY_VERSION`].
pub fn from_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    if bytes.len() > crate::codec::MAX_MESSAGE_BYTES * 4 {
        return Err(format!("{} bytes is too long for telemetry", bytes.len()));
    }
    let value: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| e.to_string())?;
    match value.get("v").and_then(|v| v.as_u64()) {
        Some(v) if v == TELEMETRY_VERSION as u64 => {}
        Some(v) => {
            return Err(format!(
                "telemetry version {v}, expected {TELEMETRY_VERSION}"
            ))
        }
        None => return Err("no telemetry version \"v\"".into()),
    }
    serde_json::from_value(value).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    //! The JSON schema, as README.md documents it: each message decoded into a
    //! plain map, every documented field checked by name and type, and no field
    //! that is not documented.
    use super::*;
    use serde_json::{Map, Value};

    fn plain(bytes: &[u8]) -> Map<String, Value> {
        match serde_json::from_slice::<Value>(bytes).unwrap() {
            Value::Object(m) => m,
            other => panic!("not an object: {other}"),
        }
    }

    /// A documented field: its name and a check of its JSON type.
    type Field = (&'static str, fn(&Value) -> bool);

    /// `fields`: the map must have exactly these.
    fn check(m: &Map<String, Value>, fields: &[Field]) {
        let mut names: Vec<&str> = m.keys().map(|k| k.as_str()).collect();
        names.sort();
        let mut documented: Vec<&str> = fields.iter().map(|f| f.0).collect();
        documented.sort();
        assert_eq!(names, documented, "fields of {m:?}");
        for (name, ok) in fields {
            assert!(
                ok(&m[*name]),
                "field `{name}` has the wrong type: {}",
                m[*name]
            );
        }
    }

    fn num(v: &Value) -> bool {
        v.is_number()
    }
    fn uint(v: &Value) -> bool {
        v.is_u64()
    }
    fn text(v: &Value) -> bool {
        v.is_string()
    }
    fn uint_or_null(v: &Value) -> bool {
        v.is_null() || v.is_u64()
    }
    fn uints(v: &Value) -> bool {
        v.as_array().is_some_and(|a| a.iter().all(Value::is_u64))
    }

    fn arena() -> Arena {
        Arena {
            v: TELEMETRY_VERSION,
            tick: 120,
            sim_time_s: 3.84,
            arena_side_m: 1.0,
            robot_radius_m: 0.0704,
            sensor_range_m: 0.25,
            sensors: vec![SensorMount {
                x: 0.0656,
                y: 0.0155,
                direction_deg: 13.3,
            }],
            robots: vec![RobotView {
                id: 3,
                x: -0.25,
                y: 0.125,
                heading: 1.5,
                wheels: [0.1, -0.05],
                ir: vec![0.0, 512.5, 4095.0],
                alive: true,
                away: false,
                hears: vec![1, 4],
            }],
            radio_range_m: Some(0.3),
        }
    }

    #[test]
    fn the_arena_has_every_documented_field() {
        let bytes = to_json(&arena());
        let m = plain(&bytes);
        check(
            &m,
            &[
                ("v", uint),
                ("tick", uint),
                ("sim_time_s", num),
                ("arena_side_m", num),
                ("robot_radius_m", num),
                ("sensor_range_m", num),
                ("sensors", Value::is_array),
                ("robots", Value::is_array),
                ("radio_range_m", |v| v.is_null() || v.is_number()),
            ],
        );
        check(
            m["sensors"][0].as_object().unwrap(),
            &[("x", num), ("y", num), ("direction_deg", num)],
        );
        let robot = m["robots"][0].as_object().unwrap();
        check(
            robot,
            &[
                ("id", uint),
                ("x", num),
                ("y", num),
                ("heading", num),
                ("wheels", |v| {
                    v.as_array()
                        .is_some_and(|a| a.len() == 2 && a.iter().all(Value::is_number))
                }),
                ("ir", |v| {
                    v.as_array().is_some_and(|a| a.iter().all(Value::is_number))
                }),
                ("alive", Value::is_boolean),
                ("away", Value::is_boolean),
                ("hears", uints),
            ],
        );
        assert_eq!(robot["ir"][1].as_f64(), Some(512.5));
        assert_eq!(from_json::<Arena>(&bytes).unwrap(), arena());
    }

    #[test]
    fn an_agent_status_has_every_documented_field() {
        let mut status = AgentStatus {
            v: TELEMETRY_VERSION,
            robot: 2,
            state: AgentState::Evaluating,
            iteration: 4,
            slot: Some(1),
            particle: Some(9),
            particles: vec![8, 9, 10],
            evaluations: 17,
            best_fitness: Some(0.25),
            timing: None,
            neighbourhoods: BTreeMap::from([(8, 3), (9, 3)]),
        };
        let fields: [Field; 11] = [
            ("v", uint),
            ("robot", uint),
            ("state", text),
            ("iteration", uint),
            ("slot", uint_or_null),
            ("particle", uint_or_null),
            ("particles", uints),
            ("evaluations", uint),
            ("best_fitness", |v| v.is_null() || v.is_number()),
            ("timing", |v| v.is_null() || v.is_object()),
            ("neighbourhoods", |v| {
                v.as_object().is_some_and(|m| {
                    m.values().all(Value::is_u64) && m.keys().all(|k| k.parse::<u32>().is_ok())
                })
            }),
        ];
        let m = plain(&to_json(&status));
        check(&m, &fields);
        assert_eq!(m["state"], "evaluating");
        status.state = AgentState::Waiting;
        status.particle = None;
        status.timing = Some(TickTiming {
            period_s: 0.032,
            ticks: 10,
            ..TickTiming::default()
        });
        let m = plain(&to_json(&status));
        check(&m, &fields);
        assert_eq!(m["state"], "waiting");
        assert!(m["particle"].is_null());
        check(
            m["timing"].as_object().unwrap(),
            &[
                ("period_s", num),
                ("ticks", uint),
                ("mean_late_s", num),
                ("max_late_s", num),
                ("over_period", uint),
                ("skipped", uint),
                ("bus_errors", uint),
                ("recovery_ticks", uint),
            ],
        );
        assert_eq!(from_json::<AgentStatus>(&to_json(&status)).unwrap(), status);
    }

    #[test]
    fn every_agent_state_has_its_documented_name() {
        let names = [
            (AgentState::Evaluating, "evaluating"),
            (AgentState::Recovering, "recovering"),
            (AgentState::Testing, "testing"),
            (AgentState::Waiting, "waiting"),
            (AgentState::Done, "done"),
        ];
        for (state, name) in names {
            assert_eq!(serde_json::to_value(state).unwrap(), name);
        }
    }

    #[test]
    fn a_curve_row_has_every_documented_field() {
        let row = CurveRow {
            v: TELEMETRY_VERSION,
            iteration: 3,
            evaluations: 144,
            best: 0.5,
            mean: 0.25,
            worst: 0.0,
            best_so_far: 0.5,
            holders: BTreeMap::from([(0, vec![0, 1]), (1, vec![2, 3])]),
        };
        let bytes = to_json(&row);
        let m = plain(&bytes);
        check(
            &m,
            &[
                ("v", uint),
                ("iteration", uint),
                ("evaluations", uint),
                ("best", num),
                ("mean", num),
                ("worst", num),
                ("best_so_far", num),
                ("holders", Value::is_object),
            ],
        );
        assert_eq!(m["holders"]["1"], serde_json::json!([2, 3]));
        assert_eq!(from_json::<CurveRow>(&bytes).unwrap(), row);
    }

    #[test]
    fn a_fault_has_every_documented_field() {
        let fault = FaultEvent {
            v: TELEMETRY_VERSION,
            source: "world".into(),
            kind: "agent_lost".into(),
            robot: Some(5),
            detail: "agent 5 lost at tick 300".into(),
        };
        let bytes = to_json(&fault);
        check(
            &plain(&bytes),
            &[
                ("v", uint),
                ("source", text),
                ("kind", text),
                ("robot", uint_or_null),
                ("detail", text),
            ],
        );
        assert_eq!(from_json::<FaultEvent>(&bytes).unwrap(), fault);
    }

    #[test]
    fn another_version_or_a_malformed_message_is_refused() {
        let mut fault = FaultEvent {
            v: TELEMETRY_VERSION + 1,
            source: "world".into(),
            kind: "agent_lost".into(),
            robot: None,
            detail: String::new(),
        };
        let err = from_json::<FaultEvent>(&to_json(&fault)).unwrap_err();
        assert!(err.contains("version"), "{err}");
        fault.v = TELEMETRY_VERSION;
        assert!(from_json::<FaultEvent>(&to_json(&fault)).is_ok());
        assert!(from_json::<FaultEvent>(b"{\"v\":1}").is_err());
        assert!(from_json::<FaultEvent>(b"not json").is_err());
        assert!(from_json::<FaultEvent>(b"[1,2]").is_err());
    }
}
