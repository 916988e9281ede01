//! Zenoh key expressions (ARCHITECTURE.md, Key expressions): every key and key
//! pattern of the swarm is built here, one documented function each, and parsed
//! back here by [`parse`]. Each id fills one chunk, so wildcards such as
//! `swarm/<run>/pso/best/*` work.

use crate::ids::{ParticleId, RobotId};

/// The role of a process, as its liveliness token names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// `sim-world` (or a robot's own world on hardware).
    World,
    /// A `robot-agent`.
    Agent,
    /// The `coordinator`.
    Coordinator,
}

impl Role {
    /// The chunk that names the role in keys.
    pub fn name(self) -> &'static str {
        match self {
            Role::World => "world",
            Role::Agent => "agent",
            Role::Coordinator => "coordinator",
        }
    }

    fn from_name(s: &str) -> Option<Role> {
        match s {
            "world" => Some(Role::World),
            "agent" => Some(Role::Agent),
            "coordinator" => Some(Role::Coordinator),
            _ => None,
        }
    }
}

/// One process of a run: its role and id, as its liveliness token names it;
/// written `role/id` (`agent/3`, `world/0`) in files and telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Who {
    /// Its role.
    pub role: Role,
    /// Its id (the robot of an agent; 0 for the world and the coordinator).
    pub id: u32,
}

impl Who {
    /// The world (there is one).
    pub const WORLD: Who = Who {
        role: Role::World,
        id: 0,
    };
    /// The coordinator (there is one).
    pub const COORDINATOR: Who = Who {
        role: Role::Coordinator,
        id: 0,
    };

    /// The agent of robot `robot`.
    pub fn agent(robot: RobotId) -> Who {
        Who {
            role: Role::Agent,
            id: robot as u32,
        }
    }
}

impl std::fmt::Display for Who {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.role.name(), self.id)
    }
}

impl serde::Serialize for Who {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// A key of a run, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// `swarm/<run>/robot/<id>/obs`.
    Observation(RobotId),
    /// `swarm/<run>/robot/<id>/cmd`.
    Command(RobotId),
    /// `swarm/<run>/pso/best/<particle>`.
    Best(ParticleId),
    /// `swarm/<run>/pso/state/<particle>`.
    State(ParticleId),
    /// `swarm/<run>/report/<id>`.
    Report(RobotId),
    /// `swarm/<run>/final/<id>`.
    Final(RobotId),
    /// `swarm/<run>/history/<id>`.
    History(RobotId),
    /// `swarm/<run>/started/<id>`.
    Started(RobotId),
    /// `swarm/<run>/leave/<id>`.
    Leave(RobotId),
    /// `swarm/<run>/join/<id>`.
    Join(RobotId),
    /// `swarm/<run>/robot/<id>/leave`.
    LeaveRequest(RobotId),
    /// `swarm/<run>/alive/<role>/<id>`.
    Alive(Role, u32),
    /// `swarm/<run>/alive/agent/<id>/back`.
    Back(RobotId),
    /// `swarm/<run>/config`.
    Config,
    /// `swarm/<run>/collected`.
    Collected,
    /// `swarm/<run>/telemetry/arena`.
    TelemetryArena,
    /// `swarm/<run>/telemetry/agent/<id>`.
    TelemetryAgent(RobotId),
    /// `swarm/<run>/telemetry/iteration`.
    TelemetryIteration,
    /// `swarm/<run>/telemetry/fault`.
    TelemetryFault,
}

impl Key {
    /// The key of this kind in run `run`.
    pub fn of(self, run: &str) -> String {
        match self {
            Key::Observation(r) => observation(run, r),
            Key::Command(r) => command(run, r),
            Key::Best(p) => best(run, p),
            Key::State(p) => state(run, p),
            Key::Report(r) => report(run, r),
            Key::Final(r) => final_report(run, r),
            Key::History(r) => history(run, r),
            Key::Started(r) => started(run, r),
            Key::Leave(r) => leave(run, r),
            Key::Join(r) => join(run, r),
            Key::LeaveRequest(r) => leave_request(run, r),
            Key::Alive(role, id) => alive(run, role, id),
            Key::Back(r) => back(run, r),
            Key::Config => config(run),
            Key::Collected => collected(run),
            Key::TelemetryArena => telemetry::arena(run),
            Key::TelemetryAgent(r) => telemetry::agent(run, r),
            Key::TelemetryIteration => telemetry::iteration(run),
            Key::TelemetryFault => telemetry::fault(run),
        }
    }
}

