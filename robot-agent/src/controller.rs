//! The controller of SPEC §3: two sigmoid neurons, one per wheel, each with
//! n + 3 weighted inputs for a ring of n IR sensors (12 on the Khepera III's 9;
//! 11 on the Khepera IV's 8: [`Controller::for_sensors`]).
//!
//! Weight layout (the particle's position, 24 numbers for 9 sensors):
//! - `w[0..12]`: neuron 0, the **left** wheel;
//! - `w[12..24]`: neuron 1, the **right** wheel;
//!
//! and within each neuron's 12: `[9 sensor weights (ir0..ir8), bias, recurrent
//! (its own previous output), lateral (the other neuron's previous output)]`.

use protocol::NUM_SENSORS;

/// Number of weights of the controller of the simulated Khepera III (9 sensors),
/// the dimension of the search.
pub const WEIGHTS: usize = 2 * PER_NEURON;
const PER_NEURON: usize = NUM_SENSORS + 3;
/// The most sensors a controller takes (the Khepera III's ring).
pub const MAX_SENSORS: usize = NUM_SENSORS;
/// Scale that maps a raw reading to [0, 1] (SPEC §3: raw / 4096).
const READING_SCALE: f64 = 4096.0;

/// The two-neuron recurrent controller, with its previous outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Controller {
    /// The first 2·(sensors + 3) are used.
    weights: [f64; WEIGHTS],
    sensors: usize,
    max_speed: f64,
    /// Previous outputs mapped to [0, 1]; 0.5 at the start (SPEC §3).
    previous: [f64; 2],
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl Controller {
    /// A controller for the 9 sensors of a Khepera III with `weights` (the first
    /// 24 are used; missing ones are 0) for wheels of top speed `max_speed`.
    pub fn new(weights: &[f64], max_speed: f64) -> Controller {
        Controller::for_sensors(NUM_SENSORS, weights, max_speed)
    }

    /// A controller for a ring of `sensors` IR sensors (at most [`MAX_SENSORS`]):
    /// the first 2·(sensors + 3) of `weights` are used, missing ones are 0.
    pub fn for_sensors(sensors: usize, weights: &[f64], max_speed: f64) -> Controller {
        let sensors = sensors.min(MAX_SENSORS);
        let mut w = [0.0; WEIGHTS];
        for (dst, src) in w.iter_mut().zip(weights).take(2 * (sensors + 3)) {
            *dst = *src;
        }
        Controller {
            weights: w,
            sensors,
            max_speed,
            previous: [0.5, 0.5],
        }
    }

    /// The IR sensors this controller reads.
    pub fn sensors(&self) -> usize {
        self.sensors
    }

    /// Forgets the previous outputs, as at the start of an evaluation.
    pub fn reset(&mut self) {
        self.previous = [0.5, 0.5];
    }

    /// The wheel speeds (left, right) in m/s for one tick's raw readings (the
    /// first [`Controller::sensors`] are used; missing ones read 0).
    pub fn step(&mut self, readings: &[f64]) -> (f64, f64) {
        let n = self.sensors;
        let per = n + 3;
        let mut s = [0.0; MAX_SENSORS];
        for (sk, raw) in s[..n].iter_mut().zip(readings) {
            *sk = raw / READING_SCALE;
        }
        let mut out = [0.0; 2];
        for (j, o) in out.iter_mut().enumerate() {
            let w = &self.weights[j * per..(j + 1) * per];
            let mut a = w[n]; // bias
            for k in 0..n {
                a += w[k] * s[k];
            }
            a += w[n + 1] * self.previous[j];
            a += w[n + 2] * self.previous[1 - j];
            *o = self.max_speed * (2.0 * sigmoid(a) - 1.0);
        }
        for j in 0..2 {
            self.previous[j] = (out[j] / self.max_speed + 1.0) / 2.0;
        }
        (out[0], out[1])
    }
}

