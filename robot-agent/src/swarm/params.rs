//! [`PsoParams`]: the optimiser's parameters (SPEC §5 table), validated once.

use serde::{Deserialize, Serialize};

/// The parameters of the optimiser (SPEC §5 table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PsoParams {
    /// Population Np.
    pub population: u32,
    /// Iterations Ni.
    pub iterations: u32,
    /// Re-evaluations of each personal best per iteration, Nre.
    pub reevals: u32,
    /// Dimension D.
    pub dim: usize,
    /// Inertia w.
    pub inertia: f64,
    /// Personal weight wp.
    pub personal_weight: f64,
    /// Neighbourhood weight wn.
    pub neighbour_weight: f64,
    /// Velocity clamp vmax.
    pub vmax: f64,
    /// Lower end of the initial position range.
    pub init_lo: f64,
    /// Upper end of the initial position range.
    pub init_hi: f64,
    /// When particles move (SPEC §9.1): all of an agent's together at each
    /// iteration, once their neighbours' bests of it are in (`synchronous`,
    /// the study's), or each on its own once its neighbours' records are no more
    /// than `max_lag` steps behind (`asynchronous`).
    pub schedule: Schedule,
    /// The staleness bound s of the asynchronous schedule: a particle at step k
    /// moves on once it holds a record of step ≥ k − s from each neighbour, and
    /// uses the newest of step ≤ k + s. Unset: ∞, it never waits. The
    /// synchronous schedule is s = 0 (leave it unset or 0 there).
    pub max_lag: Option<u32>,
    /// Who is whose neighbour (SPEC §5, §9.2): by particle index (`ring`, the
    /// study's), every particle (`global`), or the particles whose record the
    /// robot heard over a radio of range `radio_range_m` (`range`).
    pub topology: Topology,
    /// The radio's range, m (`topology = "range"` only): a robot hears the
    /// robots whose centres are at most this far from its own.
    pub radio_range_m: Option<f64>,
    /// How long a heard record stays in the neighbourhood, simulated s
    /// (`topology = "range"` only). Unset: twice the evaluation span.
    pub record_ttl_s: Option<f64>,
}

/// Who is whose neighbour (SPEC §5, §9.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Topology {
    /// {i−1, i, i+1} mod Np, by particle index, wherever their robots are.
    #[default]
    Ring,
    /// Every particle held by the robot, and every particle whose record
    /// reached the robot over the radio within the time to live.
    Range,
    /// Every particle (the classic gbest).
    Global,
}

impl std::str::FromStr for Topology {
    type Err = String;
    fn from_str(s: &str) -> Result<Topology, String> {
        match s {
            "ring" => Ok(Topology::Ring),
            "range" => Ok(Topology::Range),
            "global" => Ok(Topology::Global),
            _ => Err(format!(
                "`{s}`: the topology is `ring`, `range` or `global`"
            )),
        }
    }
}

impl std::fmt::Display for Topology {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Topology::Ring => "ring",
            Topology::Range => "range",
            Topology::Global => "global",
        })
    }
}

/// When the particles of a swarm move (SPEC §9.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// All of an agent's particles at each iteration, every robot starting its
    /// evaluation slots at the same ticks (SPEC §5, §7).
    #[default]
    Synchronous,
    /// Each particle on its own loop, every robot evaluating at its own pace.
    Asynchronous,
}

impl std::str::FromStr for Schedule {
    type Err = String;
    fn from_str(s: &str) -> Result<Schedule, String> {
        match s {
            "synchronous" => Ok(Schedule::Synchronous),
            "asynchronous" => Ok(Schedule::Asynchronous),
            _ => Err(format!(
                "`{s}`: the schedule is `synchronous` or `asynchronous`"
            )),
        }
    }
}

impl std::fmt::Display for Schedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Schedule::Synchronous => "synchronous",
            Schedule::Asynchronous => "asynchronous",
        })
    }
}

impl Default for PsoParams {
    fn default() -> Self {
        PsoParams::obstacle_avoidance()
    }
}

/// A parameter that the optimiser cannot run with, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid PSO parameter: `{field}` {problem}")]
pub struct ParamError {
    /// The field at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

impl PsoParams {
    /// The obstacle-avoidance column of SPEC §5.
    pub fn obstacle_avoidance() -> PsoParams {
        PsoParams {
            population: 100,
            iterations: 50,
            reevals: 1,
            dim: crate::controller::WEIGHTS,
            inertia: 0.8,
            personal_weight: 2.0,
            neighbour_weight: 2.0,
            vmax: 20.0,
            init_lo: -20.0,
            init_hi: 20.0,
            schedule: Schedule::Synchronous,
            max_lag: None,
            topology: Topology::Ring,
            radio_range_m: None,
            record_ttl_s: None,
        }
    }