/// Parses a key of run `run`; `None` for a key of another run or of no known
/// kind, or an id that is not a number in range of its type.
pub fn parse(run: &str, key: &str) -> Option<Key> {
    let rest = key
        .strip_prefix("swarm/")?
        .strip_prefix(run)?
        .strip_prefix('/')?;
    let parts: Vec<&str> = rest.split('/').collect();
    let robot = |s: &str| s.parse::<RobotId>().ok();
    let particle = |s: &str| s.parse::<ParticleId>().ok();
    match parts.as_slice() {
        ["robot", id, "obs"] => robot(id).map(Key::Observation),
        ["robot", id, "cmd"] => robot(id).map(Key::Command),
        ["robot", id, "leave"] => robot(id).map(Key::LeaveRequest),
        ["pso", "best", id] => particle(id).map(Key::Best),
        ["pso", "state", id] => particle(id).map(Key::State),
        ["report", id] => robot(id).map(Key::Report),
        ["final", id] => robot(id).map(Key::Final),
        ["history", id] => robot(id).map(Key::History),
        ["started", id] => robot(id).map(Key::Started),
        ["leave", id] => robot(id).map(Key::Leave),
        ["join", id] => robot(id).map(Key::Join),
        ["alive", role, id] => Some(Key::Alive(Role::from_name(role)?, id.parse().ok()?)),
        ["alive", "agent", id, "back"] => robot(id).map(Key::Back),
        ["config"] => Some(Key::Config),
        ["collected"] => Some(Key::Collected),
        ["telemetry", "arena"] => Some(Key::TelemetryArena),
        ["telemetry", "agent", id] => robot(id).map(Key::TelemetryAgent),
        ["telemetry", "iteration"] => Some(Key::TelemetryIteration),
        ["telemetry", "fault"] => Some(Key::TelemetryFault),
        _ => None,
    }
}

/// `swarm/<run>/robot/<id>/obs`: world → agent, the readings of one tick.
pub fn observation(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/robot/{robot}/obs")
}

/// `swarm/<run>/robot/<id>/cmd`: agent → world, wheel speeds and intent.
pub fn command(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/robot/{robot}/cmd")
}

/// Robot `robot`'s notice of a planned leave: `swarm/<run>/leave/<id>`.
pub fn leave(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/leave/{robot}")
}

/// `swarm/<run>/robot/<id>/leave`: `coordinator leave` → agent, a request to
/// leave the run as a planned leave.
pub fn leave_request(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/robot/{robot}/leave")
}

/// A new process of robot `robot` coming back into the run: `swarm/<run>/join/<id>`.
pub fn join(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/join/{robot}")
}

/// `swarm/<run>/pso/best/<particle>`: agent → ring neighbours, a personal best.
pub fn best(run: &str, particle: ParticleId) -> String {
    format!("swarm/{run}/pso/best/{particle}")
}

/// `swarm/<run>/pso/state/<particle>`: agent → any adopter, a full particle state.
pub fn state(run: &str, particle: ParticleId) -> String {
    format!("swarm/{run}/pso/state/{particle}")
}

/// `swarm/<run>/report/<id>`: agent → coordinator, per-iteration summary.
pub fn report(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/report/{robot}")
}

/// `swarm/<run>/final/<id>`: agent → coordinator, the end-of-run report.
pub fn final_report(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/final/{robot}")
}

/// `swarm/<run>/alive/<role>/<id>`: liveliness token of one process.
pub fn alive(run: &str, role: Role, id: u32) -> String {
    format!("swarm/{run}/alive/{}/{id}", role.name())
}

/// `swarm/<run>/alive/agent/<id>/back`: liveliness token of an agent process
/// that came into a run in progress (a rejoin or a join, SPEC §9.3), beside
/// its `alive` token: a process that comes back later learns from it which
/// of the agents it finds came back too, as the others count them.
pub fn back(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/alive/agent/{robot}/back")
}

/// `swarm/<run>/config`: the queryable holding the experiment (served by the
/// coordinator and, once they have it, by every agent, so that a restarted world
/// or coordinator can get it with the coordinator gone).
pub fn config(run: &str) -> String {
    format!("swarm/{run}/config")
}

/// `swarm/<run>/started/<id>`: liveliness token of an agent that has seen the
/// world; a world that finds one is a restart and resumes the run in progress.
pub fn started(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/started/{robot}")
}

/// `swarm/<run>/history/<id>`: an agent's queryable with everything it reported
/// ([`crate::History`]), for a coordinator that attaches to a run in progress.
pub fn history(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/history/{robot}")
}

/// `swarm/<run>/collected`: coordinator → agents, whose final reports it holds
/// ([`crate::Collected`]); a finished agent waits for it before leaving.
pub fn collected(run: &str) -> String {
    format!("swarm/{run}/collected")
}