/// Why a weights file could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsError {
    /// Neither a TOML file with `weights` nor a JSON summary with `best_weights`.
    #[error("{origin}: not a weights file: {problem} (expected a TOML file with `weights = [...]`, or a run's summary.json with `best_weights`)")]
    Format {
        /// The file.
        origin: String,
        /// What the parser said.
        problem: String,
    },
    /// Another number of weights than the controller has.
    #[error("{origin}: {found} weights, but the controller of a body with {sensors} IR sensors has {expected}{hint}", sensors = expected / 2 - 3, hint = count_hint(*found, *expected))]
    Count {
        /// The file.
        origin: String,
        /// Weights found.
        found: usize,
        /// Weights expected.
        expected: usize,
    },
    /// A NaN or infinite weight.
    #[error("{origin}: weight {index} is not a finite number")]
    NotFinite {
        /// The file.
        origin: String,
        /// Its index.
        index: usize,
    },
}

fn count_hint(found: usize, expected: usize) -> &'static str {
    match (found, expected) {
        (24, 22) => " (these were learned for a Khepera III's 9 sensors; a Khepera IV has 8)",
        (22, 24) => " (these were learned for a Khepera IV's 8 sensors; a Khepera III has 9)",
        _ => "",
    }
}

/// The weights in a weights file for the simulated Khepera III's 9 sensors: a
/// TOML file with `weights = [...]` (such as `experiments/controllers/avoider.toml`)
/// or a run's `summary.json`, whose `best_weights` are the learned controller.
/// `origin` names the file in errors.
pub fn parse_weights(text: &str, origin: &str) -> Result<Vec<f64>, WeightsError> {
    parse_weights_for(NUM_SENSORS, text, origin)
}

/// [`parse_weights`] for a body of `sensors` IR sensors: a file learned for
/// another body (another number of weights) is refused.
pub fn parse_weights_for(
    sensors: usize,
    text: &str,
    origin: &str,
) -> Result<Vec<f64>, WeightsError> {
    let expected = 2 * (sensors + 3);
    #[derive(serde::Deserialize)]
    struct Toml {
        weights: Vec<f64>,
    }
    #[derive(serde::Deserialize)]
    struct Summary {
        #[serde(default)]
        outcome: Option<String>,
        #[serde(default)]
        best_weights: Option<Vec<f64>>,
    }
    let format = |problem: String| WeightsError::Format {
        origin: origin.to_string(),
        problem,
    };
    let weights = if text.trim_start().starts_with('{') {
        let summary = serde_json::from_str::<Summary>(text).map_err(|e| format(e.to_string()))?;
        match (summary.best_weights, summary.outcome) {
            (Some(w), _) => w,
            (None, Some(o)) if o == "stalled" => {
                return Err(format(
                    "the summary of a run that stalled has no learned controller".into(),
                ))
            }
            (None, _) => return Err(format("missing field `best_weights`".into())),
        }
    } else {
        toml::from_str::<Toml>(text)
            .map_err(|e| format(e.to_string()))?
            .weights
    };
    if weights.len() != expected {
        return Err(WeightsError::Count {
            origin: origin.to_string(),
            found: weights.len(),
            expected,
        });
    }
    if let Some(index) = weights.iter().position(|w| !w.is_finite()) {
        return Err(WeightsError::NotFinite {
            origin: origin.to_string(),
            index,
        });
    }
    Ok(weights)
}

/// The learned obstacle avoider of `experiments/controllers/avoider.toml` (how it
/// was learned is in the file), built into the binaries.
pub fn learned_avoider() -> Vec<f64> {
    parse_weights(AVOIDER, "experiments/controllers/avoider.toml")
        .expect("the committed controller file is valid (a test reads it)")
}

const AVOIDER: &str = include_str!("../../experiments/controllers/avoider.toml");

