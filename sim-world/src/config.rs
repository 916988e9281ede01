//! Parameters of the robot and the arena. Every number of SPEC §1-2 is a default here.

use serde::{Deserialize, Serialize};

/// One infrared sensor: position on the body (m, robot frame) and direction (deg).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorSpec {
    /// Forward offset, m.
    pub x: f64,
    /// Leftward offset, m.
    pub y: f64,
    /// Direction, degrees counter-clockwise from forward.
    pub direction_deg: f64,
}

/// Which direction ir7 points in (SPEC §1: the Webots model differs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorLayout {
    /// The symmetric layout of the study: ir7 at −129.2°.
    #[default]
    Study,
    /// The Webots model: ir7 at −140.8°.
    Webots,
}

/// One row of the IR calibration table: distance, mean raw value, relative σ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableRow {
    /// Distance to the obstacle, m.
    pub distance: f64,
    /// Mean raw reading at that distance.
    pub value: f64,
    /// Standard deviation of the noise relative to the value.
    pub rel_sigma: f64,
}

/// The Khepera III model (SPEC §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KheperaConfig {
    /// Body radius, m.
    pub radius: f64,
    /// Body mass, kg.
    pub mass: f64,
    /// Distance between the wheel contact points, m.
    pub axle_length: f64,
    /// Maximum wheel speed, m/s; commands are clamped to ±this.
    pub max_wheel_speed: f64,
    /// Maximum wheel acceleration, m/s² (SPEC §1, Motors and wheel encoders): each
    /// wheel's speed moves towards its command by at most this times the control
    /// period per tick. The default is the Webots Khepera III motor (0.057 N·m on a
    /// 0.0212 m wheel carrying half of 0.69 kg); a very large value gives wheels
    /// that follow their command at once.
    pub max_wheel_acceleration: f64,
    /// IR range, m: nothing seen beyond it.
    pub sensor_range: f64,
    /// Direction set of the sensors.
    pub sensor_layout: SensorLayout,
    /// IR calibration table, by increasing distance.
    pub table: Vec<TableRow>,
    /// Whether readings carry the table's Gaussian noise.
    pub sensor_noise: bool,
    /// Infra-red reflectance f of the robot's body, in (0, 1] (SPEC §1, Infrared
    /// proximity sensors): another robot at distance d reads as the table's white
    /// wall at d / f. As in Webots, f = 0.2 + 0.8 · red · (1 − 0.5 · roughness);
    /// the default 0.632 is Webots' grey Khepera III body (0.6, roughness 0.2).
    pub ir_reflectance: f64,
    /// Whether the wheels stall when the body is stopped (SPEC §1, Motors and
    /// wheel encoders): after each physics step in which a contact changed the
    /// body's motion, each wheel's measured speed is the ground speed of its
    /// contact point (v ± ω·L/2 from the change of pose, clamped to ±max), and
    /// the next step accelerates from there. `false` gives the model before it,
    /// whose encoders report the wheel state even against a wall.
    pub wheels_stall: bool,
    /// A pause before each evaluation, s, drawn uniformly from `[lo, hi]` per
    /// robot and evaluation (SPEC §9.1: a real robot's recovery between
    /// evaluations, which makes robots differ in pace); `[0, 0]`: none. In the
    /// synchronous schedule a slot starts once every robot's pause is over.
    pub pause_s: [f64; 2],
}

/// The study's sensor positions and directions (SPEC §1 table).
pub fn sensor_specs(layout: SensorLayout) -> [SensorSpec; protocol::NUM_SENSORS] {
    let ir7 = match layout {
        SensorLayout::Study => -129.2,
        SensorLayout::Webots => -140.8,
    };
    let s = |x, y, direction_deg| SensorSpec {
        x,
        y,
        direction_deg,
    };
    [
        s(-0.0404, 0.0496, 129.2),
        s(0.0148, 0.0630, 76.7),
        s(0.0488, 0.0454, 42.8),
        s(0.0656, 0.0155, 13.3),
        s(0.0656, -0.0155, -13.4),
        s(0.0488, -0.0454, -42.9),
        s(0.0148, -0.0630, -76.8),
        s(-0.0404, -0.0496, ir7),
        s(-0.0550, 0.0, 180.0),
    ]
}