/// A request for robot `from`'s record number `seq` of the asynchronous
/// schedule (a best or a state) once more, for an agent whose bus lost it:
/// the selector `swarm/<run>/pso/*/*?from=<from>;seq=<seq>`. Every agent's
/// queryables on [`pattern::bests`] and [`pattern::states`] hear it; only
/// the publisher answers, on the record's own key.
pub fn record_request(run: &str, from: RobotId, seq: u32) -> String {
    format!("swarm/{run}/pso/*/*?from={from};seq={seq}")
}

/// The (publisher, number) a record request's parameters (`from=3;seq=62`,
/// as [`record_request`] writes them) ask for; `None` for any other.
pub fn parse_record_request(parameters: &str) -> Option<(RobotId, u32)> {
    let (mut from, mut seq) = (None, None);
    for field in parameters.split(';') {
        match field.split_once('=') {
            Some(("from", v)) if from.is_none() => from = Some(v.parse().ok()?),
            Some(("seq", v)) if seq.is_none() => seq = Some(v.parse().ok()?),
            _ => return None,
        }
    }
    Some((from?, seq?))
}

/// The telemetry keys: JSON for outside clients and the live view
/// ([`crate::telemetry`]); the swarm never reads them.
pub mod telemetry {
    use crate::ids::RobotId;

    /// `swarm/<run>/telemetry/arena`: world → anyone, poses, wheel speeds and
    /// readings at a reduced rate ([`crate::telemetry::Arena`]).
    pub fn arena(run: &str) -> String {
        format!("swarm/{run}/telemetry/arena")
    }

    /// `swarm/<run>/telemetry/agent/<id>`: agent → anyone, what it is doing
    /// ([`crate::telemetry::AgentStatus`]).
    pub fn agent(run: &str, robot: RobotId) -> String {
        format!("swarm/{run}/telemetry/agent/{robot}")
    }

    /// `swarm/<run>/telemetry/iteration`: coordinator → anyone, each row of the
    /// learning curve ([`crate::telemetry::CurveRow`]).
    pub fn iteration(run: &str) -> String {
        format!("swarm/{run}/telemetry/iteration")
    }

    /// `swarm/<run>/telemetry/fault`: anyone → anyone, a fault as it is seen
    /// ([`crate::telemetry::FaultEvent`]).
    pub fn fault(run: &str) -> String {
        format!("swarm/{run}/telemetry/fault")
    }

    /// `swarm/<run>/telemetry/**`: every telemetry message of the run.
    pub fn all(run: &str) -> String {
        format!("swarm/{run}/telemetry/**")
    }
}

/// Key patterns with wildcards, for subscribers and queries.
pub mod pattern {
    use super::Role;

    /// `swarm/<run>/**`: every key of the run.
    pub fn run(run: &str) -> String {
        format!("swarm/{run}/**")
    }

    /// `swarm/<run>/robot/*/obs`: every robot's observations.
    pub fn observations(run: &str) -> String {
        format!("swarm/{run}/robot/*/obs")
    }

    /// `swarm/<run>/robot/*/cmd`: every robot's commands (the world).
    pub fn commands(run: &str) -> String {
        format!("swarm/{run}/robot/*/cmd")
    }

    /// `swarm/<run>/robot/*/leave`: requests to every robot to leave.
    pub fn leave_requests(run: &str) -> String {
        format!("swarm/{run}/robot/*/leave")
    }

    /// Every robot's notice of a planned leave.
    pub fn leaves(run: &str) -> String {
        format!("swarm/{run}/leave/*")
    }

    /// Every robot's coming back.
    pub fn joins(run: &str) -> String {
        format!("swarm/{run}/join/*")
    }

    /// `swarm/<run>/pso/best/*`: every personal best.
    pub fn bests(run: &str) -> String {
        format!("swarm/{run}/pso/best/*")
    }

    /// `swarm/<run>/pso/state/*`: every particle state.
    pub fn states(run: &str) -> String {
        format!("swarm/{run}/pso/state/*")
    }

    /// `swarm/<run>/report/*`: every agent's iteration reports.
    pub fn reports(run: &str) -> String {
        format!("swarm/{run}/report/*")
    }

    /// `swarm/<run>/final/*`: every agent's final report.
    pub fn finals(run: &str) -> String {
        format!("swarm/{run}/final/*")
    }

    /// `swarm/<run>/history/*`: every agent's history queryable.
    pub fn histories(run: &str) -> String {
        format!("swarm/{run}/history/*")
    }

    /// `swarm/<run>/started/*`: the started tokens of every agent.
    pub fn started(run: &str) -> String {
        format!("swarm/{run}/started/*")
    }

    /// `swarm/<run>/alive/**`: every liveliness token of the run.
    pub fn alive(run: &str) -> String {
        format!("swarm/{run}/alive/**")
    }