/// [`braitenberg_weights`] for a ring of `sensors`: the Khepera III's 9 or the
/// Khepera IV's 8 (back-left, left, front-left, front, front-right, right,
/// back-right, back); `None` for another count.
pub fn braitenberg_for(sensors: usize) -> Option<Vec<f64>> {
    match sensors {
        NUM_SENSORS => Some(braitenberg_weights().to_vec()),
        8 => {
            let per = 11;
            let left_side = [0.0, 4.0, 10.0, 0.0, -10.0, -4.0, 0.0, 0.0];
            let mut w = vec![0.0; 2 * per];
            for k in 0..8 {
                w[k] = left_side[k];
                w[per + k] = -left_side[k];
            }
            w[8] = 2.0;
            w[per + 8] = 2.0;
            // The front sensor turns the robot (asymmetric).
            w[3] += 12.0;
            Some(w)
        }
        _ => None,
    }
}

/// A hand-made Braitenberg obstacle avoider in the layout above: both wheels
/// forward, an obstacle on one side speeds up the wheel on that side. Useful to
/// check a robot or a scene without learning anything.
pub fn braitenberg_weights() -> [f64; WEIGHTS] {
    // ir0..ir8: back-left, left, front-left ×2, front-right ×2, right, back-right, back.
    let left_side = [0.0, 4.0, 8.0, 12.0, -12.0, -8.0, -4.0, 0.0, 0.0];
    let mut w = [0.0; WEIGHTS];
    for k in 0..NUM_SENSORS {
        w[k] = left_side[k];
        w[PER_NEURON + k] = -left_side[k];
    }
    // Forward by default; a front obstacle straight ahead also turns (asymmetric).
    w[NUM_SENSORS] = 2.0;
    w[PER_NEURON + NUM_SENSORS] = 2.0;
    w[3] += 6.0;
    w[4] += 6.0;
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_braitenberg_avoider_turns_away_from_a_left_obstacle() {
        let mut c = Controller::new(&braitenberg_weights(), 0.25);
        let (l, r) = c.step(&[7.0; 9]);
        assert!(l > 0.1 && r > 0.1 && (l - r).abs() < 0.01, "free: {l} {r}");
        let mut c = Controller::new(&braitenberg_weights(), 0.25);
        let mut seen = [7.0; 9];
        seen[2] = 3000.0; // front-left
        let (l, r) = c.step(&seen);
        assert!(l > r, "should turn right: {l} {r}");
    }

    #[test]
    fn an_eight_sensor_controller_reads_eight_sensors_and_its_own_weight_layout() {
        // Left neuron: bias 50 (index 8), right neuron: bias −50 (index 11 + 8).
        let mut w = vec![0.0; 22];
        w[8] = 50.0;
        w[11 + 8] = -50.0;
        let mut c = Controller::for_sensors(8, &w, 0.25);
        assert_eq!(c.sensors(), 8);
        let (l, r) = c.step(&[0.0; 8]);
        assert!(
            (l - 0.25).abs() < 1e-9 && (r + 0.25).abs() < 1e-9,
            "{l} {r}"
        );
        // A ninth reading is not read.
        let mut c9 = Controller::for_sensors(8, &w, 0.25);
        let mut nine = [0.0; 9];
        nine[8] = 4000.0;
        assert_eq!(c9.step(&nine), (l, r));
        // The Braitenberg avoider of a Khepera IV turns away from a left obstacle.
        let b = braitenberg_for(8).unwrap();
        let mut c = Controller::for_sensors(8, &b, 0.25);
        let mut left = [0.0; 8];
        left[1] = 3000.0;
        left[2] = 3000.0;
        let (l, r) = c.step(&left);
        assert!(l > r, "{l} {r}");
        assert!(braitenberg_for(5).is_none());
    }

    #[test]
    fn weights_files_are_read_from_toml_or_a_summary_and_checked() {
        assert_eq!(learned_avoider().len(), WEIGHTS);
        let json = format!("{{\"run\": \"x\", \"best_weights\": {:?}}}", vec![0.5; 24]);
        let stalled = parse_weights("{\"outcome\": \"stalled\"}", "s.json").unwrap_err();
        assert!(stalled.to_string().contains("stalled"), "{stalled}");
        assert_eq!(parse_weights(&json, "s.json"), Ok(vec![0.5; 24]));
        let short = parse_weights("weights = [1.0, 2.0]", "w.toml").unwrap_err();
        assert_eq!(
            short.to_string(),
            "w.toml: 2 weights, but the controller of a body with 9 IR sensors has 24"
        );
        // A file learned on one Khepera is refused by the other, saying why.
        let k3 = parse_weights_for(8, &json, "s.json").unwrap_err();
        assert!(
            k3.to_string()
                .contains("learned for a Khepera III's 9 sensors"),
            "{k3}"
        );
        let k4 = format!("weights = {:?}", vec![0.5; 22]);
        assert_eq!(parse_weights_for(8, &k4, "k4.toml"), Ok(vec![0.5; 22]));
        assert!(parse_weights(&k4, "k4.toml")
            .unwrap_err()
            .to_string()
            .contains("Khepera IV"));
        let nan = format!("weights = [{}nan]", "1.0, ".repeat(23));
        assert!(matches!(
            parse_weights(&nan, "w.toml"),
            Err(WeightsError::NotFinite { index: 23, .. })
        ));
        assert!(matches!(
            parse_weights("{\"best\": 1}", "s.json"),
            Err(WeightsError::Format { .. })
        ));
    }

    #[test]
    fn the_learned_avoider_drives_forward_in_free_space() {
        let mut c = Controller::new(&learned_avoider(), 0.25);
        let mut last = (0.0, 0.0);
        for _ in 0..5 {
            last = c.step(&[7.0; 9]);
        }
        assert!(last.0.abs() > 0.2 && last.1.abs() > 0.2, "{last:?}");
    }

    #[test]
    fn zero_weights_stand_still() {
        let mut c = Controller::new(&[0.0; WEIGHTS], 0.25);
        assert_eq!(c.step(&[100.0; 9]), (0.0, 0.0));
    }

    #[test]
    fn a_large_bias_drives_at_top_speed_and_the_layout_is_left_then_right() {
        let mut w = [0.0; WEIGHTS];
        w[9] = 50.0; // left bias
        w[12 + 9] = -50.0; // right bias
        let mut c = Controller::new(&w, 0.25);
        let (l, r) = c.step(&[0.0; 9]);
        assert!(
            (l - 0.25).abs() < 1e-12 && (r + 0.25).abs() < 1e-12,
            "{l} {r}"
        );
    }

    #[test]
    fn the_recurrent_and_lateral_inputs_use_the_previous_outputs() {
        // Left neuron: only a lateral weight. At the start p_other = 0.5.
        let mut w = [0.0; WEIGHTS];
        w[11] = 2.0; // left lateral
        w[12 + 9] = 50.0; // right bias: right output at top speed → p = 1
        let mut c = Controller::new(&w, 0.25);
        let (l0, _) = c.step(&[0.0; 9]);
        let expected0 = 0.25 * (2.0 * sigmoid(2.0 * 0.5) - 1.0);
        assert!((l0 - expected0).abs() < 1e-12);
        let (l1, _) = c.step(&[0.0; 9]);
        let expected1 = 0.25 * (2.0 * sigmoid(2.0 * 1.0) - 1.0);
        assert!((l1 - expected1).abs() < 1e-12);
        c.reset();
        let (l2, _) = c.step(&[0.0; 9]);
        assert_eq!(l2, l0);
    }

    #[test]
    fn sensor_weights_read_raw_over_4096() {
        let mut w = [0.0; WEIGHTS];
        w[3] = 1.0; // left neuron, ir3
        let mut c = Controller::new(&w, 0.25);
        let mut r = [0.0; 9];
        r[3] = 2048.0;
        let (l, _) = c.step(&r);
        assert!((l - 0.25 * (2.0 * sigmoid(0.5) - 1.0)).abs() < 1e-12);
    }
}
