//! The description of one learning run: read from TOML, overridden by flags,
//! validated once. Every default is the study's baseline (SPEC §5 table).

use robot_agent::config::LearningConfig;
use robot_agent::{FitnessConfig, PsoParams, Schedule};
use serde::{Deserialize, Serialize};
use sim_world::WorldConfig;

/// One learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Name of the run (used in output folders and, over zenoh, in key expressions).
    pub name: String,
    /// Run seed: every random stream is derived from it.
    pub seed: u64,
    /// Robots learning at once in the arena.
    pub robots: usize,
    /// Robots the run may hold (SPEC §9.3): agents with ids from `robots` up
    /// to `max_robots - 1` may join it after its start, and the particles are
    /// rebalanced (each takes ⌊Np / max_robots⌋). Unset: `robots`, nobody joins.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_robots: Option<usize>,
    /// Evaluation span te, s.
    pub eval_span_s: f64,
    /// Evaluations of the final test of the best controller.
    pub final_evaluations: u32,
    /// Span of each final-test evaluation, s.
    pub final_span_s: f64,
    /// How the fitness is computed: `variant` (how the terms combine) and
    /// `speed_source` (measured or commanded wheel speeds).
    pub fitness: FitnessConfig,
    /// Optimiser parameters.
    pub pso: PsoParams,
    /// Arena and robot model (`world.robots` is set from `robots`).
    pub world: WorldConfig,
    /// The robots' bodies: `kind = "sim"` (a `sim-world`, the default) or
    /// `"khepera3"` / `"khepera4"` (real robots in real time, no world; zenoh
    /// transport only), and the real bodies' `recovery_s`.
    pub body: robot_agent::body::BodyConfig,
    /// Scripted leaves (`[[leave]] robot = 3, at_s = 1800, for_s = 600`,
    /// simulated seconds; SPEC §9.3): the robot's agent leaves the run at
    /// `at_s` (a planned leave) and a new process brings it back `for_s` later.
    /// Simulated bodies only.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub leave: Vec<protocol::ScriptedLeave>,
    /// Scripted joins (`[[join]] robot = 8, at_s = 1200`, simulated seconds;
    /// SPEC §9.3): a robot that may join (`max_robots`) comes into the run at
    /// `at_s`; the world waits for its agent there. Simulated bodies only.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub join: Vec<protocol::ScriptedJoin>,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            name: "run".into(),
            seed: 1,
            robots: 1,
            max_robots: None,
            eval_span_s: 150.0,
            final_evaluations: 40,
            final_span_s: 30.0,
            fitness: FitnessConfig::default(),
            pso: PsoParams::obstacle_avoidance(),
            world: WorldConfig::default(),
            body: robot_agent::body::BodyConfig::default(),
            leave: Vec::new(),
            join: Vec::new(),
        }
    }
}

