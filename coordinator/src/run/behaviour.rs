//! Behaviour analysis of learned controllers (SPEC §8.6): step lengths and turning
//! angles of the final test's trajectories, sampled at a fixed interval, and the
//! measures that tell a robot that drives about from one that jitters in place
//! ([`Measures`]): displacement over 1 s, speed along the heading, reversals,
//! and the share of the arena visited.
//!
//! A score that looks good while the robot stays in place is a bug in the model,
//! never a result (SPEC §4): [`Measures::moves`] is the check the run summary and
//! the reports print a warning from.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};
use sim_world::Pose;

use crate::run::result::Trajectory;

/// Below this mean displacement over 1 s, m, the learned controller does not move.
pub const MIN_MOVING_DISPLACEMENT_M: f64 = 0.02;

/// Below this speed along the heading, m/s, a tick counts as neither forward nor
/// backward, so that a robot pressed against a wall or nudged by another is not
/// counted as reversing.
pub const REVERSAL_DEADBAND_M_S: f64 = 0.02;

/// The window of the displacement measure, s.
pub const DISPLACEMENT_WINDOW_S: f64 = 1.0;

/// Cells per side of the grid laid over the arena for the coverage measure.
pub const GRID_CELLS: usize = 10;

/// What the robots did during a final test, averaged over every robot and
/// evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Measures {
    /// Mean distance between the positions at the start and the end of
    /// consecutive windows of round(1 s / control period) ticks, m.
    pub displacement_1s_m: f64,
    /// Mean absolute speed along the heading, m/s (each tick's motion projected
    /// on the heading halfway through it).
    pub speed_along_heading_m_s: f64,
    /// Direction reversals (forward to backward or back, ignoring ticks slower
    /// than [`REVERSAL_DEADBAND_M_S`]) per 30 s.
    pub reversals_per_30s: f64,
    /// Share of the cells of a 10 × 10 grid over the arena that a robot visits
    /// in one evaluation, in [0, 1].
    pub grid_coverage: f64,
    /// Robot paths these means are taken over (evaluations × robots).
    pub paths: usize,
}

impl Measures {
    /// Whether the robots move at all: mean 1 s displacement of at least
    /// [`MIN_MOVING_DISPLACEMENT_M`].
    pub fn moves(&self) -> bool {
        self.displacement_1s_m >= MIN_MOVING_DISPLACEMENT_M
    }

    /// The warning to print when the robots do not move, if they do not.
    pub fn warning(&self) -> Option<String> {
        (!self.moves()).then(|| {
            format!(
                "warning: the learned controller does not move: its robots' mean displacement \
                 over 1 s is {:.1} mm (below {:.0} mm); a fitness that rewards this is a bug \
                 in the model, not a result",
                self.displacement_1s_m * 1e3,
                MIN_MOVING_DISPLACEMENT_M * 1e3
            )
        })
    }

    /// One line for a terminal.
    pub fn line(&self) -> String {
        format!(
            "behaviour: displacement over 1 s {:.3} m, speed along heading {:.3} m/s, \
             {:.1} reversals per 30 s, {:.0} % of the arena's 10 × 10 cells visited per evaluation",
            self.displacement_1s_m,
            self.speed_along_heading_m_s,
            self.reversals_per_30s,
            100.0 * self.grid_coverage
        )
    }
}

/// Per-path sums, pooled into [`Measures`].
#[derive(Default)]
struct Sums {
    displacement: f64,
    windows: usize,
    speed: f64,
    steps: usize,
    reversals: usize,
    seconds: f64,
    coverage: f64,
    paths: usize,
}

impl Sums {
    fn add_path(&mut self, poses: &[Pose], window: usize, dt: f64, side: f64) {
        if poses.is_empty() {
            return;
        }
        self.paths += 1;
        let mut i = 0;
        while i + window < poses.len() {
            let (a, b) = (poses[i], poses[i + window]);
            self.displacement += ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt();
            self.windows += 1;
            i += window;
        }
        let mut direction = 0i8;
        for w in poses.windows(2) {
            let (a, b) = (w[0], w[1]);
            let heading = a.theta + wrap(b.theta - a.theta) / 2.0;
            let v = ((b.x - a.x) * heading.cos() + (b.y - a.y) * heading.sin()) / dt;
            self.speed += v.abs();
            self.steps += 1;
            let now = if v > REVERSAL_DEADBAND_M_S {
                1
            } else if v < -REVERSAL_DEADBAND_M_S {
                -1
            } else {
                0
            };
            if now != 0 {
                if direction != 0 && now != direction {
                    self.reversals += 1;
                }
                direction = now;
            }
        }
        self.seconds += (poses.len() - 1) as f64 * dt;
        let cell = |v: f64| {
            (((v / side + 0.5) * GRID_CELLS as f64).floor() as i64).clamp(0, GRID_CELLS as i64 - 1)
                as usize
        };
        let visited: BTreeSet<(usize, usize)> =
            poses.iter().map(|p| (cell(p.x), cell(p.y))).collect();
        self.coverage += visited.len() as f64 / (GRID_CELLS * GRID_CELLS) as f64;
    }