/// The calibration table measured on a real Khepera III against a white wall.
// 0.5235 is a measured σ, not π/6.
#[allow(clippy::approx_constant)]
pub fn default_table() -> Vec<TableRow> {
    const ROWS: [(f64, f64, f64); 21] = [
        (0.0, 3983.0, 0.0015),
        (0.0045, 3967.0, 0.0010),
        (0.0090, 3947.0, 0.0024),
        (0.0135, 3561.0, 0.0955),
        (0.0180, 2645.0, 0.1913),
        (0.0225, 1945.0, 0.2228),
        (0.0270, 1426.0, 0.2336),
        (0.0315, 1093.0, 0.2315),
        (0.0360, 841.0, 0.2403),
        (0.0405, 653.0, 0.2669),
        (0.0495, 420.0, 0.2315),
        (0.0585, 284.0, 0.2059),
        (0.0675, 193.0, 0.1462),
        (0.0765, 138.0, 0.1477),
        (0.0855, 101.0, 0.1195),
        (0.0945, 78.0, 0.1478),
        (0.1035, 60.0, 0.2162),
        (0.1530, 23.0, 0.5235),
        (0.2520, 11.0, 0.8371),
        (0.3510, 10.0, 0.9243),
        (0.4455, 7.0, 1.0),
    ];
    ROWS.iter()
        .map(|&(distance, value, rel_sigma)| TableRow {
            distance,
            value,
            rel_sigma,
        })
        .collect()
}

impl Default for KheperaConfig {
    fn default() -> Self {
        KheperaConfig {
            radius: 0.064,
            mass: 0.69,
            axle_length: 0.0916,
            max_wheel_speed: 0.25,
            max_wheel_acceleration: 7.8,
            sensor_range: 0.4455,
            sensor_layout: SensorLayout::Study,
            table: default_table(),
            sensor_noise: true,
            ir_reflectance: 0.632,
            wheels_stall: true,
            pause_s: [0.0, 0.0],
        }
    }
}

/// The arena and its simulation (SPEC §1-2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Side of the square arena, m.
    pub arena_side: f64,
    /// Number of robots sharing the arena: those of the run's start and those
    /// that may join it (`joiners`).
    pub robots: usize,
    /// Of `robots`, how many (the last ids) are robots that may join the run
    /// after its start (SPEC §9.3; the experiment's `max_robots`, set from the
    /// experiment, not from the world's section): out of the arena until their
    /// agent joins, and not waited for at the start.
    #[serde(skip)]
    pub joiners: usize,
    /// Control period, s: one sensor read and one command per period.
    pub control_period: f64,
    /// Physics steps per control period.
    pub substeps: u32,
    /// Wall thickness, m (only matters for the physics).
    pub wall_thickness: f64,
    /// Typical object size for Rapier's tolerances, m (allowed penetration is 0.5 % of it).
    pub physics_length_unit: f64,
    /// Skip Rapier's contact pipeline on steps where no body can touch another or a
    /// wall, moving the bodies by the same integration instead. Contacts always go
    /// through Rapier. Turn off to run every step through Rapier.
    pub free_motion_shortcut: bool,
    /// Infra-red reflectance f of the walls, in (0, 1]: a wall at distance d reads
    /// as the table at d / f. The table was calibrated on a white wall (f = 1).
    pub wall_ir_reflectance: f64,
    /// The robot model.
    pub robot: KheperaConfig,
    /// Scripted leaves (the experiment's `[[leave]]`, set by the coordinator):
    /// a robot whose agent leaves by the script is expected back at the end of
    /// its time away, and the world waits for it there, so that the run is the
    /// same whichever process comes back how fast.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub leaves: Vec<protocol::ScriptedLeave>,
    /// Scripted joins (the experiment's `[[join]]`, set by the coordinator):
    /// the world waits for a robot that joins by the script at its time.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub joins: Vec<protocol::ScriptedJoin>,
    /// The radio's range, m, when the swarm's neighbours are those in range
    /// (`pso.radio_range_m` with `pso.topology = "range"`, set from the
    /// experiment, not from the world's section): observations say whom each
    /// robot hears. `None`: no radio.
    #[serde(skip)]
    pub radio_range_m: Option<f64>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            arena_side: 1.0,
            robots: 1,
            control_period: 0.032,
            substeps: 1,
            wall_thickness: 0.1,
            physics_length_unit: 0.1,
            free_motion_shortcut: true,
            wall_ir_reflectance: 1.0,
            robot: KheperaConfig::default(),
            leaves: Vec::new(),
            joins: Vec::new(),
            radio_range_m: None,
            joiners: 0,
        }
    }
}