/// Values set on top of an experiment file's: `coordinator run`'s flags, and a
/// sweep series' `set` (and the value its `vary` takes). Unset fields leave the
/// file's value. The one list of what can be overridden, for both.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    /// Run name (default from the file, else `run`).
    #[arg(long)]
    pub name: Option<String>,
    /// Run seed (every random stream derives from it).
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Robots learning at once in the arena.
    #[arg(long, value_name = "N")]
    pub robots: Option<usize>,
    /// Robots the run may hold: agents with ids from N_START (`--robots`) up
    /// to N - 1 may join it while it runs.
    #[arg(long = "max-robots", value_name = "N")]
    pub max_robots: Option<usize>,
    /// Population size Np.
    #[arg(long, value_name = "NP")]
    pub population: Option<u32>,
    /// Iterations Ni.
    #[arg(long, value_name = "NI")]
    pub iterations: Option<u32>,
    /// Re-evaluations of each personal best per iteration, Nre.
    #[arg(long, value_name = "NRE")]
    pub reevals: Option<u32>,
    /// Evaluation span te in seconds.
    #[arg(
        long = "eval-span",
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub eval_span_s: Option<f64>,
    /// Side of the square arena in metres.
    #[arg(long = "arena", value_name = "METRES", allow_negative_numbers = true)]
    pub arena_side: Option<f64>,
    /// Evaluations of the final test.
    #[arg(long = "final-evals", value_name = "N")]
    pub final_evaluations: Option<u32>,
    /// Span of each final-test evaluation in seconds.
    #[arg(
        long = "final-span",
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub final_span_s: Option<f64>,
    /// When particles move: `synchronous` (every robot's slots at the same
    /// ticks, the study's) or `asynchronous` (each particle on its own, SPEC §9.1).
    #[arg(long, value_name = "SCHEDULE")]
    pub schedule: Option<Schedule>,
    /// The asynchronous schedule's staleness bound s [default: ∞, never wait].
    #[arg(long, value_name = "S")]
    pub max_lag: Option<u32>,
    /// Who is whose neighbour: `ring` (by particle index, the study's),
    /// `global` (every particle) or `range` (the robots in radio range, SPEC
    /// §9.2; needs `--radio-range` and the asynchronous schedule).
    #[arg(long, value_name = "TOPOLOGY")]
    pub topology: Option<robot_agent::swarm::Topology>,
    /// The radio's range in metres (`--topology range`).
    #[arg(
        long = "radio-range",
        value_name = "METRES",
        allow_negative_numbers = true
    )]
    pub radio_range_m: Option<f64>,
    /// How long a heard record stays in a neighbourhood, simulated seconds
    /// (`--topology range`) [default: twice the evaluation span].
    #[arg(
        long = "record-ttl",
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub record_ttl_s: Option<f64>,
    /// A pause before each evaluation, drawn per robot from [LO, HI] seconds
    /// (`world.robot.pause_s`: robots that differ in pace).
    #[arg(long = "pause", value_name = "LO,HI", value_parser = parse_pause, allow_negative_numbers = true)]
    pub pause_s: Option<[f64; 2]>,
    /// A scripted leave: robot ROBOT's agent leaves at AT_S simulated seconds
    /// and comes back FOR_S later (again for more; replaces the file's
    /// `[[leave]]`).
    #[arg(long = "leave", value_name = "ROBOT,AT_S,FOR_S", value_parser = parse_leave)]
    pub leave: Option<Vec<protocol::ScriptedLeave>>,
    /// A scripted join: robot ROBOT (one of `--max-robots`) comes into the run
    /// at AT_S simulated seconds (again for more; replaces the file's
    /// `[[join]]`).
    #[arg(long = "join", value_name = "ROBOT,AT_S", value_parser = parse_join)]
    pub join: Option<Vec<protocol::ScriptedJoin>>,
}

/// Parses `--join ROBOT,AT_S`.
fn parse_join(s: &str) -> Result<protocol::ScriptedJoin, String> {
    let bad = || format!("`{s}`: give ROBOT,AT_S (simulated seconds), e.g. 8,1200");
    let (robot, at) = s.split_once(',').ok_or_else(bad)?;
    Ok(protocol::ScriptedJoin {
        robot: robot.trim().parse().map_err(|_| bad())?,
        at_s: at.trim().parse().map_err(|_| bad())?,
    })
}

/// Parses `--leave ROBOT,AT_S,FOR_S`.
fn parse_leave(s: &str) -> Result<protocol::ScriptedLeave, String> {
    let bad = || format!("`{s}`: give ROBOT,AT_S,FOR_S (simulated seconds), e.g. 3,1200,600");
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [robot, at, away] = parts[..] else {
        return Err(bad());
    };
    Ok(protocol::ScriptedLeave {
        robot: robot.parse().map_err(|_| bad())?,
        at_s: at.parse().map_err(|_| bad())?,
        for_s: away.parse().map_err(|_| bad())?,
    })
}