    /// The benchmark-function column of SPEC §5.
    pub fn benchmark() -> PsoParams {
        PsoParams {
            population: 100,
            iterations: 500,
            reevals: 0,
            dim: 24,
            inertia: 0.6,
            personal_weight: 2.0,
            neighbour_weight: 2.0,
            vmax: 5.12,
            init_lo: -5.12,
            init_hi: 5.12,
            schedule: Schedule::Synchronous,
            max_lag: None,
            topology: Topology::Ring,
            radio_range_m: None,
            record_ttl_s: None,
        }
    }

    /// Checks every value once.
    pub fn validate(&self) -> Result<(), ParamError> {
        let err = |field, problem: String| Err(ParamError { field, problem });
        if self.population == 0 {
            return err("population", "must be at least 1".into());
        }
        if self.iterations == 0 {
            return err("iterations", "must be at least 1".into());
        }
        if self.dim == 0 {
            return err("dim", "must be at least 1".into());
        }
        for (field, v) in [
            ("inertia", self.inertia),
            ("personal_weight", self.personal_weight),
            ("neighbour_weight", self.neighbour_weight),
            ("init_lo", self.init_lo),
            ("init_hi", self.init_hi),
        ] {
            if !v.is_finite() {
                return err(field, format!("must be a finite number, got {v}"));
            }
        }
        if !(self.vmax.is_finite() && self.vmax > 0.0) {
            return err(
                "vmax",
                format!("must be a positive number, got {}", self.vmax),
            );
        }
        if self.schedule == Schedule::Synchronous && self.max_lag.is_some_and(|s| s != 0) {
            return err(
                "max_lag",
                format!(
                    "is {} but the synchronous schedule is s = 0: set `schedule = \"asynchronous\"` \
                     to bound the staleness, or leave `max_lag` out",
                    self.max_lag.unwrap_or(0)
                ),
            );
        }
        self.validate_topology()?;
        if self.init_lo >= self.init_hi {
            return err(
                "init_lo",
                format!(
                    "must be below init_hi ({} ≥ {})",
                    self.init_lo, self.init_hi
                ),
            );
        }
        Ok(())
    }

    fn validate_topology(&self) -> Result<(), ParamError> {
        let err = |field, problem: String| Err(ParamError { field, problem });
        if self.topology != Topology::Range {
            for (field, v) in [
                ("radio_range_m", self.radio_range_m),
                ("record_ttl_s", self.record_ttl_s),
            ] {
                if v.is_some() {
                    return err(
                        field,
                        format!(
                            "is set but the topology is `{}`: it is used with `topology = \"range\"` only",
                            self.topology
                        ),
                    );
                }
            }
            return Ok(());
        }
        match self.radio_range_m {
            None => {
                return err(
                    "radio_range_m",
                    "must be set with `topology = \"range\"` (the radio's range, m)".into(),
                )
            }
            Some(r) if !(r.is_finite() && r >= 0.0) => {
                return err(
                    "radio_range_m",
                    format!("must be a distance of 0 m or more, got {r}"),
                )
            }
            Some(_) => {}
        }
        if let Some(t) = self.record_ttl_s.filter(|t| !(t.is_finite() && *t > 0.0)) {
            return err(
                "record_ttl_s",
                format!("must be a positive number of seconds, got {t}"),
            );
        }
        if self.schedule != Schedule::Asynchronous {
            return err(
                "topology",
                "is `range`, which needs `schedule = \"asynchronous\"`: the synchronous \
                 schedule waits at each iteration for every neighbour's best, and a robot \
                 cannot wait for a robot its radio may never hear"
                    .into(),
            );
        }
        if self.max_lag.is_some() {
            return err(
                "max_lag",
                "is set with `topology = \"range\"`: a particle's neighbours are whoever its \
                 robot heard, so there is nobody to wait for (leave `max_lag` out)"
                    .into(),
            );
        }
        Ok(())
    }

    /// The staleness bound s in force: 0 in the synchronous schedule, `max_lag`
    /// (`None`: ∞) in the asynchronous one.
    pub fn staleness_bound(&self) -> Option<u32> {
        match self.schedule {
            Schedule::Synchronous => Some(0),
            Schedule::Asynchronous => self.max_lag,
        }
    }

    /// Evaluations in a whole run: Np · Ni · (Nre + 1).
    pub fn evaluations(&self) -> u64 {
        self.population as u64 * self.iterations as u64 * (self.reevals as u64 + 1)
    }
}
