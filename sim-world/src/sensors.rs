//! The IR sensor model (SPEC §1): one ray per sensor, cast analytically against the
//! four walls and the other robots' discs (a general ray-cast query costs several
//! times this), the distance to what it hits divided by that obstacle's
//! reflectance, then the calibrated lookup table with relative Gaussian noise.

use rand::Rng;
use rand_distr::StandardNormal;

use crate::config::{sensor_specs, TableRow, WorldConfig};
use protocol::NUM_SENSORS;

/// Highest raw reading a sensor can give.
pub const MAX_READING: f64 = 4095.0;

/// The sensors of one robot model, with everything precomputed that does not change.
#[derive(Debug, Clone)]
pub struct SensorModel {
    /// Sensor origins in the robot frame.
    origins: [[f64; 2]; NUM_SENSORS],
    /// Unit directions in the robot frame.
    directions: [[f64; 2]; NUM_SENSORS],
    range: f64,
    /// Farthest a sensor can see from the robot's centre: the farthest sensor
    /// origin plus the range.
    reach: f64,
    table: Vec<TableRow>,
    noise: bool,
    /// Reflectance of the walls and of the other robots' bodies (SPEC §1).
    wall_reflectance: f64,
    robot_reflectance: f64,
}

/// Distance along the unit ray (o, d) to the inside of the square walls of
/// half-side `half`; 0 when the origin is already in a wall.
pub fn ray_to_walls(o: [f64; 2], d: [f64; 2], half: f64) -> f64 {
    let mut t = f64::INFINITY;
    for axis in 0..2 {
        if o[axis].abs() >= half {
            return 0.0;
        }
        if d[axis] > 0.0 {
            t = t.min((half - o[axis]) / d[axis]);
        } else if d[axis] < 0.0 {
            t = t.min((-half - o[axis]) / d[axis]);
        }
    }
    t
}

/// Distance along the unit ray (o, d) to the disc of centre c and radius r, if it
/// is hit ahead; 0 when the origin is inside the disc.
pub fn ray_to_disc(o: [f64; 2], d: [f64; 2], c: [f64; 2], r: f64) -> Option<f64> {
    let m = [o[0] - c[0], o[1] - c[1]];
    let cc = m[0] * m[0] + m[1] * m[1] - r * r;
    if cc <= 0.0 {
        return Some(0.0);
    }
    let b = m[0] * d[0] + m[1] * d[1];
    if b >= 0.0 {
        return None; // pointing away and outside
    }
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    Some(-b - disc.sqrt())
}

impl SensorModel {
    /// Precomputes the sensors of the robots of `world`.
    pub fn new(world: &WorldConfig) -> Self {
        let robot = &world.robot;
        let specs = sensor_specs(robot.sensor_layout);
        let mut origins = [[0.0; 2]; NUM_SENSORS];
        let mut directions = [[0.0; 2]; NUM_SENSORS];
        for (k, s) in specs.iter().enumerate() {
            origins[k] = [s.x, s.y];
            let a = s.direction_deg.to_radians();
            directions[k] = [a.cos(), a.sin()];
        }
        let farthest = origins
            .iter()
            .map(|[x, y]| (x * x + y * y).sqrt())
            .fold(0.0f64, f64::max);
        SensorModel {
            origins,
            directions,
            range: robot.sensor_range,
            reach: farthest + robot.sensor_range,
            table: robot.table.clone(),
            noise: robot.sensor_noise,
            wall_reflectance: world.wall_ir_reflectance,
            robot_reflectance: robot.ir_reflectance,
        }
    }

    /// Mean value and relative σ at `distance`, interpolated linearly in the table;
    /// beyond the range, the last row.
    pub fn table_at(&self, distance: f64) -> (f64, f64) {
        let t = &self.table;
        let last = t[t.len() - 1];
        if distance >= last.distance || distance > self.range {
            return (last.value, last.rel_sigma);
        }
        if distance <= t[0].distance {
            return (t[0].value, t[0].rel_sigma);
        }
        // The table is short (21 rows): a partition point is as fast as anything.
        let i = t.partition_point(|r| r.distance <= distance);
        let (a, b) = (t[i - 1], t[i]);
        let f = (distance - a.distance) / (b.distance - a.distance);
        (
            a.value + f * (b.value - a.value),
            a.rel_sigma + f * (b.rel_sigma - a.rel_sigma),
        )
    }

    /// A raw reading at `distance`: table value plus noise of σ = rel σ × value,
    /// clamped to [0, 4095].
    pub fn reading<R: Rng>(&self, distance: f64, rng: &mut R) -> f64 {
        let (value, rel) = self.table_at(distance);
        if !self.noise {
            return value;
        }
        let z: f64 = rng.sample(StandardNormal);
        (value + z * rel * value).clamp(0.0, MAX_READING)
    }