    /// `swarm/<run>/alive/<role>/*`: the liveliness tokens of one role.
    pub fn alive_of(run: &str, role: Role) -> String {
        format!("swarm/{run}/alive/{}/*", role.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_request_names_its_publisher_and_number_and_nothing_else_parses_as_one() {
        let selector = record_request("r1", 3, 62);
        let (key, params) = selector.split_once('?').unwrap();
        assert_eq!(key, "swarm/r1/pso/*/*");
        assert_eq!(parse_record_request(params), Some((3, 62)));
        for bad in [
            "",
            "from=3",
            "seq=62",
            "from=3;seq=x",
            "from=-1;seq=2",
            "from=3;seq=62;x=1",
            "from=3;from=4;seq=1",
            "from=70000;seq=1",
        ] {
            assert_eq!(parse_record_request(bad), None, "{bad}");
        }
    }

    #[test]
    fn every_id_fills_its_own_chunk() {
        assert_eq!(observation("r1", 3), "swarm/r1/robot/3/obs");
        assert_eq!(command("r1", 3), "swarm/r1/robot/3/cmd");
        assert_eq!(best("r1", 42), "swarm/r1/pso/best/42");
        assert_eq!(state("r1", 42), "swarm/r1/pso/state/42");
        assert_eq!(report("r1", 7), "swarm/r1/report/7");
        assert_eq!(alive("r1", Role::Agent, 7), "swarm/r1/alive/agent/7");
        assert_eq!(config("r1"), "swarm/r1/config");
        assert_eq!(started("r1", 2), "swarm/r1/started/2");
        assert_eq!(back("r1", 2), "swarm/r1/alive/agent/2/back");
        assert_eq!(history("r1", 2), "swarm/r1/history/2");
        assert_eq!(collected("r1"), "swarm/r1/collected");
    }

    #[test]
    fn every_key_parses_back_to_what_built_it() {
        let all = [
            Key::Observation(3),
            Key::Command(65535),
            Key::Best(0),
            Key::State(4_000_000_000),
            Key::Report(7),
            Key::Final(1),
            Key::History(2),
            Key::Started(5),
            Key::Leave(3),
            Key::Join(3),
            Key::LeaveRequest(3),
            Key::Alive(Role::World, 0),
            Key::Alive(Role::Agent, 12),
            Key::Alive(Role::Coordinator, 0),
            Key::Back(6),
            Key::Config,
            Key::Collected,
            Key::TelemetryArena,
            Key::TelemetryAgent(4),
            Key::TelemetryIteration,
            Key::TelemetryFault,
        ];
        for k in all {
            assert_eq!(parse("run-1", &k.of("run-1")), Some(k), "{}", k.of("run-1"));
        }
    }

    #[test]
    fn keys_of_other_runs_and_malformed_keys_do_not_parse() {
        assert_eq!(parse("r", "swarm/r2/robot/1/obs"), None);
        assert_eq!(parse("r2", "swarm/r/robot/1/obs"), None);
        assert_eq!(parse("r", "swarm/r/robot/x/obs"), None);
        assert_eq!(parse("r", "swarm/r/robot/70000/obs"), None);
        assert_eq!(parse("r", "swarm/r/robot/-1/cmd"), None);
        assert_eq!(parse("r", "swarm/r/alive/viewer/1"), None);
        assert_eq!(parse("r", "swarm/r/robot/1/obs/extra"), None);
        assert_eq!(parse("r", "other/r/config"), None);
        assert_eq!(parse("r", "swarm/r"), None);
    }

    #[test]
    fn patterns_match_the_keys_they_stand_for() {
        // A pattern is the key with its id chunk replaced by `*` (or `**`).
        let star = |key: String, id: &str| key.replace(id, "*");
        assert_eq!(pattern::commands("r"), star(command("r", 9), "9"));
        assert_eq!(
            pattern::leave_requests("r"),
            star(leave_request("r", 9), "9")
        );
        assert_eq!(pattern::bests("r"), star(best("r", 9), "9"));
        assert_eq!(pattern::states("r"), star(state("r", 9), "9"));
        assert_eq!(pattern::reports("r"), star(report("r", 9), "9"));
        assert_eq!(pattern::finals("r"), star(final_report("r", 9), "9"));
        assert_eq!(pattern::histories("r"), star(history("r", 9), "9"));
        assert_eq!(pattern::started("r"), star(started("r", 9), "9"));
        assert_eq!(
            pattern::alive_of("r", Role::Agent),
            star(alive("r", Role::Agent, 9), "9")
        );
        assert_eq!(pattern::alive("r"), "swarm/r/alive/**");
        assert_eq!(telemetry::agent("r", 9), "swarm/r/telemetry/agent/9");
        for key in [
            telemetry::arena("r"),
            telemetry::agent("r", 9),
            telemetry::iteration("r"),
            telemetry::fault("r"),
        ] {
            assert!(key.starts_with(&telemetry::all("r").replace("**", "")));
        }
    }
}
