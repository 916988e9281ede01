//! Zenoh key expressions, one documented function each (ARCHITECTURE.md, Key expressions).
//! Each id fills one chunk, so wildcards such as `swarm/<run>/pso/best/*` work.

use crate::{ParticleId, RobotId};

/// `swarm/<run>/robot/<id>/obs`: world → agent, the readings of one tick.
pub fn observation(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/robot/{robot}/obs")
}

/// `swarm/<run>/robot/<id>/cmd`: agent → world, wheel speeds and place flag.
pub fn command(run: &str, robot: RobotId) -> String {
    format!("swarm/{run}/robot/{robot}/cmd")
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
pub fn alive(run: &str, role: &str, id: u32) -> String {
    format!("swarm/{run}/alive/{role}/{id}")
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_id_fills_its_own_chunk() {
        assert_eq!(observation("r1", 3), "swarm/r1/robot/3/obs");
        assert_eq!(command("r1", 3), "swarm/r1/robot/3/cmd");
        assert_eq!(best("r1", 42), "swarm/r1/pso/best/42");
        assert_eq!(state("r1", 42), "swarm/r1/pso/state/42");
        assert_eq!(report("r1", 7), "swarm/r1/report/7");
        assert_eq!(alive("r1", "agent", 7), "swarm/r1/alive/agent/7");
        assert_eq!(config("r1"), "swarm/r1/config");
        assert_eq!(started("r1", 2), "swarm/r1/started/2");
        assert_eq!(history("r1", 2), "swarm/r1/history/2");
        assert_eq!(collected("r1"), "swarm/r1/collected");
    }
}