/// A configuration value that cannot be simulated, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid world configuration: `{field}` {problem}")]
pub struct ConfigError {
    /// The field at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

/// A reflectance must be in (0, 1]: 0 would make every obstacle invisible, and
/// above 1 an obstacle would read nearer than the white wall of the table.
fn reflectance(field: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 && v <= 1.0 {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            problem: format!("must be a reflectance in (0, 1], got {v}"),
        })
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            problem: format!("must be a positive number, got {v}"),
        })
    }
}

impl WorldConfig {
    /// Parses the world's section of an experiment (TOML; unknown fields are
    /// refused, missing ones take their defaults). Call [`WorldConfig::validate`]
    /// after setting the robot count.
    pub fn from_section(text: &str) -> Result<WorldConfig, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError {
            field: "world",
            problem: format!("cannot be read: {}", e.message()),
        })
    }

    /// The section this configuration is handed out as.
    pub fn to_section(&self) -> String {
        toml::to_string(self).expect("a world configuration encodes as TOML")
    }

    /// Checks every value once; after this the world cannot fail.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("arena_side", self.arena_side)?;
        positive("control_period", self.control_period)?;
        positive("wall_thickness", self.wall_thickness)?;
        positive("physics_length_unit", self.physics_length_unit)?;
        positive("robot.radius", self.robot.radius)?;
        positive("robot.mass", self.robot.mass)?;
        positive("robot.axle_length", self.robot.axle_length)?;
        positive("robot.max_wheel_speed", self.robot.max_wheel_speed)?;
        positive(
            "robot.max_wheel_acceleration",
            self.robot.max_wheel_acceleration,
        )?;
        positive("robot.sensor_range", self.robot.sensor_range)?;
        reflectance("wall_ir_reflectance", self.wall_ir_reflectance)?;
        reflectance("robot.ir_reflectance", self.robot.ir_reflectance)?;
        let [lo, hi] = self.robot.pause_s;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
            return Err(ConfigError {
                field: "robot.pause_s",
                problem: format!("must be [lo, hi] seconds with 0 ≤ lo ≤ hi, got [{lo}, {hi}]"),
            });
        }
        if self.robots == 0 || self.robots > u16::MAX as usize {
            return Err(ConfigError {
                field: "robots",
                problem: format!("must be between 1 and {}, got {}", u16::MAX, self.robots),
            });
        }
        if self.joiners >= self.robots {
            return Err(ConfigError {
                field: "robots",
                problem: format!(
                    "has {} robots that may join of {}: at least one must start the run",
                    self.joiners, self.robots
                ),
            });
        }
        protocol::ScriptedJoin::check(&self.joins, self.starters(), self.robots).map_err(
            |problem| ConfigError {
                field: "joins",
                problem,
            },
        )?;
        protocol::ScriptedLeave::check(&self.leaves, self.robots - self.joiners).map_err(
            |problem| ConfigError {
                field: "leaves",
                problem,
            },
        )?;
        if self.substeps == 0 {
            return Err(ConfigError {
                field: "substeps",
                problem: "must be at least 1".into(),
            });
        }
        // Random placement must be able to find room: the discs that robots exclude
        // for each other's centres must cover less than the free area, so that
        // rejection sampling in id order succeeds within a few draws.
        let free = (self.arena_side - 2.0 * self.robot.radius).max(0.0).powi(2);
        let excluded =
            self.robots as f64 * std::f64::consts::PI * (2.0 * self.robot.radius).powi(2);
        if excluded >= free {
            return Err(ConfigError {
                field: "robots",
                problem: format!(
                    "{} robots do not fit at random in a {} m arena; use a larger arena",
                    self.robots, self.arena_side
                ),
            });
        }
        let t = &self.robot.table;
        if t.len() < 2 {
            return Err(ConfigError {
                field: "robot.table",
                problem: "needs at least two rows".into(),
            });
        }
        let increasing = t.windows(2).all(|w| w[1].distance > w[0].distance);
        let sane = t.iter().all(|r| {
            r.distance.is_finite()
                && r.distance >= 0.0
                && r.value.is_finite()
                && (0.0..=4095.0).contains(&r.value)
                && r.rel_sigma.is_finite()
                && r.rel_sigma >= 0.0
        });
        if !increasing || !sane {
            return Err(ConfigError {
                field: "robot.table",
                problem: "rows must have increasing distances, values in [0, 4095] and σ ≥ 0"
                    .into(),
            });
        }
        Ok(())
    }

    /// Robots of the run's start: ids `0..starters()` (the others may join).
    pub fn starters(&self) -> usize {
        self.robots - self.joiners.min(self.robots)
    }

    /// Ticks in an evaluation of `span` seconds: round(span / control period) (SPEC §1).
    pub fn ticks_for(&self, span: f64) -> u64 {
        (span / self.control_period).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_150_second_evaluation_is_4688_ticks() {
        assert_eq!(WorldConfig::default().ticks_for(150.0), 4688);
    }

    #[test]
    fn the_default_configuration_is_valid() {
        assert_eq!(WorldConfig::default().validate(), Ok(()));
    }

    #[test]
    fn too_many_robots_for_the_arena_is_refused() {
        let c = WorldConfig {
            robots: 60,
            ..WorldConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "robots");
    }

    #[test]
    fn a_wheel_acceleration_that_is_not_a_positive_number_names_the_field() {
        for a in [0.0, -7.8, f64::NAN, f64::INFINITY] {
            let mut c = WorldConfig::default();
            c.robot.max_wheel_acceleration = a;
            assert_eq!(
                c.validate().unwrap_err().field,
                "robot.max_wheel_acceleration",
                "{a}"
            );
        }
    }

    #[test]
    fn a_reflectance_outside_zero_to_one_names_the_field() {
        for f in [0.0, -0.5, 1.01, f64::NAN, f64::INFINITY] {
            let mut c = WorldConfig::default();
            c.robot.ir_reflectance = f;
            assert_eq!(
                c.validate().unwrap_err().field,
                "robot.ir_reflectance",
                "{f}"
            );
            let c = WorldConfig {
                wall_ir_reflectance: f,
                ..WorldConfig::default()
            };
            assert_eq!(
                c.validate().unwrap_err().field,
                "wall_ir_reflectance",
                "{f}"
            );
        }
        let mut c = WorldConfig::default();
        c.robot.ir_reflectance = 1.0;
        c.wall_ir_reflectance = 0.2;
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn a_pause_range_must_be_ordered_finite_and_not_negative() {
        for pause in [
            [1.0, 0.5],
            [-1.0, 1.0],
            [0.0, f64::NAN],
            [0.0, f64::INFINITY],
        ] {
            let mut c = WorldConfig::default();
            c.robot.pause_s = pause;
            assert_eq!(
                c.validate().unwrap_err().field,
                "robot.pause_s",
                "{pause:?}"
            );
        }
        let mut c = WorldConfig::default();
        c.robot.pause_s = [0.0, 6.0];
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn a_section_round_trips_and_an_unknown_field_is_named() {
        let c = WorldConfig {
            robots: 3,
            arena_side: 2.0,
            ..WorldConfig::default()
        };
        assert_eq!(WorldConfig::from_section(&c.to_section()), Ok(c));
        let e = WorldConfig::from_section("arena_sid = 2.0\n").unwrap_err();
        assert_eq!(e.field, "world");
        assert!(e.problem.contains("arena_sid"), "{}", e.problem);
    }

    #[test]
    fn a_negative_arena_names_the_field() {
        let c = WorldConfig {
            arena_side: -1.0,
            ..WorldConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "arena_side");
    }
}