    fn measures(&self) -> Measures {
        let per = |sum: f64, n: usize| if n == 0 { 0.0 } else { sum / n as f64 };
        Measures {
            displacement_1s_m: per(self.displacement, self.windows),
            speed_along_heading_m_s: per(self.speed, self.steps),
            reversals_per_30s: if self.seconds > 0.0 {
                self.reversals as f64 * 30.0 / self.seconds
            } else {
                0.0
            },
            grid_coverage: per(self.coverage, self.paths),
            paths: self.paths,
        }
    }
}

/// Step lengths and turning angles of one run, pooled over its final test, and
/// its behaviour measures (`behaviour.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Behaviour {
    /// What the robots did.
    #[serde(default)]
    pub measures: Measures,
    /// Sampling interval of the distributions, in control ticks.
    pub interval_ticks: usize,
    /// Distance moved over each interval, m.
    pub step_lengths: Vec<f64>,
    /// Change of direction of motion between consecutive moving intervals, rad in
    /// (−π, π]; positive is a left turn.
    pub turning_angles: Vec<f64>,
}

/// Samples longer than this are thinned evenly, to keep files small.
pub const MAX_SAMPLES: usize = 4000;

/// Below this a step counts as standing still and has no direction.
const STILL: f64 = 1e-4;

fn wrap(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// The behaviour of a run's final test, recorded with
/// [`crate::run::local::LocalOptions::record_final_trajectories`]; distributions
/// sampled every `interval_s` seconds.
pub fn behaviour_of(result: &crate::run::result::RunResult, interval_s: f64) -> Behaviour {
    let world = &result.config.world;
    let interval = world.ticks_for(interval_s).max(1) as usize;
    let arena = Arena {
        side: world.arena_side,
        period: world.control_period,
    };
    analyse(&result.trajectories, interval, arena)
}

/// Steps and turns of one robot's path sampled every `interval` poses.
fn path(poses: &[Pose], interval: usize, steps: &mut Vec<f64>, turns: &mut Vec<f64>) {
    let sampled: Vec<&Pose> = poses.iter().step_by(interval.max(1)).collect();
    let mut last_dir: Option<f64> = None;
    for w in sampled.windows(2) {
        let (dx, dy) = (w[1].x - w[0].x, w[1].y - w[0].y);
        let len = (dx * dx + dy * dy).sqrt();
        steps.push(len);
        if len > STILL {
            let dir = dy.atan2(dx);
            if let Some(prev) = last_dir {
                turns.push(wrap(dir - prev));
            }
            last_dir = Some(dir);
        }
    }
}

fn thin(v: Vec<f64>) -> Vec<f64> {
    if v.len() <= MAX_SAMPLES {
        return v;
    }
    let stride = v.len() as f64 / MAX_SAMPLES as f64;
    (0..MAX_SAMPLES)
        .map(|i| v[(i as f64 * stride) as usize])
        .collect()
}

/// Where the trajectories were recorded: the arena and the clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arena {
    /// Side of the square arena, m.
    pub side: f64,
    /// Control period, s: the time between two recorded poses.
    pub period: f64,
}