    /// Whether a disc of radius `r` centred at `centre` can change a reading of
    /// the robot centred at `at`. One farther away is hit, if at all, beyond the
    /// sensors' range, where every distance reads the table's last row, the same
    /// as nothing hit (a reflectance below 1 only pushes it farther): leaving it
    /// out of [`SensorModel::distances`] changes no reading (a test checks it),
    /// and makes the sensing of a large swarm cost what its near neighbours cost
    /// instead of every pair.
    pub fn within_reach(&self, at: [f64; 2], centre: [f64; 2], r: f64) -> bool {
        let limit = self.reach_of(r);
        let (dx, dy) = (centre[0] - at[0], centre[1] - at[1]);
        dx * dx + dy * dy <= limit * limit
    }

    /// The farthest centre of a disc of radius `r` that
    /// [`SensorModel::within_reach`] takes in.
    pub fn reach_of(&self, r: f64) -> f64 {
        self.reach + r
    }

    /// Distances seen by the 9 sensors of the robot at `pose` (x, y, cos θ, sin θ),
    /// among the walls of half-side `half` and the discs `others` (centres, radius
    /// `r`), as the table reads them: the distance to the nearest obstacle hit
    /// divided by its reflectance (SPEC §1; Webots' infra-red sensors), so that
    /// a grey robot reads as a white wall farther away; `INFINITY` where nothing
    /// is hit. The robot's own disc is not in `others`.
    pub fn distances(
        &self,
        pose: [f64; 4],
        half: f64,
        others: impl Iterator<Item = [f64; 2]> + Clone,
        r: f64,
    ) -> [f64; NUM_SENSORS] {
        let [x, y, c, s] = pose;
        let mut out = [f64::INFINITY; NUM_SENSORS];
        for (k, slot) in out.iter_mut().enumerate() {
            let [ox, oy] = self.origins[k];
            let [dx, dy] = self.directions[k];
            let o = [x + c * ox - s * oy, y + s * ox + c * oy];
            let d = [c * dx - s * dy, s * dx + c * dy];
            let wall = ray_to_walls(o, d, half);
            let mut robot = f64::INFINITY;
            for centre in others.clone() {
                if let Some(h) = ray_to_disc(o, d, centre, r) {
                    robot = robot.min(h);
                }
            }
            // What the ray hits first decides how much of it comes back.
            *slot = if robot < wall {
                robot / self.robot_reflectance
            } else {
                wall / self.wall_reflectance
            };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ray_straight_at_a_wall_measures_the_gap() {
        let t = ray_to_walls([0.2, 0.0], [1.0, 0.0], 0.5);
        assert!((t - 0.3).abs() < 1e-12);
        // At 45 degrees the path is √2 longer.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let t = ray_to_walls([0.0, 0.0], [h, h], 0.5);
        assert!((t - 0.5 * 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_ray_hits_the_near_side_of_a_disc() {
        let t = ray_to_disc([0.0, 0.0], [1.0, 0.0], [0.3, 0.0], 0.064).expect("hit");
        assert!((t - 0.236).abs() < 1e-12);
        assert_eq!(
            ray_to_disc([0.0, 0.0], [-1.0, 0.0], [0.3, 0.0], 0.064),
            None
        );
        assert_eq!(ray_to_disc([0.0, 0.0], [0.0, 1.0], [0.3, 0.0], 0.064), None);
    }

    #[test]
    fn leaving_out_discs_beyond_reach_changes_no_reading() {
        use rand::{Rng, SeedableRng};
        let m = SensorModel::new(&WorldConfig::default());
        let r = 0.064;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut culled = 0;
        for _ in 0..20_000 {
            let pose = [rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4)];
            let theta: f64 = rng.random_range(-3.2..3.2);
            let others: Vec<[f64; 2]> = (0..6)
                .map(|_| [rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)])
                .collect();
            let near: Vec<[f64; 2]> = others
                .iter()
                .copied()
                .filter(|c| m.within_reach(pose, *c, r))
                .collect();
            culled += others.len() - near.len();
            let p = [pose[0], pose[1], theta.cos(), theta.sin()];
            let all = m.distances(p, 0.5, others.iter().copied(), r);
            let some = m.distances(p, 0.5, near.iter().copied(), r);
            for k in 0..NUM_SENSORS {
                assert_eq!(
                    m.table_at(all[k]),
                    m.table_at(some[k]),
                    "{pose:?} {others:?}"
                );
            }
        }
        assert!(culled > 20_000, "the test must leave discs out: {culled}");
    }

    #[test]
    fn the_table_is_interpolated_and_ends_at_the_last_row() {
        let m = SensorModel::new(&WorldConfig::default());
        assert_eq!(m.table_at(0.0180), (2645.0, 0.1913));
        let (v, _) = m.table_at((0.0180 + 0.0225) / 2.0);
        assert!((v - (2645.0 + 1945.0) / 2.0).abs() < 1e-9);
        assert_eq!(m.table_at(10.0), (7.0, 1.0));
        assert_eq!(m.table_at(f64::INFINITY), (7.0, 1.0));
    }
}