/// Parses `--pause LO,HI` (seconds).
fn parse_pause(s: &str) -> Result<[f64; 2], String> {
    let bad = || format!("`{s}`: give the range as LO,HI seconds, e.g. 0,6");
    let (lo, hi) = s.split_once(',').ok_or_else(bad)?;
    let lo: f64 = lo.trim().parse().map_err(|_| bad())?;
    let hi: f64 = hi.trim().parse().map_err(|_| bad())?;
    Ok([lo, hi])
}

impl Overrides {
    /// The optimiser's part of these overrides, applied to `pso` (a benchmark
    /// function's run has no other).
    pub fn apply_pso(&self, pso: &mut PsoParams) {
        if let Some(v) = self.population {
            pso.population = v;
        }
        if let Some(v) = self.iterations {
            pso.iterations = v;
        }
        if let Some(v) = self.reevals {
            pso.reevals = v;
        }
        if let Some(v) = self.schedule {
            pso.schedule = v;
        }
        if let Some(v) = self.max_lag {
            pso.max_lag = Some(v);
        }
        if let Some(v) = self.topology {
            pso.topology = v;
        }
        if let Some(v) = self.radio_range_m {
            pso.radio_range_m = Some(v);
        }
        if let Some(v) = self.record_ttl_s {
            pso.record_ttl_s = Some(v);
        }
    }

    /// The fields a sweep's grid sets itself (its robot counts, its run seeds,
    /// its point names), which a series may not: their names, if any is set.
    pub fn grid_fields(&self) -> Vec<&'static str> {
        [
            ("name", self.name.is_some()),
            ("seed", self.seed.is_some()),
            ("robots", self.robots.is_some()),
        ]
        .into_iter()
        .filter_map(|(f, set)| set.then_some(f))
        .collect()
    }
}