/// The behaviour of every robot of every trajectory: the measures, and the
/// distributions sampled every `interval` ticks.
pub fn analyse(trajectories: &[Trajectory], interval: usize, arena: Arena) -> Behaviour {
    let mut steps = Vec::new();
    let mut turns = Vec::new();
    let mut sums = Sums::default();
    let window = ((DISPLACEMENT_WINDOW_S / arena.period).round() as usize).max(1);
    for t in trajectories {
        let robots = t.poses.first().map_or(0, Vec::len);
        for r in 0..robots {
            let poses: Vec<Pose> = t.poses.iter().map(|p| p[r]).collect();
            path(&poses, interval, &mut steps, &mut turns);
            sums.add_path(&poses, window, arena.period, arena.side);
        }
    }
    Behaviour {
        measures: sums.measures(),
        interval_ticks: interval,
        step_lengths: thin(steps),
        turning_angles: thin(turns),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traj(poses: Vec<Pose>) -> Trajectory {
        Trajectory {
            evaluation: 0,
            poses: poses.into_iter().map(|p| vec![p]).collect(),
        }
    }

    const ARENA: Arena = Arena {
        side: 1.0,
        period: 0.032,
    };

    fn line(ticks: usize, speed: f64, theta: f64) -> Vec<Pose> {
        (0..ticks)
            .map(|i| {
                let d = i as f64 * speed * 0.032;
                Pose {
                    x: -0.45 + d * theta.cos(),
                    y: d * theta.sin(),
                    theta,
                }
            })
            .collect()
    }

    #[test]
    fn driving_straight_at_full_speed_moves_a_quarter_metre_a_second() {
        // 0.25 m/s along the heading, windows of 31 ticks (0.992 s).
        let m = analyse(&[traj(line(94, 0.25, 0.0))], 31, ARENA).measures;
        assert!((m.displacement_1s_m - 0.25 * 0.992).abs() < 1e-12, "{m:?}");
        assert!((m.speed_along_heading_m_s - 0.25).abs() < 1e-12);
        assert_eq!(m.reversals_per_30s, 0.0);
        assert!(m.moves() && m.warning().is_none());
        // Along x from −0.45 to 0.294: cells 0 to 7 of one row.
        assert!(
            (m.grid_coverage - 0.08).abs() < 1e-12,
            "{}",
            m.grid_coverage
        );
        assert_eq!(m.paths, 1);
    }

    #[test]
    fn driving_backwards_is_speed_too_and_the_sign_of_theta_does_not_matter() {
        let poses: Vec<Pose> = line(64, 0.2, 0.0)
            .into_iter()
            .map(|p| Pose {
                theta: std::f64::consts::PI,
                ..p
            })
            .collect();
        let m = analyse(&[traj(poses)], 31, ARENA).measures;
        assert!((m.speed_along_heading_m_s - 0.2).abs() < 1e-12, "{m:?}");
        assert_eq!(m.reversals_per_30s, 0.0);
    }

    #[test]
    fn jittering_in_place_does_not_move_and_reverses_every_tick() {
        // Forward and back by 8 mm every tick, as the instant wheels allowed.
        let poses: Vec<Pose> = (0..938)
            .map(|i| Pose {
                x: if i % 2 == 0 { 0.0 } else { 0.008 },
                y: 0.0,
                theta: 0.0,
            })
            .collect();
        let m = analyse(&[traj(poses)], 31, ARENA).measures;
        assert!(m.displacement_1s_m < 0.0081, "{m:?}");
        assert!(!m.moves());
        assert!(m.warning().expect("warns").contains("does not move"));
        // 936 reversals in 937 ticks of 32 ms: 936 per 29.98 s.
        assert!((m.reversals_per_30s - 936.0 * 30.0 / (937.0 * 0.032)).abs() < 1e-9);
        assert!((m.grid_coverage - 0.01).abs() < 1e-12);
    }

    #[test]
    fn one_trip_to_a_wall_and_back_is_one_reversal() {
        let mut poses = line(50, 0.25, 0.0);
        let turn = *poses.last().expect("poses");
        poses.extend((1..50).map(|i| Pose {
            x: turn.x - i as f64 * 0.25 * 0.032,
            ..turn
        }));
        let m = analyse(&[traj(poses)], 31, ARENA).measures;
        assert!(
            (m.reversals_per_30s - 30.0 / (98.0 * 0.032)).abs() < 1e-9,
            "{m:?}"
        );
    }

    #[test]
    fn a_straight_line_has_equal_steps_and_no_turns() {
        let poses = (0..31)
            .map(|i| Pose {
                x: i as f64 * 0.01,
                y: 0.0,
                theta: 0.0,
            })
            .collect();
        let b = analyse(&[traj(poses)], 10, ARENA);
        assert_eq!(b.step_lengths.len(), 3);
        assert!(b.step_lengths.iter().all(|s| (s - 0.1).abs() < 1e-12));
        assert!(b.turning_angles.iter().all(|a| a.abs() < 1e-12));
        assert_eq!(b.turning_angles.len(), 2);
    }

    #[test]
    fn a_square_path_turns_left_by_quarter_turns() {
        let corners = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)];
        let poses = corners
            .iter()
            .map(|&(x, y)| Pose { x, y, theta: 0.0 })
            .collect();
        let b = analyse(&[traj(poses)], 1, ARENA);
        assert_eq!(b.step_lengths, vec![1.0; 4]);
        for a in &b.turning_angles {
            assert!((a - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{a}");
        }
    }

    #[test]
    fn standing_still_gives_zero_steps_and_no_turn() {
        let poses = vec![Pose::default(); 5];
        let b = analyse(&[traj(poses)], 1, ARENA);
        assert_eq!(b.step_lengths, vec![0.0; 4]);
        assert!(b.turning_angles.is_empty());
    }
}
