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

/// `swarm/<run>/config`: the coordinator's queryable holding the experiment.
pub fn config(run: &str) -> String {
    format!("swarm/{run}/config")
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
    }
}
