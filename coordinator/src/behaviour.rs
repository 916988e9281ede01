//! Behaviour analysis of learned controllers (SPEC §8.6): step lengths and turning
//! angles of the final test's trajectories, sampled at a fixed interval.

use serde::{Deserialize, Serialize};
use sim_world::Pose;

use crate::local::Trajectory;

/// Step lengths and turning angles of one run, pooled over its final test.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Behaviour {
    /// Sampling interval, in control ticks.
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

/// The behaviour of every robot of every trajectory, sampled every `interval` ticks.
pub fn analyse(trajectories: &[Trajectory], interval: usize) -> Behaviour {
    let mut steps = Vec::new();
    let mut turns = Vec::new();
    for t in trajectories {
        let robots = t.poses.first().map_or(0, Vec::len);
        for r in 0..robots {
            let poses: Vec<Pose> = t.poses.iter().map(|p| p[r]).collect();
            path(&poses, interval, &mut steps, &mut turns);
        }
    }
    Behaviour {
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

    #[test]
    fn a_straight_line_has_equal_steps_and_no_turns() {
        let poses = (0..31)
            .map(|i| Pose {
                x: i as f64 * 0.01,
                y: 0.0,
                theta: 0.0,
            })
            .collect();
        let b = analyse(&[traj(poses)], 10);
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
        let b = analyse(&[traj(poses)], 1);
        assert_eq!(b.step_lengths, vec![1.0; 4]);
        for a in &b.turning_angles {
            assert!((a - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{a}");
        }
    }

    #[test]
    fn standing_still_gives_zero_steps_and_no_turn() {
        let poses = vec![Pose::default(); 5];
        let b = analyse(&[traj(poses)], 1);
        assert_eq!(b.step_lengths, vec![0.0; 4]);
        assert!(b.turning_angles.is_empty());
    }
}