/// A run description that cannot be used, with the field at fault.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed or names an unknown field (toml says which and where).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message, with the key and line.
        message: String,
    },
    /// A value out of range.
    #[error("`{field}` {problem}")]
    Invalid {
        /// Dotted name of the field.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

impl RunConfig {
    /// Reads a TOML run description (see `experiments/*.toml`).
    pub fn from_toml_file(path: &std::path::Path) -> Result<RunConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses a TOML run description; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<RunConfig, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })
    }

    /// Sets every value `o` gives (call [`RunConfig::validate`] after).
    pub fn apply(&mut self, o: &Overrides) {
        if let Some(v) = &o.name {
            self.name.clone_from(v);
        }
        if let Some(v) = o.seed {
            self.seed = v;
        }
        if let Some(v) = o.robots {
            self.robots = v;
        }
        if let Some(v) = o.max_robots {
            self.max_robots = Some(v);
        }
        o.apply_pso(&mut self.pso);
        if let Some(v) = o.eval_span_s {
            self.eval_span_s = v;
        }
        if let Some(v) = o.arena_side {
            self.world.arena_side = v;
        }
        if let Some(v) = o.final_evaluations {
            self.final_evaluations = v;
        }
        if let Some(v) = o.final_span_s {
            self.final_span_s = v;
        }
        if let Some(v) = o.pause_s {
            self.world.robot.pause_s = v;
        }
        if let Some(v) = &o.leave {
            self.leave.clone_from(v);
        }
        if let Some(v) = &o.join {
            self.join.clone_from(v);
        }
    }

    /// Checks every value; call once after overrides. Fills `world.robots`.
    pub fn validate(&mut self) -> Result<(), ConfigError> {
        let invalid = |field: &str, problem: String| {
            Err(ConfigError::Invalid {
                field: field.to_string(),
                problem,
            })
        };
        if !protocol::is_run_name(&self.name) {
            return invalid(
                "name",
                format!(
                    "must be 1 to 64 letters, digits, `-` or `_`, got `{}`",
                    self.name
                ),
            );
        }
        if self.robots > u16::MAX as usize {
            return invalid("robots", format!("must be at most {}", u16::MAX));
        }
        if self.robots == 0 {
            return invalid("robots", "must be at least 1".into());
        }
        for (field, v) in [
            ("eval_span_s", self.eval_span_s),
            ("final_span_s", self.final_span_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return invalid(
                    field,
                    format!("must be a positive number of seconds, got {v}"),
                );
            }
        }
        let max_robots = self.max_robots();
        if max_robots < self.robots || max_robots > u16::MAX as usize {
            return invalid(
                "max_robots",
                format!(
                    "must be between `robots` ({}) and {}, got {max_robots}",
                    self.robots,
                    u16::MAX
                ),
            );
        }
        self.world.robots = max_robots;
        self.world.joiners = max_robots - self.robots;
        // The world waits for a robot due back by the script.
        self.world.leaves.clone_from(&self.leave);
        self.world.joins.clone_from(&self.join);
        if !self.join.is_empty() && self.body.kind != robot_agent::body::Kind::Sim {
            return invalid(
                "join",
                format!(
                    "scripts robots of a simulated world; a `{}` body joins when its agent starts",
                    self.body.kind
                ),
            );
        }
        if !self.leave.is_empty() && self.body.kind != robot_agent::body::Kind::Sim {
            return invalid(
                "leave",
                format!(
                    "scripts robots of a simulated world; `{}` bodies leave when their agent gets \
                     SIGTERM",
                    self.body.kind
                ),
            );
        }
        self.world.validate().map_err(|e| ConfigError::Invalid {
            field: match e.field {
                "leaves" => "leave".to_string(),
                "joins" => "join".to_string(),
                "robots" => "robots".to_string(),
                other => format!("world.{other}"),
            },
            problem: e.problem,
        })?;
        // The agents' section, checked as the agents check it; its fields are
        // this file's (`pso.*`, `body.*`; its speed and period are the world's,
        // checked above).
        self.learning()
            .validate()
            .map_err(|e| ConfigError::Invalid {
                field: if e.field == "leaves" {
                    "leave".into()
                } else {
                    e.field
                },
                problem: e.problem,
            })?;
        if self.world.ticks_for(self.eval_span_s) == 0 {
            return invalid("eval_span_s", "is shorter than one control period".into());
        }
        if self.world.ticks_for(self.final_span_s) == 0 {
            return invalid("final_span_s", "is shorter than one control period".into());
        }
        Ok(())
    }

    /// The experiment contract of this run (validated) as handed out on the bus
    /// as run `run`: the typed fields every process needs, computed here once,
    /// and one section per crate, each the TOML of a type that crate owns.
    pub fn experiment(&self, run: &str) -> protocol::Experiment {
        let learning = self.learning();
        protocol::Experiment {
            run: run.to_string(),
            seed: self.seed,
            robots: self.robots as u16,
            limits: self.limits(),
            eval_ticks: self.eval_ticks(),
            final_evaluations: self.final_evaluations,
            final_ticks: self.final_ticks(),
            world: self.world.to_section(),
            agent: learning.to_section(),
            coordinator: self.to_section(),
            radio_range_m: match self.pso.topology {
                robot_agent::swarm::Topology::Range => self.pso.radio_range_m,
                _ => None,
            },
        }
    }

    /// The agents' section of the experiment: what learning needs.
    pub fn learning(&self) -> LearningConfig {
        LearningConfig {
            pso: self.pso.clone(),
            fitness: self.fitness,
            max_wheel_speed: self.world.robot.max_wheel_speed,
            control_period_s: self.world.control_period,
            body: self.body,
            leaves: self.leave.clone(),
        }
    }

    /// What every message of this run must respect.
    pub fn limits(&self) -> protocol::Limits {
        protocol::Limits {
            // Ids are below it: those of the start and those that may join.
            robots: self.max_robots() as u16,
            population: self.pso.population,
            dim: self.pso.dim,
            iterations: self.pso.iterations,
            max_wheel_speed: self.world.robot.max_wheel_speed,
        }
    }

    /// This configuration as TOML: the coordinator's section of the experiment,
    /// and the `config.toml` of a sweep's run.
    pub fn to_section(&self) -> String {
        toml::to_string(self).expect("a run configuration encodes as TOML")
    }

    /// The run configuration of an experiment received on the bus (for a
    /// coordinator that attaches to a run): its own section, validated, checked
    /// against the typed fields the agents and the world use.
    pub fn from_experiment(e: &protocol::Experiment) -> Result<RunConfig, ConfigError> {
        let mut c = Self::from_toml_str(
            &e.coordinator,
            &format!("the experiment of run `{}`", e.run),
        )?;
        c.validate()?;
        if c.seed != e.seed
            || c.limits() != e.limits
            || c.eval_ticks() != e.eval_ticks
            || c.final_ticks() != e.final_ticks
            || c.final_evaluations != e.final_evaluations
        {
            return Err(ConfigError::Invalid {
                field: "coordinator".into(),
                problem: format!(
                    "the coordinator's section of run `{}` does not match its seed, limits or ticks",
                    e.run
                ),
            });
        }
        Ok(c)
    }

    /// Robots the run may hold: `max_robots`, by default `robots`.
    pub fn max_robots(&self) -> usize {
        self.max_robots.unwrap_or(self.robots)
    }

    /// Control ticks of one learning evaluation.
    pub fn eval_ticks(&self) -> u64 {
        self.world.ticks_for(self.eval_span_s)
    }

    /// How long a heard record stays in a neighbourhood (`topology =
    /// "range"`), s: `pso.record_ttl_s`, by default twice the evaluation span
    /// as the world runs it (SPEC §9.2).
    pub fn record_ttl_s(&self) -> f64 {
        self.pso
            .record_ttl_s
            .unwrap_or(2.0 * self.eval_ticks() as f64 * self.world.control_period)
    }

    /// Control ticks of one final-test evaluation.
    pub fn final_ticks(&self) -> u64 {
        self.world.ticks_for(self.final_span_s)
    }

    /// t_tot = te · Np · Ni · (Nre + 1) (SPEC §7).
    pub fn total_evaluation_time_s(&self) -> f64 {
        self.eval_span_s * self.pso.evaluations() as f64
    }

    /// t_wc = te · ⌈Np / N_rob⌉ · Ni · (Nre + 1) (SPEC §7).
    pub fn wall_clock_evaluation_time_s(&self) -> f64 {
        let k = self.pso.population.div_ceil(self.robots as u32) as f64;
        self.eval_span_s * k * self.pso.iterations as f64 * (self.pso.reevals as f64 + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_the_baseline_of_417_hours() {
        let mut c = RunConfig::default();
        c.validate().unwrap();
        assert_eq!(c.total_evaluation_time_s(), 1.5e6);
        assert_eq!(c.eval_ticks(), 4688);
    }

    #[test]
    fn a_typo_in_the_toml_names_the_field() {
        let e = RunConfig::from_toml_str("[pso]\npopulaton = 3\n", "x.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("populaton") && msg.contains("x.toml"), "{msg}");
    }

    #[test]
    fn bad_values_name_their_field() {
        let field = |text: &str| {
            let mut c = RunConfig::from_toml_str(text, "t").unwrap();
            match c.validate() {
                Err(ConfigError::Invalid { field, .. }) => field,
                other => panic!("expected an invalid field, got {other:?}"),
            }
        };
        assert_eq!(field("[pso]\npopulation = 0\n"), "pso.population");
        assert_eq!(field("eval_span_s = -5.0\n"), "eval_span_s");
        assert_eq!(field("[world]\narena_side = 0.0\n"), "world.arena_side");
        assert_eq!(field("robots = 0\n"), "robots");
        assert_eq!(field("name = \"a b\"\n"), "name");
    }

    #[test]
    fn the_limited_time_experiment_takes_8_hours_on_8_robots() {
        let mut c = RunConfig::from_toml_str(
            "robots = 8\neval_span_s = 20.0\n[pso]\npopulation = 24\niterations = 30\n",
            "t",
        )
        .unwrap();
        c.validate().unwrap();
        assert_eq!(c.total_evaluation_time_s(), 8.0 * 3600.0);
        assert_eq!(c.wall_clock_evaluation_time_s(), 3600.0);
    }
}
